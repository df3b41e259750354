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

For n ≤ 3 the recursions run on plain Python floats (no per-sample numpy overhead); other n use
numpy. Counters `samples` and `rejected` count over the estimator's lifetime; `reset` restarts the
estimate, not the counters.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import numpy.typing as npt

from teleop_core.errors import ConfigError, EstimationError

FloatArray = npt.NDArray[np.float64]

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


def _sigma(diagonal: Sequence[float], cost: float, dof: float) -> FloatArray:
    if not dof > 0.0:
        return np.full(len(diagonal), math.nan)
    var = max(cost, 0.0) / dof
    sigma: FloatArray = np.sqrt(np.maximum(np.asarray(diagonal, dtype=float), 0.0) * var)
    return sigma


# --- covariance-form recursion (rls, averaged_rls) ------------------------------------------


class _Recursion(ABC):
    """One exponentially weighted RLS recursion; `step` returns False for a non-finite row.

    Also tracks the minimised cost J ← λ_k (J + e²/(λ_k + φᵀPφ)) and N_eff ← λ_k N_eff + 1,
    λ_k being the forgetting actually applied (1 when the anti-windup bound holds it off).
    """

    __slots__ = ("cost", "directional", "forgetting", "limit", "p0", "weight")

    def __init__(
        self, forgetting: float, limit: float, p0: tuple[float, ...], directional: bool
    ) -> None:
        self.forgetting = forgetting
        self.limit = limit
        self.p0 = p0
        self.directional = directional
        self.cost = 0.0
        self.weight = 0.0

    def restart(self, theta0: tuple[float, ...]) -> None:
        self.cost = 0.0
        self.weight = 0.0
        self._load(theta0)

    @abstractmethod
    def _load(self, theta0: tuple[float, ...]) -> None: ...

    @abstractmethod
    def step(self, phi: Sequence[float], y: float) -> bool: ...

    @abstractmethod
    def theta(self) -> tuple[float, ...]: ...

    @abstractmethod
    def matrix(self) -> FloatArray: ...

    def uncertainty(self, n: int) -> FloatArray:
        return _sigma(np.diag(self.matrix()).tolist(), self.cost, self.weight - n)


class _Recursion2(_Recursion):
    __slots__ = ("_p", "_t", "_w")

    def __init__(
        self, forgetting: float, limit: float, p0: tuple[float, ...], directional: bool
    ) -> None:
        super().__init__(forgetting, limit, p0, directional)
        self._w = (1.0 / p0[0], 1.0 / p0[1])

    def _load(self, theta0: tuple[float, ...]) -> None:
        self._t = theta0
        self._p = (self.p0[0], 0.0, self.p0[1])

    def step(self, phi: Sequence[float], y: float) -> bool:
        a, b = phi
        p00, p01, p11 = self._p
        t0, t1 = self._t
        w0, w1 = self._w
        lam = self.forgetting if p00 * w0 + p11 * w1 < self.limit else 1.0
        g0 = p00 * a + p01 * b
        g1 = p01 * a + p11 * b
        den = lam + a * g0 + b * g1
        e = y - (t0 * a + t1 * b)
        if not math.isfinite(e + den):  # a non-finite φ or y makes e or den non-finite
            return False
        inv = 1.0 / den
        k0 = g0 * inv
        k1 = g1 * inv
        self._t = (t0 + k0 * e, t1 + k1 * e)
        s, f = _shares(lam, den, self.directional)
        k0 *= s
        k1 *= s
        self._p = ((p00 - k0 * g0) * f, (p01 - k0 * g1) * f, (p11 - k1 * g1) * f)
        self.cost = lam * (self.cost + e * e * inv)
        self.weight = lam * self.weight + 1.0
        return True

    def theta(self) -> tuple[float, ...]:
        return self._t

    def matrix(self) -> FloatArray:
        p00, p01, p11 = self._p
        return np.array([[p00, p01], [p01, p11]])


class _Recursion3(_Recursion):
    __slots__ = ("_p", "_t", "_w")

    def __init__(
        self, forgetting: float, limit: float, p0: tuple[float, ...], directional: bool
    ) -> None:
        super().__init__(forgetting, limit, p0, directional)
        self._w = (1.0 / p0[0], 1.0 / p0[1], 1.0 / p0[2])

    def _load(self, theta0: tuple[float, ...]) -> None:
        self._t = theta0
        self._p = (self.p0[0], 0.0, 0.0, self.p0[1], 0.0, self.p0[2])

    def step(self, phi: Sequence[float], y: float) -> bool:
        a, b, c = phi
        p00, p01, p02, p11, p12, p22 = self._p
        t0, t1, t2 = self._t
        w0, w1, w2 = self._w
        lam = self.forgetting if p00 * w0 + p11 * w1 + p22 * w2 < self.limit else 1.0
        g0 = p00 * a + p01 * b + p02 * c
        g1 = p01 * a + p11 * b + p12 * c
        g2 = p02 * a + p12 * b + p22 * c
        den = lam + a * g0 + b * g1 + c * g2
        e = y - (t0 * a + t1 * b + t2 * c)
        if not math.isfinite(e + den):  # a non-finite φ or y makes e or den non-finite
            return False
        inv = 1.0 / den
        k0 = g0 * inv
        k1 = g1 * inv
        k2 = g2 * inv
        self._t = (t0 + k0 * e, t1 + k1 * e, t2 + k2 * e)
        s, f = _shares(lam, den, self.directional)
        k0 *= s
        k1 *= s
        k2 *= s
        self._p = (
            (p00 - k0 * g0) * f,
            (p01 - k0 * g1) * f,
            (p02 - k0 * g2) * f,
            (p11 - k1 * g1) * f,
            (p12 - k1 * g2) * f,
            (p22 - k2 * g2) * f,
        )
        self.cost = lam * (self.cost + e * e * inv)
        self.weight = lam * self.weight + 1.0
        return True

    def theta(self) -> tuple[float, ...]:
        return self._t

    def matrix(self) -> FloatArray:
        p00, p01, p02, p11, p12, p22 = self._p
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])


class _RecursionN(_Recursion):
    __slots__ = ("_p", "_t", "_w")

    def __init__(
        self, forgetting: float, limit: float, p0: tuple[float, ...], directional: bool
    ) -> None:
        super().__init__(forgetting, limit, p0, directional)
        self._w = 1.0 / np.asarray(p0)

    def _load(self, theta0: tuple[float, ...]) -> None:
        self._t = np.array(theta0, dtype=float)
        self._p = np.diag(np.asarray(self.p0, dtype=float))

    def step(self, phi: Sequence[float], y: float) -> bool:
        x = np.asarray(phi, dtype=float)
        if not (math.isfinite(y) and np.isfinite(x).all()):
            return False
        P = self._p
        lam = self.forgetting if float(np.diag(P) @ self._w) < self.limit else 1.0
        g = P @ x
        den = lam + float(x @ g)
        e = y - float(self._t @ x)
        if not math.isfinite(e + den):  # overflow
            return False
        self._t += g * (e / den)
        s, f = _shares(lam, den, self.directional)
        P -= np.outer(g, g) * (s / den)  # g gᵀ keeps P exactly symmetric
        if f != 1.0:
            P *= f
        self.cost = lam * (self.cost + e * e / den)
        self.weight = lam * self.weight + 1.0
        return True

    def theta(self) -> tuple[float, ...]:
        return tuple(self._t.tolist())

    def matrix(self) -> FloatArray:
        return self._p.copy()


def _shares(lam: float, den: float, directional: bool) -> tuple[float, float]:
    """(s, f) of the covariance step P ← (P − s·P φ φᵀ P / den) · f, den = λ + φᵀPφ.

    Exponential forgetting: s = 1, f = 1/λ. Directional: s = 1 − (1 − λ)/φᵀPφ, f = 1, which
    forgets only the information along φ (module doc); s = 1 when φᵀPφ = 0 (φ = 0).
    """
    if not directional or lam == 1.0:
        return 1.0, 1.0 / lam
    r = den - lam
    return (1.0 - (1.0 - lam) / r if r > 0.0 else 1.0), 1.0


def _recursion(
    n: int, forgetting: float, limit: float, p0: tuple[float, ...], directional: bool
) -> _Recursion:
    kind = {2: _Recursion2, 3: _Recursion3}.get(n, _RecursionN)
    return kind(forgetting, limit, p0, directional)


class _Ring:
    """Fixed-size buffer of the last `size` rows; `push` returns the row it evicts."""

    __slots__ = ("count", "index", "rows", "size")

    def __init__(self, size: int) -> None:
        self.size = size
        self.clear()

    def clear(self) -> None:
        self.rows: list[tuple[float, ...]] = [()] * self.size
        self.index = 0
        self.count = 0

    def push(self, row: tuple[float, ...]) -> tuple[float, ...] | None:
        old = self.rows[self.index] if self.count == self.size else None
        self.rows[self.index] = row
        self.index += 1
        if self.index == self.size:
            self.index = 0
        if self.count < self.size:
            self.count += 1
        return old

    @property
    def wrapped(self) -> bool:
        """True right after a push that completed a full turn of the buffer."""
        return self.index == 0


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
        self._rec = _recursion(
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
        self._ring = _Ring(self.window)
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


# --- information-form window (sliding_window_rls) -------------------------------------------


class _Window(ABC):
    """Window sums of the augmented Gram matrix [φ; y][φ; y]ᵀ and the regularised solution.

    θ solves (ΦᵀΦ + W) θ = ΦᵀY + W θ0 with W = P0⁻¹, P = (ΦᵀΦ + W)⁻¹. When the system is not
    positive definite numerically, the previous solution is kept.
    """

    __slots__ = ("prior", "prior_theta")

    def __init__(self, p0: tuple[float, ...]) -> None:
        self.prior = tuple(1.0 / v for v in p0)
        self.prior_theta: tuple[float, ...] = ()

    @abstractmethod
    def restart(self, theta0: tuple[float, ...]) -> None: ...

    @abstractmethod
    def slide(self, new: tuple[float, ...], old: tuple[float, ...] | None) -> None: ...

    @abstractmethod
    def load(self, rows: list[tuple[float, ...]]) -> None:
        """Replace the running sums by exact ones over `rows`."""
        ...

    @abstractmethod
    def theta(self) -> tuple[float, ...]: ...

    @abstractmethod
    def matrix(self) -> FloatArray: ...

    @abstractmethod
    def gram(self) -> FloatArray:
        """The augmented window Gram matrix, (n+1) × (n+1), without the prior."""
        ...

    def residual_cost(self) -> float:
        """Σ (y − φᵀθ̂)² over the window."""
        a = self.gram()
        n = a.shape[0] - 1
        t = np.asarray(self.theta())
        return float(a[n, n] - 2.0 * t @ a[:n, n] + t @ a[:n, :n] @ t)


class _Window2(_Window):
    __slots__ = ("_p", "_s", "_t")
    _s: tuple[float, ...]

    def restart(self, theta0: tuple[float, ...]) -> None:
        self.prior_theta = theta0
        self._s = (0.0,) * 6
        self._t = theta0
        self._p = (1.0 / self.prior[0], 0.0, 1.0 / self.prior[1])

    def slide(self, new: tuple[float, ...], old: tuple[float, ...] | None) -> None:
        r00, r01, r11, b0, b1, yy = self._s
        a, b, y = new
        r00 += a * a
        r01 += a * b
        r11 += b * b
        b0 += a * y
        b1 += b * y
        yy += y * y
        if old is not None:
            a, b, y = old
            r00 -= a * a
            r01 -= a * b
            r11 -= b * b
            b0 -= a * y
            b1 -= b * y
            yy -= y * y
        self._s = (r00, r01, r11, b0, b1, yy)
        self._solve()

    def load(self, rows: list[tuple[float, ...]]) -> None:
        x = np.array(rows, dtype=float)
        a = x.T @ x
        self._s = tuple(
            float(a[i, j]) for i, j in ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))
        )
        self._solve()

    def _solve(self) -> None:
        r00, r01, r11, b0, b1, _ = self._s
        w0, w1 = self.prior
        u0, u1 = self.prior_theta
        m00 = r00 + w0
        m11 = r11 + w1
        det = m00 * m11 - r01 * r01
        if not det > 0.0:
            return
        inv = 1.0 / det
        p00 = m11 * inv
        p01 = -r01 * inv
        p11 = m00 * inv
        c0 = b0 + w0 * u0
        c1 = b1 + w1 * u1
        self._p = (p00, p01, p11)
        self._t = (p00 * c0 + p01 * c1, p01 * c0 + p11 * c1)

    def theta(self) -> tuple[float, ...]:
        return self._t

    def matrix(self) -> FloatArray:
        p00, p01, p11 = self._p
        return np.array([[p00, p01], [p01, p11]])

    def gram(self) -> FloatArray:
        r00, r01, r11, b0, b1, yy = self._s
        return np.array([[r00, r01, b0], [r01, r11, b1], [b0, b1, yy]])


class _Window3(_Window):
    __slots__ = ("_p", "_s", "_t")
    _s: tuple[float, ...]

    def restart(self, theta0: tuple[float, ...]) -> None:
        self.prior_theta = theta0
        self._s = (0.0,) * 10
        self._t = theta0
        w0, w1, w2 = self.prior
        self._p = (1.0 / w0, 0.0, 0.0, 1.0 / w1, 0.0, 1.0 / w2)

    def slide(self, new: tuple[float, ...], old: tuple[float, ...] | None) -> None:
        r00, r01, r02, r11, r12, r22, b0, b1, b2, yy = self._s
        a, b, c, y = new
        r00 += a * a
        r01 += a * b
        r02 += a * c
        r11 += b * b
        r12 += b * c
        r22 += c * c
        b0 += a * y
        b1 += b * y
        b2 += c * y
        yy += y * y
        if old is not None:
            a, b, c, y = old
            r00 -= a * a
            r01 -= a * b
            r02 -= a * c
            r11 -= b * b
            r12 -= b * c
            r22 -= c * c
            b0 -= a * y
            b1 -= b * y
            b2 -= c * y
            yy -= y * y
        self._s = (r00, r01, r02, r11, r12, r22, b0, b1, b2, yy)
        self._solve()

    def load(self, rows: list[tuple[float, ...]]) -> None:
        x = np.array(rows, dtype=float)
        a = x.T @ x
        self._s = tuple(
            float(a[i, j])
            for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2), (0, 3), (1, 3), (2, 3),
                         (3, 3))
        )
        self._solve()

    def _solve(self) -> None:
        r00, r01, r02, r11, r12, r22, b0, b1, b2, _ = self._s
        w0, w1, w2 = self.prior
        u0, u1, u2 = self.prior_theta
        m00 = r00 + w0
        m11 = r11 + w1
        m22 = r22 + w2
        c00 = m11 * m22 - r12 * r12
        c01 = r02 * r12 - r01 * m22
        c02 = r01 * r12 - r02 * m11
        det = m00 * c00 + r01 * c01 + r02 * c02
        if not det > 0.0:
            return
        inv = 1.0 / det
        p00 = c00 * inv
        p01 = c01 * inv
        p02 = c02 * inv
        p11 = (m00 * m22 - r02 * r02) * inv
        p12 = (r01 * r02 - m00 * r12) * inv
        p22 = (m00 * m11 - r01 * r01) * inv
        v0 = b0 + w0 * u0
        v1 = b1 + w1 * u1
        v2 = b2 + w2 * u2
        self._p = (p00, p01, p02, p11, p12, p22)
        self._t = (
            p00 * v0 + p01 * v1 + p02 * v2,
            p01 * v0 + p11 * v1 + p12 * v2,
            p02 * v0 + p12 * v1 + p22 * v2,
        )

    def theta(self) -> tuple[float, ...]:
        return self._t

    def matrix(self) -> FloatArray:
        p00, p01, p02, p11, p12, p22 = self._p
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])

    def gram(self) -> FloatArray:
        r00, r01, r02, r11, r12, r22, b0, b1, b2, yy = self._s
        return np.array(
            [[r00, r01, r02, b0], [r01, r11, r12, b1], [r02, r12, r22, b2], [b0, b1, b2, yy]]
        )


class _WindowN(_Window):
    __slots__ = ("_a", "_p", "_t")

    def restart(self, theta0: tuple[float, ...]) -> None:
        self.prior_theta = theta0
        n = len(theta0)
        self._a = np.zeros((n + 1, n + 1))
        self._t = np.array(theta0, dtype=float)
        self._p = np.diag(1.0 / np.asarray(self.prior))

    def slide(self, new: tuple[float, ...], old: tuple[float, ...] | None) -> None:
        v = np.asarray(new, dtype=float)
        self._a += np.outer(v, v)
        if old is not None:
            v = np.asarray(old, dtype=float)
            self._a -= np.outer(v, v)
        self._solve()

    def load(self, rows: list[tuple[float, ...]]) -> None:
        x = np.array(rows, dtype=float)
        self._a = x.T @ x
        self._solve()

    def _solve(self) -> None:
        n = self._a.shape[0] - 1
        w = np.asarray(self.prior)
        m = self._a[:n, :n] + np.diag(w)
        try:
            p = np.linalg.inv(m)
        except np.linalg.LinAlgError:
            return
        if not np.all(np.isfinite(p)):
            return
        self._p = 0.5 * (p + p.T)
        self._t = self._p @ (self._a[:n, n] + w * np.asarray(self.prior_theta))

    def theta(self) -> tuple[float, ...]:
        return tuple(self._t.tolist())

    def matrix(self) -> FloatArray:
        return self._p.copy()

    def gram(self) -> FloatArray:
        return self._a.copy()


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
        kind = {2: _Window2, 3: _Window3}.get(self._n, _WindowN)
        self._win = kind(_p0(p0, self._n))
        self._win.restart(self._theta0)
        self._ring = _Ring(self.window)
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
        return _sigma(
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
