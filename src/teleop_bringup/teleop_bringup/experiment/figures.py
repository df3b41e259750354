"""Thesis-style figures of a run (cf. figs. 6.2-6.5 and 6.16-6.18): response and error rows."""

from __future__ import annotations

import multiprocessing
from collections.abc import Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
from teleop_bringup.experiment.metrics import paired_master
from teleop_bringup.experiment.runner import Recording

FIGURE_SIGNALS = ("t", "echo", "q_m", "v_m", "f_operator", "f_environment", "f_s", "f_s_hat",
                  "q_s", "q_s_hat", "v_s")
"""The recorded signals the response figure draws."""

PLOT_BUCKETS = 1500
"""Points per curve drawn: a curve of more samples is drawn as the minimum and maximum of
each of this many buckets (its envelope: no spike is lost), about two per pixel column."""


def _envelope(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) thinned to the per-bucket minimum and maximum, in time order."""
    n = len(t) // PLOT_BUCKETS
    if n < 2:
        return t, y
    size = n * PLOT_BUCKETS
    tb, yb = t[:size].reshape(PLOT_BUCKETS, n), y[:size].reshape(PLOT_BUCKETS, n)
    with np.errstate(invalid="ignore"):
        lo, hi = np.nanargmin(np.where(np.isnan(yb), np.inf, yb), axis=1), np.nanargmax(
            np.where(np.isnan(yb), -np.inf, yb), axis=1)
    rows = np.arange(PLOT_BUCKETS)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    tt = np.column_stack((tb[rows, first], tb[rows, second])).ravel()
    yy = np.column_stack((yb[rows, first], yb[rows, second])).ravel()
    return np.concatenate((tt, t[size:])), np.concatenate((yy, y[size:]))


def _row(axes: np.ndarray, t: np.ndarray, curves: list[tuple[np.ndarray, str]],
         error: np.ndarray, title: str, unit: str, scale: float) -> None:
    left, right = axes
    for y, label in curves:
        left.plot(*_envelope(t, y * scale), label=label, linewidth=1.0)
    left.set_title(f"{title} response")
    left.set_ylabel(unit)
    # A fixed place: "best" searches the whole 45 000-point curves, twice per draw.
    left.legend(loc="upper left", fontsize=8)
    right.plot(*_envelope(t, error * scale), color="tab:red", linewidth=1.0)
    right.set_title(f"{title} response error")
    right.set_ylabel(unit)
    for ax in axes:
        ax.grid(True, alpha=0.3)


def _pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend, imported on first use (most of a second): runs
    that draw nothing never import it."""
    import matplotlib  # noqa: PLC0415 - deferred until a figure is drawn (see above)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - deferred until a figure is drawn

    return plt


def response_figure(rec: Recording | Mapping[str, np.ndarray], path: Path,
                    title: str = "") -> Path:
    """Force, position and velocity responses with their errors, paired across the delay."""
    plt = _pyplot()
    if isinstance(rec, Recording):
        title = title or rec.setup.scenario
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
    fig.suptitle(title)
    # Fixed margins: `tight_layout` measures every tick label's extent (a second per figure).
    fig.subplots_adjust(left=0.06, right=0.985, bottom=0.06, top=0.93, wspace=0.16,
                        hspace=0.22)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


class FigureWorker:
    """Draws the response figure in a second process, so that on a multi-core machine the
    figure (matplotlib's import and its drawing, about two closed-loop seconds) overlaps the
    closed loop and the bag instead of following them. Start it before the loop."""

    def __init__(self) -> None:
        self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))
        self._pool.submit(_pyplot)  # import while the caller runs its loop

    def draw(self, rec: Recording, path: Path) -> Future[Path]:
        """Draw `rec`'s figure into `path` (the signals are sent over, not the setup)."""
        signals = {name: rec[name] for name in FIGURE_SIGNALS}
        return self._pool.submit(response_figure, signals, path, rec.setup.scenario)

    def close(self) -> None:
        """Wait for the figure and stop the worker."""
        self._pool.shutdown(wait=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
