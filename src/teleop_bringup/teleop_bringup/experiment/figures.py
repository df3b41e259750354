"""Thesis-style figures of a run (cf. figs. 6.2-6.5 and 6.16-6.18): response and error rows."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from teleop_bringup.experiment.metrics import paired_master
from teleop_bringup.experiment.runner import Recording


def _row(axes: np.ndarray, t: np.ndarray, curves: list[tuple[np.ndarray, str]],
         error: np.ndarray, title: str, unit: str, scale: float) -> None:
    left, right = axes
    for y, label in curves:
        left.plot(t, y * scale, label=label, linewidth=1.0)
    left.set_title(f"{title} response")
    left.set_ylabel(unit)
    left.legend(loc="best", fontsize=8)
    right.plot(t, error * scale, color="tab:red", linewidth=1.0)
    right.set_title(f"{title} response error")
    right.set_ylabel(unit)
    for ax in axes:
        ax.grid(True, alpha=0.3)


def response_figure(rec: Recording, path: Path) -> Path:
    """Force, position and velocity responses with their errors, paired across the delay."""
    t = rec["t"]
    q_m, _ = paired_master(rec, "q_m")
    v_m, _ = paired_master(rec, "v_m")
    f_op, _ = paired_master(rec, "f_operator")
    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    _row(axes[0], t, [(-f_op, "operator force −f_m (true)"),
                      (rec["f_environment"], "environment force f_s (true)"),
                      (rec["f_s"], "slave RFOB f̂_s"),
                      (rec["f_s_hat"], "force reflected to the master")],
         f_op + rec["f_environment"], "Force", "N", 1.0)
    _row(axes[1], t, [(q_m, "master q_m (at command time)"), (rec["q_s"], "slave q_s"),
                      (rec["q_s_hat"], "slave used by the master")],
         rec["q_s"] - q_m, "Position", "mm", 1e3)
    _row(axes[2], t, [(v_m, "master q̇_m (at command time)"), (rec["v_s"], "slave q̇_s")],
         rec["v_s"] - v_m, "Velocity", "mm/s", 1e3)
    for ax in axes[2]:
        ax.set_xlabel("time (s)")
    fig.suptitle(rec.setup.scenario)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
