"""The one stamp conversion: seconds (float) <-> ROS time (integer ns; `builtin_interfaces/Time`).

A stamp in seconds becomes integer nanoseconds by rounding once, ``round(s · 10⁹)`` (half to
even); nanoseconds become seconds as ``float(ns) / 10⁹`` (the nearest float while ns < 2⁵³,
i.e. for 104 days: simulated time; within one ulp for epoch stamps). The array forms give the
same values element for element (numpy rounds and converts as Python does).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

NS_PER_S = 1_000_000_000
"""Nanoseconds per second (`builtin_interfaces/Time.nanosec` < NS_PER_S)."""


def stamp_to_ns(seconds: float) -> int:
    """A stamp in seconds as integer nanoseconds, rounded once."""
    return round(seconds * 1e9)


def ns_to_stamp(ns: int) -> float:
    """Integer nanoseconds as a stamp in seconds."""
    return ns / 1e9


def ns_fields(ns: int) -> tuple[int, int]:
    """`builtin_interfaces/Time` (sec, nanosec) of integer nanoseconds."""
    return divmod(ns, NS_PER_S)


def stamp_fields(seconds: float) -> tuple[int, int]:
    """`builtin_interfaces/Time` (sec, nanosec) of a stamp in seconds."""
    return divmod(round(seconds * 1e9), NS_PER_S)


def fields_to_stamp(sec: int, nanosec: int) -> float:
    """A stamp in seconds from `builtin_interfaces/Time` fields."""
    return (sec * NS_PER_S + nanosec) / 1e9


def stamps_to_ns(seconds: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """`stamp_to_ns` of every element (float64 seconds -> int64 ns); ValueError if non-finite."""
    s = np.asarray(seconds, dtype=np.float64)
    if not np.isfinite(s).all():
        raise ValueError("a stamp is not finite")
    return np.rint(s * 1e9).astype(np.int64)


def ns_to_stamps(ns: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """`ns_to_stamp` of every element (int64 ns -> float64 seconds)."""
    return np.asarray(ns, dtype=np.int64) / 1e9
