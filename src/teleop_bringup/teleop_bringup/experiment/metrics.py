"""Measures of a run (DESIGN §6), computed from a `Recording`.

Pairing across the delay uses the stamps, not a configured constant: the slave sample at t
applied the command the master issued at echo(t) (its `echo_stamp`), so

- position tracking error  e_q(t) = q_s(t) − q_m(echo(t))   (DESIGN: q_s(t) − q_m(t − D_c));
- force transparency error e_f(t) = f_m(echo(t)) + f_s(t)    (DESIGN: f_m(t) + f_s(t + D_c)),
  over contact (true environment force > 0), with the *true* forces: f_m the force the master
  exerts on the hand, f_s the force the slave exerts on the environment — what the operator
  feels now against what the slave feels when the command gets there.
Samples where the slave applies no command (start-up, safe state) carry no echo and are left out.

The first contact of a run cannot be rendered locally (no estimate exists before it), nor can
any contact the master enters before the first estimate has crossed the backward delay (at a
1 s delay on a 2 s motion period, the second one too), so `force_transparency_rmse_known_n`
repeats the transparency measure over the contacts the master entered after it had information
on the environment (`Recording.surface_known_at_s`: the first estimate with a surface and a
positive stiffness, or with delayed reflection the first slave force above the contact
threshold; in the live demo the log time of the first such estimate on the master's side of the
channel in the bag; NaN when no contact qualifies or that time is unknown, as with `--no-bag`).

Energy: E(t) = ∫ F_hand q̇_m dt, the work the operator has done on the teleoperator (true hand
force); a passive loop keeps it ≥ 0 (it cannot return more than it received), so
`operator_energy_min_j` < 0 flags an active, energy-generating loop.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from teleop_bringup.experiment.runner import Recording

TRAVEL_MARGIN_M = 1e-3
PASSIVITY_TOLERANCE_J = 2e-3
"""Energy the operator may get back beyond what it put in before a run counts as active (J):
covers the observer noise of a passive run (a few mJ over 12 s)."""


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def paired_master(rec: Recording | Mapping[str, np.ndarray], name: str
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Master signal `name` at each slave sample's echo time, and the mask of valid samples."""
    t, echo = rec["t"], rec["echo"]
    valid = np.isfinite(echo) & (echo >= t[0]) & (echo <= t[-1])
    out = np.full(t.shape, math.nan)
    out[valid] = np.interp(echo[valid], t, rec[name])
    return out, valid


def known_contacts(contact: np.ndarray, echo: np.ndarray, known_at: float) -> np.ndarray:
    """Mask of the contact episodes the master entered with a surface estimate in hand.

    An episode starting at slave sample a was entered by the master at echo[a] (the master
    time of the command that made the slave touch); it is known when echo[a] ≥ `known_at`.
    """
    out = np.zeros_like(contact)
    starts = np.flatnonzero(np.diff(contact.astype(np.int8), prepend=0) == 1)
    ends = np.append(np.flatnonzero(np.diff(contact.astype(np.int8)) == -1) + 1, contact.size)
    for a in starts:
        if echo[a] >= known_at:
            b = ends[np.searchsorted(ends, a, side="right")]
            out[a:b] = contact[a:b]
    return out


def compute_metrics(rec: Recording) -> dict[str, Any]:
    """The metrics `teleop experiment --json` prints."""
    setup = rec.setup
    t = rec["t"]
    q_m_at_echo, valid = paired_master(rec, "q_m")
    f_op_at_echo, _ = paired_master(rec, "f_operator")
    e_q = rec["q_s"] - q_m_at_echo
    free = (
        valid
        & (t >= setup.motion_start_s)
        & (t < setup.free_motion_end_s)
        & (rec["f_environment"] <= 0.0)
    )
    contact = valid & (rec["f_environment"] > 0.0)
    e_f = f_op_at_echo + rec["f_environment"]
    finite = all(bool(np.all(np.isfinite(rec[n]))) for n in ("q_m", "q_s", "u_m", "u_s"))
    params = setup.slave_device.motor.params
    q_lo, q_hi = params.position_min_m + TRAVEL_MARGIN_M, params.position_max_m - TRAVEL_MARGIN_M
    inside = bool(
        finite
        and np.all((rec["q_s"] > q_lo) & (rec["q_s"] < q_hi))
        and np.all((rec["q_m"] > q_lo) & (rec["q_m"] < q_hi))
    )
    bound = 4.0 * setup.reference_amplitude_m + 5e-3
    bounded = bool(valid.any() and np.nanmax(np.abs(e_q[valid])) <= bound)
    sim_seconds = float(setup.duration_s)
    wall = rec.wall_seconds
    energy = np.cumsum(-rec["f_operator"] * rec["v_m"]) * setup.dt
    passivity = setup.master.passivity
    return {
        "scenario": setup.scenario,
        "position_rmse_m": _rms(e_q[valid]),
        "position_rmse_free_m": _rms(e_q[free]),
        "reference_amplitude_m": setup.reference_amplitude_m,
        "force_transparency_rmse_n": _rms(e_f[contact]),
        "force_transparency_rmse_known_n": _rms(
            e_f[known_contacts(contact, rec["echo"], rec.surface_known_at_s)]
        ),
        "peak_contact_force_n": float(np.max(rec["f_environment"], initial=0.0)),
        "max_abs_command_n": float(max(np.max(np.abs(rec["u_m"])), np.max(np.abs(rec["u_s"])))),
        "stable": bool(finite and inside and bounded),
        "passive": bool(np.min(energy, initial=0.0) >= -PASSIVITY_TOLERANCE_J),
        "operator_energy_min_j": float(np.min(energy, initial=0.0)),
        "operator_energy_final_j": float(energy[-1]) if energy.size else 0.0,
        "passivity_dissipated_j": passivity.dissipated_j if passivity is not None else 0.0,
        "samples_free": int(free.sum()),
        "samples_contact": int(contact.sum()),
        "sim_seconds": sim_seconds,
        "wall_seconds": wall,
        "realtime_factor": sim_seconds / wall if wall > 0 else math.inf,
    }
