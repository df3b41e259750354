#!/usr/bin/env python3
"""Per-sample cost of the environment estimators, against padasip's FilterRLS on the same data.

For every contact model (2 or 3 parameters) the rows φ come from the model's own regressor on
a 1 Hz, 2 mm in-out contact sampled at 5 kHz, with y = φᵀθ_true + noise. Each estimator variant
is timed on those rows (best of --repeat runs); padasip's FilterRLS(n, mu=λ, eps=1/p0) runs on
the same rows, and its final weights must agree with our rls to 1e-9 (relative norm): padasip's
R(0) = I/eps is our P0 = p0·I, its R-update is the standard λ-form RLS, and our anti-windup bound
is disabled for the comparison. Then the whole EnvironmentEstimator.update (detection,
acceleration, filter matching, rls) is timed per sample. Finally the offline `teleop estimate`
pipeline (bag decoding with the direct CDR reader + estimation + bookkeeping) is timed in
samples per second on 5 kHz bags of the three 6.2.4 experiments simulated into a temporary
folder, and on the committed 1 kHz sample bags in bags/.

Targets of issue 3: our rls ≥ 5× faster than padasip for 2 and 3 parameters, and
`teleop estimate` ≥ 100 000 samples/s; the script says whether each holds (exit status 1 when
the estimates disagree with padasip, not on speed: timings depend on the machine).

    python scripts/bench_estimation.py [--samples N] [--repeat R] [--bag-seconds S]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import padasip as pa
from teleop_bringup.dataset import estimation_experiments, generate
from teleop_bringup.estimate import EstimateConfig, estimate_bag
from teleop_core.estimation import (
    CONTACT_MODELS,
    ESTIMATORS,
    ContactModel,
    make_contact_model,
    make_environment_estimator,
    make_estimator,
)
from teleop_core.samples import JointSample

DT = 2e-4
SPEEDUP_TARGET = 5.0
THROUGHPUT_TARGET = 100_000.0
SAMPLE_BAGS = Path(__file__).resolve().parents[1] / "bags"
FORGETTING = 0.999
P0 = 1e6
TRUE = {"stiffness": 3000.0, "damping": 15.0, "mass": 0.05, "hardening": 1e8}
AGREEMENT = 1e-9


def _trajectory(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(n) * DT
    w = 2.0 * math.pi
    q = 0.012 + 1e-3 * (1.0 - np.cos(w * t)) + 1e-4  # always in contact, 0.1 to 2.1 mm deep
    return t, q, 1e-3 * w * np.sin(w * t), 1e-3 * w * w * np.cos(w * t)


def _rows(model: ContactModel, n: int, rng: np.random.Generator) -> tuple[list, list[float]]:
    _, q, v, a = _trajectory(n)
    x = q if model.estimates_contact_position else q - 0.012
    theta = [TRUE.get(name, -3000.0 * 0.012) for name in model.parameter_names]
    phi = [model.regressor(xi, vi, ai) for xi, vi, ai in zip(x, v, a, strict=True)]
    y = (np.asarray(phi) @ theta + 0.03 * rng.normal(size=n)).tolist()
    return [tuple(map(float, row)) for row in phi], y


def _best(run: Callable[[], object], repeat: int, n: int) -> float:
    best = math.inf
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - start)
    return best / n * 1e6


def _ours(name: str, n_params: int, phi: list, y: list[float]) -> Callable[[], object]:
    def run() -> object:
        est = make_estimator(name, n_params, p0=P0, **_options(name))
        update = est.update
        for row, target in zip(phi, y, strict=True):
            update(row, target)
        return est

    return run


def _options(name: str) -> dict[str, object]:
    if name == "rls":
        return {"forgetting": FORGETTING, "covariance_limit": math.inf}
    if name == "averaged_rls":
        return {"forgetting": FORGETTING, "window": 10}
    return {"window": 500}


def _padasip(n_params: int, phi: list, y: list[float]) -> tuple[Callable[[], object], list]:
    arrays = [np.array(row) for row in phi]
    result: list = []

    def run() -> object:
        f = pa.filters.FilterRLS(n_params, mu=FORGETTING, eps=1.0 / P0, w="zeros")
        for x, d in zip(arrays, y, strict=True):
            f.adapt(d, x)
        result[:] = [f.w.copy()]
        return f

    return run, result


def _pipeline(model_name: str, n: int) -> Callable[[], object]:
    t, q, v, _ = _trajectory(n)
    samples = [  # f̂ above the contact threshold throughout: every sample reaches the rls
        JointSample(ti, qi, vi, 5.0 + 3000.0 * (qi - 0.012))
        for ti, qi, vi in zip(t.tolist(), q.tolist(), v.tolist(), strict=True)
    ]

    def run() -> object:
        est = make_environment_estimator(model_name, "rls", force_lag_rad_s=300.0)
        update = est.update
        for s in samples:
            update(s)
        return est

    return run


def _throughput(bags: list[Path], repeat: int) -> list[tuple[str, int, float]]:
    """(bag, samples, best samples/s) of `teleop estimate`'s pipeline with its defaults."""
    rows = []
    for bag in bags:
        best = 0.0
        samples = 0
        for _ in range(repeat):
            start = time.perf_counter()
            result = estimate_bag(bag, EstimateConfig())
            wall = time.perf_counter() - start
            samples = result.samples
            best = max(best, samples / wall)
        rows.append((bag.name, samples, best))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--bag-seconds", type=float, default=20.0,
                        help="length of the simulated 5 kHz bags for the throughput run")
    args = parser.parse_args(argv)
    n, repeat = args.samples, args.repeat
    rng = np.random.default_rng(0)
    variants = sorted(ESTIMATORS)
    print(f"{n} samples per run, best of {repeat}; µs per sample")
    print(f"{'model':22s} n " + " ".join(f"{v:>18s}" for v in variants)
          + f" {'padasip':>8s} {'ratio':>6s} {'agree':>8s} {'pipeline':>9s}")
    failed = False
    speedups: dict[int, list[float]] = {}
    for model_name in sorted(CONTACT_MODELS):
        model = make_contact_model(model_name)
        k = len(model.parameter_names)
        phi, y = _rows(model, n, rng)
        costs = {v: _best(_ours(v, k, phi, y), repeat, n) for v in variants}
        run_pa, weights = _padasip(k, phi, y)
        cost_pa = _best(run_pa, repeat, n)
        ours = np.asarray(_ours("rls", k, phi, y)().theta)  # type: ignore[attr-defined]
        theirs = weights[0]
        rel = float(np.linalg.norm(ours - theirs) / np.linalg.norm(theirs))
        failed |= not rel <= AGREEMENT
        speedups.setdefault(k, []).append(cost_pa / costs["rls"])
        pipeline = _best(_pipeline(model_name, n), repeat, n)
        print(
            f"{model_name:22s} {k} " + " ".join(f"{costs[v]:18.2f}" for v in variants)
            + f" {cost_pa:8.2f} {cost_pa / costs['rls']:5.1f}x {rel:8.1e} {pipeline:9.2f}"
        )
    print("ratio = padasip FilterRLS.adapt / our rls; agree = ‖θ_ours − θ_padasip‖/‖θ_padasip‖;")
    print("pipeline = EnvironmentEstimator.update (detection, q̈, filter matching, rls)")
    for k, ratios in sorted(speedups.items()):
        verdict = "holds" if min(ratios) >= SPEEDUP_TARGET else "MISSED"
        print(f"rls vs padasip, {k} parameters: ≥ {min(ratios):.1f}× "
              f"(target {SPEEDUP_TARGET:g}×: {verdict})")

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        list(generate(estimation_experiments(args.bag_seconds), folder, 1, jobs=2))
        bags = sorted(p for p in folder.iterdir() if p.is_dir())
        rows = _throughput(bags, repeat)
    rows += _throughput(sorted(p for p in SAMPLE_BAGS.iterdir() if p.is_dir()), repeat)
    print(f"\nteleop estimate (spring_damper + rls, refined latch), best of {repeat}:")
    for name, samples, rate in rows:
        verdict = "holds" if rate >= THROUGHPUT_TARGET else "MISSED"
        print(f"  {name:32s} {samples:8d} samples {rate:10,.0f} samples/s "
              f"(target {THROUGHPUT_TARGET:,.0f}: {verdict})")
    if failed:
        print(f"estimates disagree with padasip beyond {AGREEMENT}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
