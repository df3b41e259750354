"""Online least-squares estimators for Φθ = Y (5.10), one regressor row φ and target y per call.

- ``rls`` (5.11–5.13), exponentially weighted RLS in its standard form::

      K = P φ / (λ + φᵀ P φ),   θ ← θ + K (y − φᵀ θ),   P ← (P − K φᵀ P) / λ

  The thesis prints (5.12) K = P_{i+1} φ λ and (5.13) with λ⁻¹ in the denominator but never
  divides P by λ; as printed, P only shrinks and the estimator does not forget. We implement the
  textbook recursion, which minimises Σ λ^{N−i} (y_i − φ_iᵀ θ)² plus a prior term.
- ``averaged_rls`` (5.14–5.15): the same recursion fed with the means of the last r rows and
  targets (running sums over a ring buffer, O(1) per sample; r/2 samples of lag).
- ``sliding_window_rls`` (5.16–5.18; (5.18) is garbled): the exact least-squares solution over
  the last r rows, from running window sums of ΦᵀΦ, ΦᵀY, YᵀY (add the new row, subtract the
  leaving one) solved afresh every sample.

Common behaviour. θ starts at θ0 with prior covariance P0 = diag(p0); every estimate is the
minimiser of the data cost plus (θ − θ0)ᵀ P0⁻¹ (θ − θ0) (forgotten at rate λ for the RLS
variants), so a large P0 gives plain least squares. Rows or targets that are not finite are
skipped and counted in `rejected`, never raised. Anti-windup: a step forgets (divides P by λ)
only while the normalised trace tr(P0⁻¹ P) is below `covariance_limit` (default n, its initial
value); otherwise it is an ordinary λ = 1 step, so under poor excitation P stays bounded by
covariance_limit/λ in those units instead of growing like λ^{−N}. Running window sums are
recomputed exactly from the buffer once every r samples, which bounds rounding drift.

Directional forgetting (`directional_forgetting=True`, rls and averaged_rls; after Bittanti,
Bolzern & Campi, IEEE TAC 35(12), 1990). Exponential forgetting discounts the information
R = P⁻¹ in every direction, also in those the current rows do not excite: in a static contact
hold (q̇ ≈ 0) the damping, and in an affine fit the split between stiffness and offset, are
forgotten and then follow the noise (wind-up). Directional forgetting discounts only the
information along the current row,

    R ← R − (1 − λ) φ φᵀ / (φᵀ P φ) + φ φᵀ        (R − (1−λ)φφᵀ/φᵀPφ ⪰ λR, so R stays > 0)

which keeps the gain K = P φ / (λ + φᵀPφ) of the standard recursion and changes only the
covariance step: P ← P − s K φᵀ P with s = 1 − (1 − λ)/(φᵀPφ), no division by λ. In a direction
the rows keep exciting, information settles where it would under exponential forgetting; in one
they stop exciting, it is kept. σ̂² still forgets at λ (J and N_eff below).

`uncertainty()` is the one-standard-deviation error of θ, sqrt(diag(P) σ̂²), with σ̂² the residual
variance estimate J/(N_eff − n): J is the minimised (weighted) cost and N_eff = Σ λ^k the
effective sample count (NaN until N_eff > n). It is exact for λ = 1 and the window.

The numerical kernels live in `rls_kernels`: for n ≤ 3 the recursions run hand-unrolled on plain
Python floats (no per-sample numpy overhead); other n use numpy. Counters `samples` and
`rejected` count over the estimator's lifetime; `reset` restarts the estimate, not the counters.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from teleop_core.errors import ConfigError, EstimationError
from teleop_core.estimation.rls_kernels import FloatArray, Ring, make_recursion, make_window, sigma

DEFAULT_P0 = 1e6
"""Prior covariance diagonal used when none is given (suits regressors of order one)."""


class Estimator(Protocol):
    """An online estimator of θ in y = φᵀθ + noise."""

    @property
    def n_params(self) -> int:
        """Number of parameters n."""
        ...

    @property
    def theta(self) -> FloatArray:
        """Current estimate θ̂ (a copy)."""
        ...

    @property
    def theta_tuple(self) -> tuple[float, ...]:
        """θ̂ as plain floats (cheap, for per-sample code)."""
        ...

    @property
    def covariance(self) -> FloatArray:
        """Unscaled covariance P, n × n (a copy); Cov(θ̂) ≈ σ̂² P."""
        ...

    @property
    def samples(self) -> int:
        """Rows accepted so far."""
        ...

    @property
    def rejected(self) -> int:
        """Rows skipped because φ or y was not finite."""
        ...

    def update(self, phi: Sequence[float], y: float) -> None:
        """Take one regressor row φ (length n) and target y."""
        ...

    def uncertainty(self) -> FloatArray:
        """One-sigma uncertainty per parameter, sqrt(diag(P) σ̂²); NaN while unknown."""
        ...

    def reset(self, theta0: Sequence[float] | None = None) -> None:
        """Restart from θ0 (default: the constructor's) with the prior covariance P0."""
        ...


def _n_params(n_params: int) -> int:
    if isinstance(n_params, bool) or not isinstance(n_params, int) or n_params < 1:
        raise ConfigError(f"n_params must be an integer ≥ 1, got {n_params!r}")
    return n_params


def _forgetting(forgetting: float) -> float:
    if not (isinstance(forgetting, int | float) and 0.0 < forgetting <= 1.0):
        raise ConfigError(f"forgetting factor λ must be in (0, 1], got {forgetting!r}")
    return float(forgetting)


def _p0(p0: float | Sequence[float], n: int) -> tuple[float, ...]:
    values = (p0,) * n if isinstance(p0, int | float) else tuple(p0)
    if len(values) != n or not all(
        isinstance(v, int | float) and math.isfinite(v) and v > 0.0 for v in values
    ):
        raise ConfigError(f"p0 must be one or {n} finite positive numbers, got {p0!r}")
    return tuple(float(v) for v in values)


def _theta(theta0: Sequence[float] | None, n: int, what: str = "theta0") -> tuple[float, ...]:
    if theta0 is None:
        return (0.0,) * n
    values = tuple(float(v) for v in theta0)
    if len(values) != n or not all(map(math.isfinite, values)):
        raise ConfigError(f"{what} must be {n} finite numbers, got {theta0!r}")
    return values


def _covariance_limit(limit: float | None, n: int) -> float:
    if limit is None:
        return float(n)
    if not (isinstance(limit, int | float) and limit > 0.0) or math.isnan(limit):
        raise ConfigError(f"covariance_limit must be > 0 (may be inf), got {limit!r}")
    return float(limit)


def _window(window: int, n: int) -> int:
    if isinstance(window, bool) or not isinstance(window, int):
        raise ConfigError(f"window must be an integer number of samples, got {window!r}")
    if window < n:
        raise ConfigError(
            f"window {window} is shorter than the {n} parameters: the least-squares problem "
            "over the window would be underdetermined"
        )
    return window


class _RecursiveBase:
    """θ, P and counters shared by the two covariance-form estimators."""

    def __init__(
        self,
        n_params: int,
        forgetting: float,
        p0: float | Sequence[float],
        covariance_limit: float | None,
        theta0: Sequence[float] | None,
        directional_forgetting: bool,
    ) -> None:
        self._n = _n_params(n_params)
        self.forgetting = _forgetting(forgetting)
        if not isinstance(directional_forgetting, bool):
            raise ConfigError(
                f"directional_forgetting must be True or False, got {directional_forgetting!r}"
            )
        self.directional_forgetting = directional_forgetting
        self._theta0 = _theta(theta0, self._n)
        self._rec = make_recursion(
            self._n, self.forgetting, _covariance_limit(covariance_limit, self._n),
            _p0(p0, self._n), self.directional_forgetting,
        )
        self._rec.restart(self._theta0)
        self._samples = 0
        self._rejected = 0

    @property
    def n_params(self) -> int:
        return self._n

    @property
    def theta(self) -> FloatArray:
        return np.array(self._rec.theta(), dtype=float)

    @property
    def theta_tuple(self) -> tuple[float, ...]:
        return self._rec.theta()

    @property
    def covariance(self) -> FloatArray:
        return self._rec.matrix()

    @property
    def samples(self) -> int:
        return self._samples

    @property
    def rejected(self) -> int:
        return self._rejected

    def uncertainty(self) -> FloatArray:
        return self._rec.uncertainty(self._n)

    def reset(self, theta0: Sequence[float] | None = None) -> None:
        self._rec.restart(self._theta0 if theta0 is None else _theta(theta0, self._n))

    def _length_error(self, phi: Sequence[float]) -> EstimationError:
        return EstimationError(f"regressor has {len(phi)} entries, expected {self._n}")


class RecursiveLeastSquares(_RecursiveBase):
    """Single-sample RLS with forgetting factor λ (5.11–5.13, standard form, see module doc);
    exponential forgetting as in the thesis, or directional (`directional_forgetting`)."""

    name = "rls"

    def __init__(
        self,
        n_params: int,
        *,
        forgetting: float = 0.999,
        p0: float | Sequence[float] = DEFAULT_P0,
        covariance_limit: float | None = None,
        theta0: Sequence[float] | None = None,
        directional_forgetting: bool = False,
    ) -> None:
        super().__init__(
            n_params, forgetting, p0, covariance_limit, theta0, directional_forgetting
        )

    def update(self, phi: Sequence[float], y: float) -> None:
        try:
            accepted = self._rec.step(phi, y)
        except ValueError:
            raise self._length_error(phi) from None
        if accepted:
            self._samples += 1
        else:
            self._rejected += 1


class AveragedRLS(_RecursiveBase):
    """Averaged-parameter RLS (5.14–5.15): the RLS recursion on means of the last r rows.

    Until r rows have arrived the means are over the rows so far.
    """

    name = "averaged_rls"

    def __init__(
        self,
        n_params: int,
        *,
        window: int = 10,
        forgetting: float = 0.999,
        p0: float | Sequence[float] = DEFAULT_P0,
        covariance_limit: float | None = None,
        theta0: Sequence[float] | None = None,
        directional_forgetting: bool = False,
    ) -> None:
        super().__init__(
            n_params, forgetting, p0, covariance_limit, theta0, directional_forgetting
        )
        self.window = _window(window, self._n)
        self._ring = Ring(self.window)
        self._sums = [0.0] * (self._n + 1)

    def update(self, phi: Sequence[float], y: float) -> None:
        if len(phi) != self._n:
            raise self._length_error(phi)
        if not math.isfinite(sum(phi, y)):  # any inf or NaN entry makes the sum non-finite
            self._rejected += 1
            return
        row = (*phi, y)
        ring = self._ring
        old = ring.push(row)
        if ring.wrapped:
            sums = [math.fsum(column) for column in zip(*ring.rows, strict=True)]
        elif old is None:
            sums = [s + v for s, v in zip(self._sums, row, strict=True)]
        else:
            sums = [s + (v - o) for s, v, o in zip(self._sums, row, old, strict=True)]
        self._sums = sums
        scale = 1.0 / ring.count
        if self._rec.step([s * scale for s in sums[:-1]], sums[-1] * scale):
            self._samples += 1
        else:  # finite rows whose mean still overflows
            self._rejected += 1

    def reset(self, theta0: Sequence[float] | None = None) -> None:
        super().reset(theta0)
        self._ring.clear()
        self._sums = [0.0] * (self._n + 1)


class SlidingWindowLS:
    """Sliding-window least squares (5.16–5.18): exact LS over the last r rows (module doc)."""

    name = "sliding_window_rls"

    def __init__(
        self,
        n_params: int,
        *,
        window: int = 500,
        p0: float | Sequence[float] = DEFAULT_P0,
        theta0: Sequence[float] | None = None,
    ) -> None:
        self._n = _n_params(n_params)
        self.window = _window(window, self._n)
        self._theta0 = _theta(theta0, self._n)
        self._win = make_window(self._n, _p0(p0, self._n))
        self._win.restart(self._theta0)
        self._ring = Ring(self.window)
        self._samples = 0
        self._rejected = 0

    @property
    def n_params(self) -> int:
        return self._n

    @property
    def theta(self) -> FloatArray:
        return np.array(self._win.theta(), dtype=float)

    @property
    def theta_tuple(self) -> tuple[float, ...]:
        return self._win.theta()

    @property
    def covariance(self) -> FloatArray:
        return self._win.matrix()

    @property
    def samples(self) -> int:
        return self._samples

    @property
    def rejected(self) -> int:
        return self._rejected

    def update(self, phi: Sequence[float], y: float) -> None:
        if len(phi) != self._n:
            raise EstimationError(f"regressor has {len(phi)} entries, expected {self._n}")
        if not math.isfinite(sum(phi, y)):  # any inf or NaN entry makes the sum non-finite
            self._rejected += 1
            return
        row = (*phi, y)
        ring = self._ring
        old = ring.push(row)
        if ring.wrapped:
            self._win.load(ring.rows)
        else:
            self._win.slide(row, old)
        self._samples += 1

    def uncertainty(self) -> FloatArray:
        return sigma(
            np.diag(self._win.matrix()).tolist(),
            self._win.residual_cost(),
            float(self._ring.count - self._n),
        )

    def reset(self, theta0: Sequence[float] | None = None) -> None:
        self._win.restart(self._theta0 if theta0 is None else _theta(theta0, self._n))
        self._ring.clear()


ESTIMATORS: dict[str, Callable[..., Estimator]] = {
    RecursiveLeastSquares.name: RecursiveLeastSquares,
    AveragedRLS.name: AveragedRLS,
    SlidingWindowLS.name: SlidingWindowLS,
}
"""Estimators by name; each takes n_params and keyword options."""


def make_estimator(name: str, n_params: int, **options: object) -> Estimator:
    """Build the estimator `name` for n_params parameters; bad names or options → ConfigError."""
    try:
        factory = ESTIMATORS[name]
    except KeyError:
        raise ConfigError(
            f"unknown estimator {name!r}; known: {', '.join(sorted(ESTIMATORS))}"
        ) from None
    try:
        return factory(n_params, **options)
    except TypeError as exc:
        raise ConfigError(f"estimator {name!r}: bad options {options!r} ({exc})") from None
