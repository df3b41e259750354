"""Outputs of an offline run: a rosbag2 MCAP bag with DESIGN's topics, metrics.json, figures."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from teleop_bringup.experiment.figures import response_figure
from teleop_bringup.experiment.runner import Recording
from teleop_core.bag.writer import BagWriter
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample

from teleop_core import topics

BAG_DIR = "bag"
METRICS_FILE = "metrics.json"
FIGURE_FILE = "responses.png"


def check_output(out: Path) -> None:
    """Fail before running when `out` cannot hold the outputs."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")


def write_bag(rec: Recording, path: Path, rate_hz: float) -> Path:
    """The logged periods, decimated to `rate_hz`, as DESIGN's topics (+ estimates, all).

    Offline there is no transport, so the channel's delayed copies (`/…/remote/…`) are not
    recorded; the echo stamps in `/slave/state` say which master period each sample answers.
    """
    s = rec.signals
    stride = max(1, round(1.0 / (rate_hz * rec.setup.dt)))
    columns = {name: s[name][::stride].tolist() for name in s}
    with BagWriter(path, overwrite=True) as bag:
        for k, stamp in enumerate(columns["t"]):
            q_m, v_m, q_s, v_s = (columns[n][k] for n in ("q_m", "v_m", "q_s", "v_s"))
            u_m, u_s, echo = columns["u_m"][k], columns["u_s"][k], columns["echo"][k]
            bag.write_joint_sample(topics.MASTER_DEVICE_STATE, JointSample(stamp, q_m, v_m, u_m),
                                   "master")
            bag.write_joint_sample(topics.MASTER_DEVICE_COMMAND,
                                   JointSample(stamp, math.nan, math.nan, u_m), "master")
            bag.write_joint_sample(topics.MASTER_STATE,
                                   JointSample(stamp, q_m, v_m, columns["f_m"][k]), "master")
            bag.write_joint_sample(topics.SLAVE_DEVICE_STATE, JointSample(stamp, q_s, v_s, u_s),
                                   "slave")
            bag.write_joint_sample(topics.SLAVE_DEVICE_COMMAND,
                                   JointSample(stamp, math.nan, math.nan, u_s), "slave")
            bag.write_joint_sample(topics.SLAVE_STATE,
                                   JointSample(stamp, q_s, v_s, columns["f_s"][k], echo), "slave")
            bag.write_wrench(topics.MASTER_SIM_OPERATOR_FORCE, stamp, columns["f_operator"][k])
            bag.write_wrench(topics.SLAVE_SIM_ENVIRONMENT_FORCE, stamp,
                             columns["f_environment"][k])
        for estimate in rec.estimates:
            bag.write_environment(topics.SLAVE_ENVIRONMENT, estimate)
    return path


def summary(metrics: dict[str, Any]) -> str:
    """Human-readable metrics, one per line."""
    lines = [f"{metrics['scenario']}:"]
    for key, value in metrics.items():
        if key == "scenario":
            continue
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        lines.append(f"  {key:28s} {text}")
    return "\n".join(lines)


def json_safe(value: Any) -> Any:
    """`value` with non-finite floats as None, so that the output is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_outputs(
    rec: Recording,
    metrics: dict[str, Any],
    out: Path,
    *,
    bag_rate_hz: float | None,
    figures: bool,
) -> list[Path]:
    """Write metrics.json (with the resolved settings), the figure and the bag into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    metrics_path = out / METRICS_FILE
    document = {"metrics": metrics, "settings": rec.setup.settings}
    metrics_path.write_text(json.dumps(json_safe(document), indent=2) + "\n", encoding="utf-8")
    written.append(metrics_path)
    if figures:
        written.append(response_figure(rec, out / FIGURE_FILE))
    if bag_rate_hz is not None:
        written.append(write_bag(rec, out / BAG_DIR, bag_rate_hz))
    return written
