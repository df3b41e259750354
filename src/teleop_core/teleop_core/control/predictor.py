"""Observer-predictor of the delayed slave (thesis 4.3, eqs. 4.19-4.26).

A nominal model of the DOB-controlled slave (a double integrator with the same convergence
terms the real slave applies, 4.25/4.26) runs on the master side, driven by the very slave
commands the master sends, so it shows the slave's motion without delay. The delayed
measurement q_s(t_meas) is matched to the model state of the master time it corresponds to —
the `echo_stamp` the slave returns: the stamp of the command it was applying, advanced by the
time it had been applying it — and their difference is the network disturbance's effect
(4.19-4.20), estimated through a low-pass filter g_nw/(s+g_nw) as in a DOB:

    ê(t) = LPF_g_nw[ q_s(t_meas) − q_model(t_echo) ],   q̂_s(t) = q_model(t) + ê(t)   (4.21)

This is the Smith-predictor reading of the CDOB that DESIGN §3 names: with a correct model ê → 0
and the PD loop (4.27) is closed around the undelayed model; model error (contact, saturation)
reaches the prediction through the filter. Because the match uses stamps, a variable or jittered
delay needs no configured constant.
"""

from __future__ import annotations

import math

from teleop_core.control.bilateral import MotionGains
from teleop_core.control.observers import FirstOrderLowPass
from teleop_core.errors import ConfigError


class _ModelHistory:
    """Fixed-capacity ring of (t, q, v), monotonic in t, with interpolated look-up."""

    __slots__ = ("_cursor", "_n", "_q", "_size", "_start", "_t", "_v")

    def __init__(self, capacity: int) -> None:
        self._n = capacity
        self._t = [0.0] * capacity
        self._q = [0.0] * capacity
        self._v = [0.0] * capacity
        self._start = 0
        self._size = 0
        self._cursor = 0

    def clear(self) -> None:
        self._start = 0
        self._size = 0
        self._cursor = 0

    def append(self, t: float, q: float, v: float) -> None:
        if self._size < self._n:
            i = (self._start + self._size) % self._n
            self._size += 1
        else:
            i = self._start
            self._start = (self._start + 1) % self._n
            self._cursor = max(0, self._cursor - 1)
        self._t[i] = t
        self._q[i] = q
        self._v[i] = v

    def at(self, t: float) -> tuple[float, float] | None:
        """Model (q, v) at time t, linearly interpolated; None outside the stored span.

        Look-ups come in nearly increasing t, so the search starts from the previous hit.
        """
        size = self._size
        if size < 2:
            return None
        n, start, ts = self._n, self._start, self._t
        if t < ts[start] or t > ts[(start + size - 1) % n]:
            return None
        lo = self._cursor if self._cursor < size - 1 else size - 2
        while lo > 0 and ts[(start + lo) % n] > t:
            lo -= 1
        while lo < size - 2 and ts[(start + lo + 1) % n] <= t:
            lo += 1
        self._cursor = lo
        i, j = (start + lo) % n, (start + lo + 1) % n
        span = ts[j] - ts[i]
        w = (t - ts[i]) / span if span > 0.0 else 0.0
        return (
            self._q[i] + w * (self._q[j] - self._q[i]),
            self._v[i] + w * (self._v[j] - self._v[i]),
        )


class ObserverPredictor:
    """Undelayed estimate (q̂_s, q̂̇_s) of the remote slave from delayed, stamped measurements."""

    def __init__(
        self,
        dt: float,
        gains: MotionGains,
        cutoff_rad_s: float = 20.0,
        history_s: float = 5.0,
    ) -> None:
        if not (math.isfinite(history_s) and history_s > 0.0):
            raise ConfigError(f"history_s must be positive, got {history_s!r}")
        self.dt = dt
        self.gains = gains
        self._error_q = FirstOrderLowPass(cutoff_rad_s, dt)
        self._error_v = FirstOrderLowPass(cutoff_rad_s, dt)
        self._history = _ModelHistory(max(2, math.ceil(history_s / dt) + 1))
        self.q_model = 0.0
        self.v_model = 0.0
        self.started = False
        self._last_meas_stamp = -math.inf
        self._have_error = False

    def start(self, q: float, v: float) -> None:
        """(Re)start the model at a measured slave state; forget history and error."""
        self.q_model, self.v_model = q, v
        self._history.clear()
        self._error_q.y = self._error_v.y = 0.0
        self._have_error = False
        self._last_meas_stamp = -math.inf
        self.started = True

    def advance(self, t: float, acceleration_ref: float, q_target: float, v_target: float) -> None:
        """Record the model state at master time t, then apply the command sent at t for dt.

        The model sees exactly what the slave will apply: the commanded acceleration plus the
        convergence terms toward the commanded master state (4.25).
        """
        self._history.append(t, self.q_model, self.v_model)
        a = acceleration_ref + self.gains.convergence(
            q_target, v_target, self.q_model, self.v_model
        )
        self.v_model += a * self.dt
        self.q_model += self.v_model * self.dt

    def correct(self, q_meas: float, v_meas: float, meas_stamp: float, echo_stamp: float) -> bool:
        """Fuse a delayed measurement; returns False when it cannot be matched to the model."""
        if not math.isfinite(echo_stamp):
            return False
        model = self._history.at(echo_stamp)
        if model is None:
            return False
        e_q, e_v = q_meas - model[0], v_meas - model[1]
        if not self._have_error:
            self._error_q.y, self._error_v.y = e_q, e_v
            self._have_error = True
        else:
            elapsed = meas_stamp - self._last_meas_stamp
            self._error_q.update_dt(e_q, elapsed)
            self._error_v.update_dt(e_v, elapsed)
        self._last_meas_stamp = meas_stamp
        return True

    def prediction(self) -> tuple[float, float]:
        """(q̂_s, q̂̇_s) at the current master time (4.21)."""
        return self.q_model + self._error_q.y, self.v_model + self._error_v.y
