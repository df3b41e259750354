"""Sample guards: what a controller lets through from a device or a remote site.

Every device or remote `JointSample` passes one `SampleGuard` before it can move an actuator.
The guard drops, and counts per `Rejection`, samples that are

- `nonfinite`: NaN or ±inf in the stamp or in a field the stream carries (an `echo_stamp` of
  NaN means "none" and passes; ±inf does not);
- `implausible`: finite but beyond what the device can do (`Plausibility`): a position outside
  the travel plus a margin, a speed or force beyond the device's limits times a margin, or a
  position step larger than `jump_max_m` plus the distance `speed_max_m_s` covers between the
  two stamps;
- `future`: stamped (or echoing a stamp) later than `now + future_tolerance_s`;
- `out_of_order`: stamped at or before the last *accepted* sample. Rejected samples never move
  this reference, so one sample stamped far in the future cannot latch the guard;
- `layout`: counted for callers whose codec found a malformed message (`reject`).

Fault latch: `fault_after` consecutive implausible or future samples set `faulted` (a stream
that keeps delivering nonsense: its site goes to its safe state), and only `recover_after`
consecutive accepted samples clear it. Out-of-order samples (duplicates, late packets) leave the
latch alone; non-finite and layout rejections interrupt a recovery.

Limits (`Plausibility.of_device`), against the peaks of the offline `teleop experiment` runs
(every scenario, plus predictor off, stiff materials, jitter, loss and duplicates):
- position: the travel ± 10 % of its span (the simulator stops at the travel ends);
- speed: 3 × `speed_limit_m_s` = 9.6 m/s (3.4 m/s reached without the predictor, the slave
  banging between its end stops; the simulator has no speed limit);
- force: 100 × `force_limit_n` = 1164 N for measured or estimated forces and force references
  (RFOB force up to 279 N at those end-stop impacts, 60 N on PLA; the master's slave command
  A_n·q̈_s up to 67 N, 18 N in stable runs); 2 × for an actuator force command (device/command,
  saturated at 1 × by the controllers);
- jump: 1 mm beyond `speed_max_m_s` times the stamp difference (genuine steps exceed |q̇|·Δt by
  at most 0.1 mm, under loss and jitter).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from enum import StrEnum

from teleop_core.device import DeviceParameters
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample

_MAX = sys.float_info.max
"""Open bound: comparisons against it reject ±inf as well as out-of-range values."""
_isfinite = math.isfinite
_isnan = math.isnan


class Rejection(StrEnum):
    """Why a sample was dropped."""

    NONFINITE = "nonfinite"
    OUT_OF_ORDER = "out_of_order"
    FUTURE = "future"
    IMPLAUSIBLE = "implausible"
    LAYOUT = "layout"


COUNTER_KEYS: dict[Rejection, str] = {r: f"dropped_{r.value}" for r in Rejection}
"""Stable counter names (/diagnostics keys) per rejection reason."""

DEFAULT_FUTURE_TOLERANCE_S = 0.005
"""How far a stamp may lead the receiver's clock (s). Both sites stamp with the same ROS clock
(wall or /clock), and remote samples are older than `now` by the network delay; 5 ms covers
clock rounding and a /clock update that reaches the receiver a few periods after a sample."""

POSITION_MARGIN = 0.1
"""Position margin on each side of the travel, as a fraction of its span."""
SPEED_MARGIN = 3.0
"""Speed bound over the device's speed limit."""
FORCE_MARGIN = 100.0
"""Bound of measured or estimated forces and force references over the actuator's limit: an
RFOB reading under a sudden stop is about A_n·q̇·g_r (0.4 kg · 3.2 m/s · 500 rad/s = 640 N)."""
COMMAND_FORCE_MARGIN = 2.0
"""Bound of an actuator force command over the actuator's limit (the controllers saturate)."""
JUMP_MAX_M = 1e-3
"""Position step allowed beyond `speed_max_m_s` times the stamp difference (m)."""


@dataclass(frozen=True, slots=True)
class Plausibility:
    """Bounds of a plausible sample (SI); the defaults accept any finite value.

    `kinematics` False: the stream carries only an effort (device/command, position and
    velocity NaN); position, velocity and jump are not checked.
    """

    position_min_m: float = -_MAX
    position_max_m: float = _MAX
    speed_max_m_s: float = _MAX
    force_max_n: float = _MAX
    jump_max_m: float = _MAX
    kinematics: bool = True

    def __post_init__(self) -> None:
        if not self.position_min_m < self.position_max_m:
            raise ConfigError(
                f"plausible position range [{self.position_min_m!r}, {self.position_max_m!r}]"
                " is empty"
            )
        for name in ("speed_max_m_s", "force_max_n", "jump_max_m"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ConfigError(f"plausibility {name} must be > 0, got {value!r}")

    @classmethod
    def of_device(
        cls,
        device: DeviceParameters,
        *,
        position_margin: float = POSITION_MARGIN,
        speed_margin: float = SPEED_MARGIN,
        force_margin: float = FORCE_MARGIN,
        jump_max_m: float = JUMP_MAX_M,
        kinematics: bool = True,
    ) -> Plausibility:
        """Bounds from the device's own limits: travel ± margin·span, speed and force limits
        times their margins."""
        margin = position_margin * (device.position_max_m - device.position_min_m)
        return cls(
            position_min_m=device.position_min_m - margin,
            position_max_m=device.position_max_m + margin,
            speed_max_m_s=speed_margin * device.speed_limit_m_s,
            force_max_n=force_margin * device.force_limit_n,
            jump_max_m=jump_max_m,
            kinematics=kinematics,
        )

    @classmethod
    def for_state(cls, device: DeviceParameters) -> Plausibility:
        """A stream with position, velocity and effort of `device`: device/state, /state, the
        remote slave state, and the master's slave command (effort A_n·q̈_ref)."""
        return cls.of_device(device)

    @classmethod
    def for_command(cls, device: DeviceParameters) -> Plausibility:
        """device/command: only the effort, an actuator force command for `device`."""
        return cls.of_device(device, force_margin=COMMAND_FORCE_MARGIN, kinematics=False)

    def violation(self, sample: JointSample, previous: JointSample | None = None) -> str | None:
        """What is implausible about `sample` (after `previous`), or None (not the hot path)."""
        _, q, v, f, _ = sample
        if not -self.force_max_n <= f <= self.force_max_n:
            return f"effort {f!r} N beyond ±{self.force_max_n:g}"
        if not self.kinematics:
            return None
        if not self.position_min_m <= q <= self.position_max_m:
            return f"position {q!r} m outside [{self.position_min_m:g}, {self.position_max_m:g}]"
        if not -self.speed_max_m_s <= v <= self.speed_max_m_s:
            return f"velocity {v!r} m/s beyond ±{self.speed_max_m_s:g}"
        if previous is not None and sample.stamp > previous.stamp:
            step = abs(q - previous.position)
            allowed = self.jump_max_m + self.speed_max_m_s * (sample.stamp - previous.stamp)
            if not step <= allowed:
                return f"position jump {step:g} m in {sample.stamp - previous.stamp:g} s"
        return None


ANY_FINITE = Plausibility()
"""Accepts every finite sample."""


class RejectionCounter:
    """Drop counters per `Rejection`, with /diagnostics names (`COUNTER_KEYS`)."""

    __slots__ = ("counts",)

    def __init__(self) -> None:
        self.counts: dict[Rejection, int] = dict.fromkeys(Rejection, 0)

    def reject(self, reason: Rejection, detail: str = "") -> bool:
        """Count one dropped sample (e.g. a layout error found by a codec); returns False."""
        self.counts[reason] += 1
        return False

    @property
    def dropped(self) -> int:
        """Samples dropped for any reason."""
        return sum(self.counts.values())

    def counters(self, prefix: str = "") -> dict[str, int]:
        """Flat counters, keys `prefix + "dropped_<reason>"` in `Rejection` order."""
        counts = self.counts
        return {prefix + key: counts[reason] for reason, key in COUNTER_KEYS.items()}


class SampleGuard(RejectionCounter):
    """Accepts a stream's samples only when finite, plausible, in order and not from the future.

    Keeps the last accepted sample (`last`) and its arrival time (`last_arrival`); see the
    module docstring for the rules and the fault latch.
    """

    __slots__ = (
        "_bad", "_f_max", "_good", "_jump", "_kinematics", "_last_position", "_last_stamp",
        "_q_max", "_q_min", "_unsettled", "_v_max", "fault_after", "fault_reason", "faulted",
        "future_tolerance_s", "last", "last_arrival", "plausibility", "recover_after",
    )

    def __init__(
        self,
        plausibility: Plausibility = ANY_FINITE,
        future_tolerance_s: float = DEFAULT_FUTURE_TOLERANCE_S,
        *,
        fault_after: int = 3,
        recover_after: int = 10,
    ) -> None:
        super().__init__()
        if not (_isfinite(future_tolerance_s) and future_tolerance_s >= 0.0):
            raise ConfigError(
                f"future tolerance must be finite and >= 0 s, got {future_tolerance_s!r}"
            )
        if fault_after < 1 or recover_after < 1:
            raise ConfigError(
                f"fault_after and recover_after must be >= 1, got {fault_after}, {recover_after}"
            )
        self.plausibility = plausibility
        self.future_tolerance_s = float(future_tolerance_s)
        self.fault_after = int(fault_after)
        self.recover_after = int(recover_after)
        # Bounds as plain floats, clamped to the largest float so that ±inf never passes.
        p = plausibility
        self._q_min = max(p.position_min_m, -_MAX)
        self._q_max = min(p.position_max_m, _MAX)
        self._v_max = min(p.speed_max_m_s, _MAX)
        self._f_max = min(p.force_max_n, _MAX)
        self._jump = min(p.jump_max_m, _MAX)
        self._kinematics = p.kinematics
        self.last: JointSample | None = None
        self.last_arrival = -math.inf
        self._last_stamp = -math.inf
        self._last_position = 0.0
        self.faulted = False
        self.fault_reason = ""
        self._bad = 0  # consecutive implausible or future samples
        self._good = 0  # consecutive accepted samples while faulted
        self._unsettled = False  # _bad > 0 or faulted: an accepted sample updates the latch

    @property
    def last_stamp(self) -> float:
        """Stamp of the last accepted sample (s; -inf before the first)."""
        return self._last_stamp

    def accept(self, sample: JointSample, now: float) -> bool:
        """Keep `sample`, arrived at local time `now`, if it passes; count and drop it otherwise."""
        stamp, position, velocity, effort, echo = sample
        horizon = now + self.future_tolerance_s
        last_stamp = self._last_stamp
        f_max = self._f_max
        # One chain of comparisons per field: NaN and ±inf fail them like out-of-range values.
        if not (
            last_stamp < stamp <= horizon
            and -f_max <= effort <= f_max
            and (echo != echo or -_MAX <= echo <= horizon)  # noqa: PLR0124 (NaN: no echo)
        ):
            return self._classify(sample, horizon)
        if self._kinematics:
            v_max = self._v_max
            allowed = self._jump + v_max * (stamp - last_stamp)
            step = position - self._last_position
            if not (
                self._q_min <= position <= self._q_max
                and -v_max <= velocity <= v_max
                and -allowed <= step <= allowed
            ):
                return self._classify(sample, horizon)
        self.last = sample
        self.last_arrival = now
        self._last_stamp = stamp
        self._last_position = position
        if self._unsettled:
            self._settle()
        return True

    def _settle(self) -> None:
        """An accepted sample after rejections that count toward the fault latch."""
        self._bad = 0
        if self.faulted:
            self._good += 1
            if self._good >= self.recover_after:
                self.faulted = False
                self._unsettled = False
        else:
            self._unsettled = False

    def _classify(self, sample: JointSample, horizon: float) -> bool:
        """Why `sample` failed `accept`; counts it (off the hot path)."""
        stamp, position, velocity, effort, echo = sample
        finite = _isfinite(stamp) and _isfinite(effort) and (_isnan(echo) or _isfinite(echo))
        if self._kinematics:
            finite = finite and _isfinite(position) and _isfinite(velocity)
        if not finite:
            return self.reject(Rejection.NONFINITE)
        detail = self.plausibility.violation(sample, self.last)
        if detail is not None:
            return self.reject(Rejection.IMPLAUSIBLE, detail)
        if not stamp <= horizon:
            return self.reject(Rejection.FUTURE, f"stamp {stamp!r} s after {horizon!r}")
        if not (_isnan(echo) or echo <= horizon):
            return self.reject(Rejection.FUTURE, f"echo_stamp {echo!r} s after {horizon!r}")
        return self.reject(Rejection.OUT_OF_ORDER)

    def reject(self, reason: Rejection, detail: str = "") -> bool:
        """Count one dropped sample and update the fault latch; returns False."""
        self.counts[reason] += 1
        if reason is Rejection.IMPLAUSIBLE or reason is Rejection.FUTURE:
            self.fault_reason = f"{reason.value}: {detail}" if detail else reason.value
            self._bad += 1
            self._good = 0
            self._unsettled = True
            if self._bad >= self.fault_after:
                self.faulted = True
        elif reason is not Rejection.OUT_OF_ORDER:
            self._good = 0
        return False
