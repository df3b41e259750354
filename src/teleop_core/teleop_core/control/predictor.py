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
from teleop_core.control.observers import SamplePeriods
from teleop_core.errors import ConfigError

_exp, _isfinite = math.exp, math.isfinite


class _ModelHistory:
    """The last `capacity` samples (t, q, v), non-decreasing in t, with interpolated look-up.

    Samples are appended to plain lists; once `capacity` samples have been forgotten at the
    front they are deleted in one block (amortised O(1)).
    """

    __slots__ = ("_cursor", "_n", "_q", "_start", "_t", "_v")

    def __init__(self, capacity: int) -> None:
        self._n = capacity
        self._t: list[float] = []
        self._q: list[float] = []
        self._v: list[float] = []
        self._start = 0
        """Index of the oldest stored sample."""
        self._cursor = 0
        """Index of the previous look-up's hit: look-ups come in nearly increasing t."""

    def clear(self) -> None:
        self._t.clear()
        self._q.clear()
        self._v.clear()
        self._start = self._cursor = 0

    def append(self, t: float, q: float, v: float) -> None:
        ts = self._t
        if len(ts) - self._start == self._n:  # full: forget the oldest
            start = self._start + 1
            if start == self._n:
                del ts[:start], self._q[:start], self._v[:start]
                self._cursor = max(0, self._cursor - start)
                start = 0
            self._start = start
        ts.append(t)
        self._q.append(q)
        self._v.append(v)

    def at(self, t: float) -> tuple[float, float] | None:
        """Model (q, v) at time t, linearly interpolated; None outside the stored span."""
        ts, start = self._t, self._start
        end = len(ts)
        if end - start < 2 or t < ts[start] or t > ts[end - 1]:
            return None
        # The last sample at or before t, short of the newest; searched from the previous hit.
        i = self._cursor
        if i < start:
            i = start
        elif i > end - 2:
            i = end - 2
        while i > start and ts[i] > t:
            i -= 1
        while i < end - 2 and ts[i + 1] <= t:
            i += 1
        self._cursor = i
        j = i + 1
        span = ts[j] - ts[i]
        w = (t - ts[i]) / span if span > 0.0 else 0.0
        q, v = self._q, self._v
        return q[i] + w * (q[j] - q[i]), v[i] + w * (v[j] - v[i])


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
        for name, value in (("dt", dt), ("cutoff_rad_s", cutoff_rad_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name} must be a finite positive number, got {value!r}")
        self.dt = dt
        self.gains = gains
        self._cutoff = float(cutoff_rad_s)
        self._error_q = self._error_v = 0.0
        """Filtered model error ê of position (m) and velocity (m/s)."""
        self._alpha_elapsed = self._alpha = 0.0
        """Last measurement interval Δt (s) and its filter gain 1 − exp(−g_nw Δt)."""
        self._history = _ModelHistory(max(2, math.ceil(history_s / dt) + 1))
        self.q_model = 0.0
        self.v_model = 0.0
        self.started = False
        self._last_meas_stamp = -math.inf
        self._have_error = False
        self._periods = SamplePeriods(dt)
        self._held = (0.0, 0.0, 0.0)
        """The last command (q̈_ref, q_target, q̇_target): the slave holds it until the next."""

    def start(self, q: float, v: float) -> None:
        """(Re)start the model at a measured slave state; forget history and error."""
        self.q_model, self.v_model = q, v
        self._history.clear()
        self._error_q = self._error_v = 0.0
        self._have_error = False
        self._last_meas_stamp = -math.inf
        self._periods = SamplePeriods(self.dt)
        self.started = True

    def advance(self, t: float, acceleration_ref: float, q_target: float, v_target: float) -> None:
        """Record the model state at master time t, then apply the command sent at t for dt.

        The model sees exactly what the slave will apply: the commanded acceleration plus the
        convergence terms toward the commanded master state (4.25). When t comes k > 1 periods
        after the previous call (the master's device skipped periods), the slave has held the
        previous command for those periods, and so does the model before t is recorded.
        """
        dt, convergence = self.dt, self.gains.convergence
        q, v = self.q_model, self.v_model
        periods = self._periods.since_last(t)
        if periods > 1:
            a_held, q_held, v_held = self._held
            for _ in range(periods - 1):
                v += (a_held + convergence(q_held, v_held, q, v)) * dt
                q += v * dt
        self._held = (acceleration_ref, q_target, v_target)
        self._history.append(t, q, v)
        v += (acceleration_ref + convergence(q_target, v_target, q, v)) * dt
        self.v_model = v
        self.q_model = q + v * dt

    def correct(self, q_meas: float, v_meas: float, meas_stamp: float, echo_stamp: float) -> bool:
        """Fuse a delayed measurement; returns False when it cannot be matched to the model.

        ê ← ê + (1 − exp(−g_nw Δt))(e − ê) over the interval Δt since the previous measurement.
        """
        if not _isfinite(echo_stamp):
            return False
        model = self._history.at(echo_stamp)
        if model is None:
            return False
        e_q, e_v = q_meas - model[0], v_meas - model[1]
        if not self._have_error:
            self._error_q, self._error_v = e_q, e_v
            self._have_error = True
        else:
            elapsed = meas_stamp - self._last_meas_stamp
            if elapsed > 0.0:
                if elapsed != self._alpha_elapsed:
                    self._alpha_elapsed = elapsed
                    self._alpha = 1.0 - _exp(-self._cutoff * elapsed)
                alpha = self._alpha
                self._error_q += alpha * (e_q - self._error_q)
                self._error_v += alpha * (e_v - self._error_v)
        self._last_meas_stamp = meas_stamp
        return True

    def prediction(self) -> tuple[float, float]:
        """(q̂_s, q̂̇_s) at the current master time (4.21)."""
        return self.q_model + self._error_q, self.v_model + self._error_v
