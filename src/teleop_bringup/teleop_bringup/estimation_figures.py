"""Figures and files of `teleop estimate --out DIR` (thesis figs. 6.10–6.15).

`force.png`: measured RFOB force f̂ against the force the estimated model predicts, F(θ̂, φ),
with the error below (the "predicted force responses" of 6.10–6.12, the force panels of
6.13–6.15). `parameters.png`: one panel per estimated parameter (stiffness, damping, ν or mass
as the model has them) and the contact position, with the final value and its ±10 % band
(the convergence criterion). `trace.csv`: the decimated traces behind both; `estimate.json`:
what `--json` prints.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from teleop_bringup.estimate import CONVERGENCE_BAND, EstimateResult

UNITS = {
    "stiffness": ("N/m", 1.0),
    "damping": ("N·s/m", 1.0),
    "mass": ("kg", 1.0),
    "hardening": ("N/m³", 1.0),
    "offset": ("N", 1.0),
    "contact_position": ("mm", 1e3),
}
"""Axis unit and scale per parameter name (hunt_crossley's k, λ have n-dependent units)."""


def _title(result: EstimateResult) -> str:
    return f"{Path(result.bag).name}: {result.config.model} + {result.config.estimator}"


def force_figure(result: EstimateResult, path: Path) -> Path:
    """Measured vs predicted force and their difference over time."""
    # matplotlib (most of a second to import) is loaded by the first figure drawn, not with the
    # module, so that runs which draw nothing never import it.
    import matplotlib  # noqa: PLC0415 - deferred until a figure is drawn (see above)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - deferred until a figure is drawn
    tr = result.trace
    t = np.asarray(tr.stamp)
    measured, predicted = np.asarray(tr.measured), np.asarray(tr.predicted)
    contact = np.asarray(tr.in_contact) > 0.5
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True,
                                      gridspec_kw={"height_ratios": [2, 1]})
    top.plot(t, measured, linewidth=0.8, label="measured f̂ (RFOB)")
    top.plot(t, predicted, linewidth=0.8, label="predicted F(θ̂, φ)")
    top.set_ylabel("force (N)")
    top.legend(loc="best", fontsize=8)
    error = np.where(contact, predicted - measured, np.nan)
    bottom.plot(t, error, color="tab:red", linewidth=0.8)
    bottom.set_ylabel("error in contact (N)")
    bottom.set_xlabel("time (s)")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    top.set_title(f"{_title(result)} — force reconstruction rms "
                  f"{result.force_reconstruction_rmse_n:.3g} N")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def parameters_figure(result: EstimateResult, path: Path) -> Path:
    """θ̂ and q_e over time with the final value and the ±10 % convergence band."""
    import matplotlib  # noqa: PLC0415 - deferred until a figure is drawn (see force_figure)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - deferred until a figure is drawn
    tr = result.trace
    t = np.asarray(tr.stamp)
    names = tr.names
    fig, axes = plt.subplots(len(names), 1, figsize=(11, 2.2 * len(names) + 0.8), sharex=True,
                             squeeze=False)
    for ax, name in zip(axes[:, 0], names, strict=True):
        unit, scale = UNITS.get(name, ("", 1.0))
        values = tr.column(name) * scale
        ax.plot(t, values, linewidth=0.9, label=name)
        final = result.parameters.get(name)
        if final is not None and np.isfinite(final):
            f = final * scale
            ax.axhline(f, color="k", linewidth=0.6, linestyle="--", label="final")
            band = CONVERGENCE_BAND * abs(f)
            ax.axhspan(f - band, f + band, color="tab:green", alpha=0.12, label="±10 %")
            converge = result.convergence_time_s.get(name)
            finite = values[np.isfinite(values)]
            if finite.size:  # keep the start-up transient from flattening the panel
                lo, hi = np.percentile(finite, [2.0, 98.0])
                pad = 0.2 * max(hi - lo, band, 1e-12)
                ax.set_ylim(min(lo, f - band) - pad, max(hi, f + band) + pad)
            if converge is not None and np.isfinite(converge):
                ax.set_title(f"{name}: final {final:.4g}, converged after {converge:.3g} s",
                             fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(_title(result))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_trace(result: EstimateResult, path: Path) -> Path:
    """The decimated traces as CSV (SI units)."""
    tr = result.trace
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(["stamp_s", "measured_force_n", "predicted_force_n", "in_contact",
                         *tr.names])
        for row in zip(tr.stamp, tr.measured, tr.predicted, tr.in_contact, tr.values,
                       strict=True):
            writer.writerow([*row[:4], *row[4]])
    return path


def write_outputs(result: EstimateResult, out: Path) -> list[Path]:
    """estimate.json, trace.csv, force.png and parameters.png in `out` (created)."""
    out.mkdir(parents=True, exist_ok=True)
    document = out / "estimate.json"
    document.write_text(json.dumps(result.to_json(), indent=2) + "\n", encoding="utf-8")
    return [
        document,
        write_trace(result, out / "trace.csv"),
        force_figure(result, out / "force.png"),
        parameters_figure(result, out / "parameters.png"),
    ]
