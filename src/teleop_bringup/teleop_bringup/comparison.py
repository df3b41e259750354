"""Contact models × estimators over a data set: the comparison of thesis 6.2.4.1.

Every bag of the folder is decoded once; each (model, estimator) pair then runs
`estimate.estimate_samples` over it with the same detection settings. Per pair, pooled over
the bags:

- `rmse_n`: force reconstruction rms over all fed rows (a-priori φᵀθ̂ against f̂), and
  `batch_ratio`: that rms over the rms of the per-bag batch least-squares optimum;
- `k_error`, `b_error`: median relative error of the final stiffness and damping against the
  ground truth, over the bags whose material is Kelvin–Voigt (the plastics and rubbers; a
  Hunt–Crossley sponge has no true k, b for these models);
- `q_e_error_m`: median |q̂_e − q_e| over all bags (the surface is known for every material);
- `convergence_s`: median time to stay within 10 % of the final value, per parameter;
- `third_positive`: fraction of bags whose final third parameter (mass, ν) is > 0;
- `row_cost_us`: cost of one `Estimator.update` (µs per fed row), timed on the rows of one
  bag, best of 3; `sample_cost_us`: wall time of the whole offline pipeline per sample
  (detection, filter matching, bookkeeping; decoding excluded).
Ground truth comes from the folder's `dataset.json` (written by `teleop dataset`); without it,
only the truth-free columns are filled.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from teleop_core.bag.decode import iter_joint_arrays
from teleop_core.errors import ConfigError
from teleop_core.estimation.rls import make_estimator
from teleop_core.samples import JointSample
from teleop_core.wire import JointArrays

from teleop_bringup.dataset import read_manifest
from teleop_bringup.estimate import CONTACT_POSITION, EstimateConfig, estimate_samples

MODELS = ("spring_damper", "mass_spring_damper", "hardening_spring")
"""The thesis' three contact models (5.9, 5.7, 5.8)."""
ESTIMATORS = ("rls", "averaged_rls", "sliding_window_rls")
"""The thesis' three estimators (5.11–5.18)."""


def bags_of(folder: Path) -> list[Path]:
    """The rosbag2 directories directly inside `folder`, sorted; ConfigError if none."""
    if not folder.is_dir():
        raise ConfigError(f"{folder} is not a folder of bags")
    bags = sorted(p for p in folder.iterdir() if (p / "metadata.yaml").is_file())
    if not bags:
        raise ConfigError(f"{folder} holds no bags (directories with metadata.yaml)")
    return bags


def load(path: Path, topic: str) -> JointArrays:
    """All JointState samples of `topic` in one set of arrays."""
    chunks = list(iter_joint_arrays(path, topic))
    if not chunks:
        empty = np.empty(0)
        return JointArrays(empty, empty, empty, empty, empty)
    return JointArrays(*(np.concatenate(column) for column in zip(*chunks, strict=True)))


@dataclass
class BagScore:
    """One (model, estimator) on one bag."""

    bag: str
    model: str
    estimator: str
    sse: float
    rows: int
    batch_rmse_n: float
    parameters: dict[str, float]
    convergence_s: dict[str, float]
    truth: dict[str, Any]
    sample_cost_us: float
    row_cost_us: float = math.nan


def _rows_cost(model: str, estimator: str, config: EstimateConfig, data: JointArrays) -> float:
    """µs per `Estimator.update` on the rows the pipeline feeds for this bag (best of 3)."""
    est = replace(config, model=model, estimator=estimator).build()
    rows: list[tuple[tuple[float, ...], float]] = []
    for sample in zip(data.stamp.tolist(), data.position.tolist(), data.velocity.tolist(),
                      data.effort.tolist(), strict=True):
        est.update(JointSample(*sample))
        if est.row is not None:
            rows.append(est.row)
    if not rows:
        return math.nan
    best = math.inf
    for _ in range(3):
        fresh = make_estimator(
            estimator, len(est.model.parameter_names), p0=est.model.initial_covariance,
            theta0=est.model.initial_theta,
        )
        update = fresh.update
        start = time.perf_counter()
        for phi, y in rows:
            update(phi, y)
        best = min(best, time.perf_counter() - start)
    return best / len(rows) * 1e6


def score_bag(
    path: Path, truth: dict[str, Any], config: EstimateConfig,
    models: Sequence[str], estimators: Sequence[str], time_rows: bool,
) -> list[BagScore]:
    """Every (model, estimator) pair over the bag at `path`."""
    data = load(path, config.topic)
    scores = []
    for model in models:
        for estimator in estimators:
            pair = replace(config, model=model, estimator=estimator)
            start = time.perf_counter()
            result = estimate_samples([data], pair, label=str(path))
            wall = time.perf_counter() - start
            rmse = result.force_reconstruction_rmse_n
            scores.append(BagScore(
                bag=path.name,
                model=model,
                estimator=estimator,
                sse=rmse * rmse * result.contact_samples if result.contact_samples else 0.0,
                rows=result.contact_samples,
                batch_rmse_n=result.batch_rmse_n,
                parameters=result.parameters,
                convergence_s=result.convergence_time_s,
                truth=truth,
                sample_cost_us=wall / max(result.samples, 1) * 1e6,
                row_cost_us=(_rows_cost(model, estimator, config, data) if time_rows
                             else math.nan),
            ))
    return scores


@dataclass
class PairSummary:
    """One row of the comparison table (module docstring)."""

    model: str
    estimator: str
    bags: int
    rmse_n: float
    batch_ratio: float
    k_error: float
    b_error: float
    q_e_error_m: float
    convergence_s: dict[str, float]
    third_positive: float
    row_cost_us: float
    sample_cost_us: float


@dataclass
class Comparison:
    """All pairs, plus the per-bag scores they summarise."""

    folder: str
    pairs: list[PairSummary]
    scores: list[BagScore] = field(repr=False)
    wall_s: float = 0.0


def _median(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.median(finite)) if finite else math.nan


def _rel(value: float, truth: float) -> float:
    return abs(value / truth - 1.0) if truth else math.nan


def summarise(scores: list[BagScore], model: str, estimator: str) -> PairSummary:
    """Pool the bag scores of one pair."""
    mine = [s for s in scores if s.model == model and s.estimator == estimator]
    rows = sum(s.rows for s in mine)
    rmse = math.sqrt(sum(s.sse for s in mine) / rows) if rows else math.nan
    batch_sse = sum(s.batch_rmse_n**2 * s.rows for s in mine if math.isfinite(s.batch_rmse_n))
    batch = math.sqrt(batch_sse / rows) if rows else math.nan
    kv = [s for s in mine if s.truth.get("law") == "kelvin_voigt" and s.rows]
    third = [n for n in ("mass", "hardening") if mine and n in mine[0].parameters]
    positive = (
        float(np.mean([s.parameters[third[0]] > 0.0 for s in mine if s.rows]))
        if third and any(s.rows for s in mine) else math.nan
    )
    names = list(mine[0].convergence_s) if mine else []
    return PairSummary(
        model=model,
        estimator=estimator,
        bags=len([s for s in mine if s.rows]),
        rmse_n=rmse,
        batch_ratio=rmse / batch if batch else math.nan,
        k_error=_median([_rel(s.parameters["stiffness"], s.truth["stiffness"]) for s in kv]),
        b_error=_median([_rel(s.parameters["damping"], s.truth["damping"]) for s in kv]),
        q_e_error_m=_median([
            abs(s.parameters[CONTACT_POSITION] - s.truth["contact_position_m"])
            for s in mine if s.rows and "contact_position_m" in s.truth
        ]),
        convergence_s={n: _median([s.convergence_s[n] for s in mine if s.rows]) for n in names},
        third_positive=positive,
        row_cost_us=_median([s.row_cost_us for s in mine]),
        sample_cost_us=_median([s.sample_cost_us for s in mine if s.rows]),
    )


def compare(
    folder: Path,
    config: EstimateConfig,
    *,
    models: Sequence[str] = MODELS,
    estimators: Sequence[str] = ESTIMATORS,
    jobs: int = 0,
    timing_bags: int = 3,
) -> Comparison:
    """Run every pair over every bag of `folder` (`jobs` processes; 0 = one per core).

    Per-row costs are timed on the first `timing_bags` bags only (they do not depend on the
    data); all other measures use every bag.
    """
    for pair in ((m, e) for m in models for e in estimators):
        replace(config, model=pair[0], estimator=pair[1]).build()  # fail before any work
    bags = bags_of(folder)
    truth = read_manifest(folder)
    jobs = jobs or os.cpu_count() or 1
    start = time.perf_counter()
    args = [(p, truth.get(p.name, {}), config, tuple(models), tuple(estimators),
             i < timing_bags) for i, p in enumerate(bags)]
    if jobs == 1:
        per_bag = [score_bag(*a) for a in args]
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            per_bag = list(pool.map(score_bag, *zip(*args, strict=True)))
    scores = [s for bag in per_bag for s in bag]
    pairs = [summarise(scores, m, e) for m in models for e in estimators]
    return Comparison(str(folder), pairs, scores, time.perf_counter() - start)


def _pct(x: float) -> str:
    return f"{100.0 * x:7.1f}" if math.isfinite(x) else "      -"


def _num(x: float, fmt: str = "8.3f") -> str:
    width = int(fmt.split(".", maxsplit=1)[0])
    return format(x, fmt) if math.isfinite(x) else " " * (width - 1) + "-"


def format_table(comparison: Comparison) -> str:
    """The comparison as the text table `teleop compare` prints."""
    head = (f"{'model':20s} {'estimator':18s} {'bags':>4s} {'rmse N':>8s} {'×batch':>7s} "
            f"{'k err%':>7s} {'b err%':>7s} {'q_e µm':>7s} {'t_k s':>7s} {'t_b s':>7s} "
            f"{'t_3rd s':>7s} {'3rd>0':>6s} {'µs/row':>7s} {'µs/smp':>7s}")
    lines = [f"{comparison.folder}: {len(comparison.pairs)} pairs, "
             f"{len({s.bag for s in comparison.scores})} bags, {comparison.wall_s:.1f} s",
             head, "-" * len(head)]
    for p in comparison.pairs:
        third = [n for n in p.convergence_s if n in ("mass", "hardening")]
        t3 = p.convergence_s[third[0]] if third else math.nan
        lines.append(
            f"{p.model:20s} {p.estimator:18s} {p.bags:4d} {_num(p.rmse_n)} "
            f"{_num(p.batch_ratio, '7.2f')} {_pct(p.k_error)} {_pct(p.b_error)} "
            f"{_num(p.q_e_error_m * 1e6, '7.0f')} "
            f"{_num(p.convergence_s.get('stiffness', math.nan), '7.3f')} "
            f"{_num(p.convergence_s.get('damping', math.nan), '7.3f')} {_num(t3, '7.3f')} "
            f"{_num(p.third_positive, '6.2f')} {_num(p.row_cost_us, '7.2f')} "
            f"{_num(p.sample_cost_us, '7.2f')}"
        )
    lines.append(
        "rmse: force reconstruction rms over all fed rows; ×batch: over the batch LS optimum; "
        "k/b err: median over Kelvin–Voigt bags;\nq_e: median surface error; t_*: median time "
        "to stay within 10 % of the final value; 3rd>0: bags with final mass / ν > 0;\n"
        "µs/row: Estimator.update per fed row; µs/smp: whole offline pipeline per sample."
    )
    return "\n".join(lines)


def to_json(comparison: Comparison) -> dict[str, Any]:
    """The comparison as a JSON-ready document (null for undefined values)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        return v

    return {
        "folder": comparison.folder,
        "wall_s": comparison.wall_s,
        "pairs": [clean(vars(p)) for p in comparison.pairs],
    }
