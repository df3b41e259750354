"""Numerical kernels of the least-squares estimators in `rls` (thesis (5.10)–(5.18)).

`Recursion2` and `Recursion3` are the exponentially weighted (or directional-forgetting) RLS
covariance recursion (5.11–5.13), also run by averaged RLS (5.14–5.15), hand-unrolled in closed
form on plain Python floats for 2 and 3 parameters, with P held as its upper triangle;
`Window2` and `Window3` are the sliding-window least-squares update (5.16–5.18): running window
sums of ΦᵀΦ, ΦᵀY, YᵀY and the closed-form solve of the regularised normal equations.
`RecursionN` and `WindowN` are the general N-parameter numpy path of the same recursions, and
`Ring` is the fixed-size row buffer both estimator families slide over. The estimators'
behaviour (anti-windup, rejection of non-finite rows, directional forgetting, uncertainty) is
described in `rls`; these classes do no argument validation of their own. Not part of the
package's public API.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "FloatArray",
    "Recursion",
    "Recursion2",
    "Recursion3",
    "RecursionN",
    "Ring",
    "Window",
    "Window2",
    "Window3",
    "WindowN",
    "make_recursion",
    "make_window",
    "shares",
    "sigma",
]


def sigma(diagonal: Sequence[float], cost: float, dof: float) -> FloatArray:
    """sqrt(diag(P) σ̂²) with σ̂² = cost/dof; NaN while dof ≤ 0."""
    if not dof > 0.0:
        return np.full(len(diagonal), math.nan)
    var = max(cost, 0.0) / dof
    result: FloatArray = np.sqrt(np.maximum(np.asarray(diagonal, dtype=float), 0.0) * var)
    return result


# --- covariance-form recursion (rls, averaged_rls) ------------------------------------------


class Recursion(ABC):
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
        return sigma(np.diag(self.matrix()).tolist(), self.cost, self.weight - n)


class Recursion2(Recursion):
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
        s, f = shares(lam, den, self.directional)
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


class Recursion3(Recursion):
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
        s, f = shares(lam, den, self.directional)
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


class RecursionN(Recursion):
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
        s, f = shares(lam, den, self.directional)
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


def shares(lam: float, den: float, directional: bool) -> tuple[float, float]:
    """(s, f) of the covariance step P ← (P − s·P φ φᵀ P / den) · f, den = λ + φᵀPφ.

    Exponential forgetting: s = 1, f = 1/λ. Directional: s = 1 − (1 − λ)/φᵀPφ, f = 1, which
    forgets only the information along φ (module doc); s = 1 when φᵀPφ = 0 (φ = 0).
    """
    if not directional or lam == 1.0:
        return 1.0, 1.0 / lam
    r = den - lam
    return (1.0 - (1.0 - lam) / r if r > 0.0 else 1.0), 1.0


def make_recursion(
    n: int, forgetting: float, limit: float, p0: tuple[float, ...], directional: bool
) -> Recursion:
    """The closed-form recursion for n = 2 or 3, the numpy one otherwise."""
    kind = {2: Recursion2, 3: Recursion3}.get(n, RecursionN)
    return kind(forgetting, limit, p0, directional)


class Ring:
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


# --- information-form window (sliding_window_rls) -------------------------------------------


class Window(ABC):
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


class Window2(Window):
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


class Window3(Window):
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


class WindowN(Window):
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


def make_window(n: int, p0: tuple[float, ...]) -> Window:
    """The closed-form window for n = 2 or 3, the numpy one otherwise."""
    kind = {2: Window2, 3: Window3}.get(n, WindowN)
    return kind(p0)
