"""Delay-compensation comparison: one scenario swept over delay × force feedback × passivity.

Every point is an independent offline run (`teleop experiment` with `--set` overrides), so the
sweep runs them in parallel processes; each run is deterministic, so the table does not depend
on the number of workers.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from teleop_bringup.experiment.metrics import compute_metrics
from teleop_bringup.experiment.runner import run
from teleop_bringup.experiment.scenarios import scenario

COLUMNS = (
    "force_transparency_rmse_n",
    "force_transparency_rmse_known_n",
    "position_rmse_m",
    "peak_contact_force_n",
    "stable",
    "passive",
    "operator_energy_min_j",
    "passivity_dissipated_j",
)


GROUND_TRUTH = "ground_truth"
"""Sweep feedback mode beyond `force_feedback`'s: local rendering of the true material from the
start (`rendering.source=ground_truth`), the reference any estimate is measured against."""


def feedback_settings(feedback: str) -> list[str]:
    """The `--set` assignments of one sweep feedback mode."""
    if feedback == GROUND_TRUTH:
        return ["force_feedback=local", "rendering.source=ground_truth"]
    return [f"force_feedback={feedback}"]


@dataclass(frozen=True)
class SweepPoint:
    """One run of the sweep."""

    delay_s: float
    feedback: str
    passivity: bool


def _run_point(args: tuple[str, SweepPoint, tuple[str, ...]]) -> dict[str, Any]:
    name, point, extra = args
    chosen = scenario(name)
    values = chosen.resolve([
        *extra,
        f"delay={point.delay_s}",
        *feedback_settings(point.feedback),
        f"passivity={'on' if point.passivity else 'off'}",
    ])
    metrics = compute_metrics(run(chosen.build(values)))
    row: dict[str, Any] = {"delay_s": point.delay_s, "feedback": point.feedback,
                           "passivity": point.passivity}
    row.update({k: metrics[k] for k in COLUMNS})
    return row


def points(delays: Sequence[float], feedbacks: Sequence[str],
           passivity: Sequence[bool]) -> list[SweepPoint]:
    """The grid, delay-major."""
    return [SweepPoint(d, f, p) for d, f, p in itertools.product(delays, feedbacks, passivity)]


def validate(name: str, grid: Sequence[SweepPoint], extra: Sequence[str]) -> None:
    """Resolve every point's settings before anything runs (ConfigError on bad input)."""
    chosen = scenario(name)
    for point in grid:
        chosen.build(chosen.resolve([*extra, f"delay={point.delay_s}",
                                     *feedback_settings(point.feedback)]))


def sweep(name: str, grid: Sequence[SweepPoint], extra: Sequence[str],
          jobs: int | None = None) -> list[dict[str, Any]]:
    """Run every point (in `jobs` processes; default: one per core) and return the rows."""
    tasks = [(name, p, tuple(extra)) for p in grid]
    workers = max(1, min(jobs or os.cpu_count() or 1, len(tasks)))
    if workers == 1:
        return [_run_point(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_run_point, tasks))


def table(rows: Sequence[dict[str, Any]]) -> str:
    """Fixed-width text table of the rows."""
    head = (f"{'delay s':>8} {'feedback':>12} {'TDPA':>4} {'transp. N':>10} {'known N':>9} "
            f"{'pos mm':>8} {'peak N':>7} {'stable':>6} {'passive':>7} {'E_min mJ':>9} "
            f"{'diss. mJ':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['delay_s']:8.2f} {r['feedback']:>12} {'on' if r['passivity'] else 'off':>4} "
            f"{r['force_transparency_rmse_n']:10.3f} {r['force_transparency_rmse_known_n']:9.3f} "
            f"{r['position_rmse_m'] * 1e3:8.3f} {r['peak_contact_force_n']:7.2f} "
            f"{'yes' if r['stable'] else 'NO':>6} {'yes' if r['passive'] else 'NO':>7} "
            f"{r['operator_energy_min_j'] * 1e3:9.2f} "
            f"{r['passivity_dissipated_j'] * 1e3:9.2f}"
        )
    return "\n".join(lines)


def figure(rows: Sequence[dict[str, Any]], title: str, path: Path) -> Path:
    """Force transparency against delay over all contacts and over the known ones, one line per
    feedback mode (dashed: TDPA on; x: unstable)."""
    # matplotlib (most of a second to import) is loaded by the first figure drawn, not with the
    # module, so that runs which draw nothing never import it.
    import matplotlib  # noqa: PLC0415 - deferred until a figure is drawn (see above)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - deferred until a figure is drawn
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    keys = sorted({(r["feedback"], r["passivity"]) for r in rows})
    panels = (("force_transparency_rmse_n", "all contacts"),
              ("force_transparency_rmse_known_n",
               "known contacts (entered with an estimate or a force)"))
    for ax, (column, label) in zip(axes, panels, strict=True):
        for feedback, passive in keys:
            sel = sorted(
                (r for r in rows if r["feedback"] == feedback and r["passivity"] == passive),
                key=lambda r: r["delay_s"],
            )
            x = [r["delay_s"] for r in sel]
            y = [r[column] for r in sel]
            (line,) = ax.plot(x, y, "--" if passive else "-", marker="o",
                              label=f"{feedback}{' + TDPA' if passive else ''}")
            bad = [(xi, yi) for xi, yi, r in zip(x, y, sel, strict=True) if not r["stable"]]
            if bad:
                ax.plot(*zip(*bad, strict=True), "x", color=line.get_color(), markersize=12,
                        markeredgewidth=2)
        ax.set_xlabel("one-way delay (s)")
        ax.set_title(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("force transparency error, rms (N)")
    axes[1].legend()
    fig.suptitle(f"{title}  (x: unstable)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
