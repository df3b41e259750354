"""Offline environment estimation over a bag (`teleop estimate`), in constant memory.

`/slave/state` (JointState: q m, q̇ m/s, effort = RFOB force f̂ N, DESIGN's sign) is streamed in
chunks (`teleop_core.bag.decode.iter_joint_arrays`) through one `EnvironmentEstimator`. Per fed row
(in contact, after settling) the a-priori reconstruction ŷ = φᵀθ̂ (θ̂ before the row: the model
as the master would render it) is compared with y = f̂, and the row enters running Gram sums
ΦᵀΦ, ΦᵀY, YᵀY, from which the batch least-squares optimum over the same rows, min‖Y − Φθ‖, is
known at the end without storing them. Traces for figures and convergence times are decimated
and bounded: when `trace_points` are held, every other point is dropped and the stride doubles.

Measures (SI): `force_reconstruction_rmse_n` = rms(ŷ − y) over the fed rows; `batch_rmse_n` =
the batch optimum's residual rms over the same rows; `convergence_time_s[p]` = time from the
first fed row until parameter p stays within 10 % of its final value (trace resolution).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from teleop_core.bag.decode import iter_joint_arrays
from teleop_core.errors import BagError, ConfigError
from teleop_core.estimation.detection import DEFAULT_THRESHOLD_N
from teleop_core.estimation.estimator import EnvironmentEstimator, make_environment_estimator
from teleop_core.estimation.rls import SlidingWindowLS
from teleop_core.samples import JointSample
from teleop_core.wire import JointArrays

from teleop_core import topics

FloatArray = npt.NDArray[np.float64]

CONVERGENCE_BAND = 0.1
"""Relative band around the final value that a parameter must stay in to count as converged."""

DEFAULT_FORCE_LAG_RAD_S = 500.0
"""RFOB bandwidth g_r assumed for filter matching (rad/s): `ObserverConfig`'s default."""

CONTACT_POSITION = "contact_position"


@dataclass(frozen=True)
class EstimateConfig:
    """What `teleop estimate` runs; None = the estimator's default (see rls.py)."""

    model: str = "spring_damper"
    estimator: str = "rls"
    forgetting: float | None = None
    window: int | None = None
    contact_threshold_n: float = DEFAULT_THRESHOLD_N
    force_lag_rad_s: float | None = DEFAULT_FORCE_LAG_RAD_S
    contact_latch: str = "refined"
    topic: str = topics.SLAVE_STATE
    skip_nonfinite: bool = False
    trace_period_s: float = 0.002
    """Initial spacing of the figure traces (s); doubles whenever `trace_points` are held."""
    trace_points: int = 5000

    def build(self) -> EnvironmentEstimator:
        """The estimator; ConfigError naming the bad option."""
        if self.forgetting is not None and self.estimator == SlidingWindowLS.name:
            raise ConfigError(
                "forgetting factor λ does not apply to sliding_window_rls (it forgets by its "
                "window); use --window"
            )
        if self.window is not None and self.estimator not in ("averaged_rls",
                                                               SlidingWindowLS.name):
            raise ConfigError(
                f"window does not apply to {self.estimator!r}: only averaged_rls and "
                "sliding_window_rls have one"
            )
        if self.trace_points < 2 or not self.trace_period_s > 0.0:
            raise ConfigError(
                f"trace_points must be ≥ 2 and trace_period_s > 0, got {self.trace_points}, "
                f"{self.trace_period_s}"
            )
        return make_environment_estimator(
            self.model,
            self.estimator,
            forgetting=self.forgetting,
            window=self.window,
            contact_threshold_n=self.contact_threshold_n,
            force_lag_rad_s=self.force_lag_rad_s,
            contact_latch=self.contact_latch,
        )


@dataclass
class Trace:
    """Decimated signals for figures: time, measured and predicted force, θ̂ and q_e."""

    names: tuple[str, ...]
    stamp: list[float] = field(default_factory=list)
    measured: list[float] = field(default_factory=list)
    predicted: list[float] = field(default_factory=list)
    in_contact: list[float] = field(default_factory=list)
    values: list[tuple[float, ...]] = field(default_factory=list)
    """θ̂ by `names` (the model's parameters, then the contact position) per point."""

    def thin(self) -> None:
        """Keep every other point."""
        for name in ("stamp", "measured", "predicted", "in_contact", "values"):
            setattr(self, name, getattr(self, name)[::2])

    def column(self, name: str) -> FloatArray:
        """One parameter's trace."""
        i = self.names.index(name)
        return np.array([v[i] for v in self.values], dtype=float)


@dataclass
class EstimateResult:
    """Outcome of one run; `to_json()` is what `--json` prints."""

    bag: str
    config: EstimateConfig
    parameters: dict[str, float]
    force_reconstruction_rmse_n: float
    batch_rmse_n: float
    batch_parameters: dict[str, float]
    convergence_time_s: dict[str, float]
    samples: int
    contact_samples: int
    rejected: int
    duration_s: float
    wall_s: float
    trace: Trace

    @property
    def samples_per_s(self) -> float:
        """Throughput of the run (samples read per second of wall time)."""
        return self.samples / self.wall_s if self.wall_s > 0.0 else math.inf

    def to_json(self) -> dict[str, Any]:
        """The `--json` document: finite numbers, or null where a value does not exist."""
        document: dict[str, Any] = _json_safe({
            "bag": self.bag,
            "model": self.config.model,
            "estimator": self.config.estimator,
            "parameters": self.parameters,
            "force_reconstruction_rmse_n": self.force_reconstruction_rmse_n,
            "batch_rmse_n": self.batch_rmse_n,
            "batch_parameters": self.batch_parameters,
            "convergence_time_s": self.convergence_time_s,
            "samples": self.samples,
            "contact_samples": self.contact_samples,
            "rejected": self.rejected,
            "duration_s": self.duration_s,
            "settings": asdict(self.config),
        })
        return document


def _json_safe(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


class _Gram:
    """Running sums of the augmented Gram matrix [φ y]ᵀ[φ y] over the fed rows, by chunk."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.sums = np.zeros((n + 1, n + 1))
        self.count = 0

    def add(self, phi: FloatArray, y: FloatArray) -> None:
        """Rows φ (m × n) with targets y (m)."""
        x = np.column_stack((phi, y))
        self.sums += x.T @ x
        self.count += len(y)

    def solve(self) -> tuple[FloatArray, float]:
        """(θ*, rms residual) of the batch least-squares problem; NaN when underdetermined."""
        n = self.n
        if self.count <= n:
            return np.full(n, math.nan), math.nan
        a, b, yy = self.sums[:n, :n], self.sums[:n, n], self.sums[n, n]
        theta: FloatArray = np.linalg.lstsq(a, b, rcond=None)[0].astype(np.float64)
        ssr = max(float(yy - 2.0 * theta @ b + theta @ a @ theta), 0.0)
        return theta, math.sqrt(ssr / self.count)


def _check_finite(chunk: JointArrays, first: int, path: Path) -> None:
    block = np.vstack((chunk.stamp, chunk.position, chunk.velocity, chunk.effort))
    bad = ~np.isfinite(block)
    if bad.any():
        row, i = np.argwhere(bad)[0]
        field_name = ("stamp", "position", "velocity", "effort")[row]
        raise BagError(
            f"sample {first + i + 1} of bag {path} has a non-finite {field_name} "
            f"({block[row, i]}); pass --skip-nonfinite to skip such samples"
        )


def estimate_samples(
    chunks: Iterable[JointArrays], config: EstimateConfig, *, label: str = ""
) -> EstimateResult:
    """Run the estimator over `chunks` (see the module docstring); `label` names the source."""
    est = config.build()
    model = est.model
    n = len(model.parameter_names)
    names = (*model.parameter_names, CONTACT_POSITION)
    trace = Trace(names)
    period = config.trace_period_s
    next_trace = -math.inf
    gram = _Gram(n)
    sse = 0.0
    estimator = est.estimator
    theta = estimator.theta_tuple
    first_row = math.nan
    first_stamp = last_stamp = math.nan
    read = 0
    step = est.step
    start = time.perf_counter()
    for chunk in chunks:
        if not config.skip_nonfinite:
            _check_finite(chunk, read, Path(label))
        phis: list[tuple[float, ...]] = []
        ys: list[float] = []
        priors: list[tuple[float, ...]] = []
        for t, q, v, f in zip(chunk.stamp.tolist(), chunk.position.tolist(),
                              chunk.velocity.tolist(), chunk.effort.tolist(), strict=True):
            step(t, q, v, f)
            row = est.row
            if row is not None:
                if not phis and math.isnan(first_row):
                    first_row = t
                phis.append(row[0])
                ys.append(f)
                priors.append(theta)
                theta = estimator.theta_tuple
            if t >= next_trace:
                next_trace = t + period
                trace.stamp.append(t)
                trace.measured.append(f)
                trace.predicted.append(est.predicted_force(JointSample(t, q, v, f)))
                trace.in_contact.append(1.0 if est.in_contact else 0.0)
                trace.values.append((*theta, est.contact_position))
                if len(trace.stamp) >= config.trace_points:
                    trace.thin()
                    period *= 2.0
        read += len(chunk.stamp)
        if phis:
            x = np.asarray(phis, dtype=float)
            y = np.asarray(ys, dtype=float)
            e = y - np.einsum("ij,ij->i", x, np.asarray(priors, dtype=float))
            sse += float(e @ e)
            gram.add(x, y)
        if len(chunk.stamp):
            if math.isnan(first_stamp):
                first_stamp = float(chunk.stamp[0])
            last_stamp = float(chunk.stamp[-1])
    wall = time.perf_counter() - start
    fed = gram.count
    final = est.estimate(last_stamp if math.isfinite(last_stamp) else 0.0)
    parameters = {**final.parameters, CONTACT_POSITION: final.contact_position}
    batch_theta, batch_rmse = gram.solve()
    return EstimateResult(
        bag=label,
        config=config,
        parameters=parameters,
        force_reconstruction_rmse_n=math.sqrt(sse / fed) if fed else math.nan,
        batch_rmse_n=batch_rmse,
        batch_parameters=dict(zip(model.parameter_names, batch_theta.tolist(), strict=True)),
        convergence_time_s={
            name: convergence_time(trace.stamp, trace.column(name), first_row)
            for name in names
        },
        samples=read,
        contact_samples=est.contact_samples,
        rejected=est.rejected,
        duration_s=last_stamp - first_stamp if read else 0.0,
        wall_s=wall,
        trace=trace,
    )


def convergence_time(stamps: list[float], values: FloatArray, start: float) -> float:
    """Seconds from `start` until `values` stay within 10 % of their last value.

    0 when they never leave the band after `start`; NaN without a start or a finite final value.
    """
    if not stamps or math.isnan(start):
        return math.nan
    final = float(values[-1])
    if not math.isfinite(final):
        return math.nan
    t = np.asarray(stamps)
    after = t >= start
    outside = after & ~(np.abs(values - final) <= CONVERGENCE_BAND * abs(final))
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    settled = t[last + 1] if last + 1 < len(t) else t[last]
    return float(settled - start)


def estimate_bag(path: Path | str, config: EstimateConfig) -> EstimateResult:
    """`estimate_samples` over the `config.topic` of the bag at `path`."""
    path = Path(path)
    config.build()  # reject bad options before opening the bag
    return estimate_samples(iter_joint_arrays(path, config.topic), config, label=str(path))
