"""Outputs of an offline run: a rosbag2 MCAP bag with DESIGN's topics, metrics.json, figures."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from teleop_bringup.experiment.figures import FigureWorker, response_figure
from teleop_bringup.experiment.runner import Recording
from teleop_core.bag.writer import JOINT_STATE, WRENCH_STAMPED, BagWriter
from teleop_core.errors import ConfigError
from teleop_core.wire import JointArrays, encode_joint_arrays, encode_wrench_arrays, stamps_to_ns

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
    The periods are written in numpy chunks (`teleop_core.wire` array path), one message per
    topic and period in the order of `_PERIOD_TOPICS`, at log time = stamp.
    """
    s = rec.signals
    stride = max(1, round(1.0 / (rate_hz * rec.setup.dt)))
    c = {name: s[name][::stride] for name in _COLUMNS}
    t = c["t"]
    nan = np.full(len(t), math.nan)

    def joints(position: Array, velocity: Array, effort: Array, echo: Array = nan) -> JointArrays:
        return JointArrays(t, position, velocity, effort, echo)

    messages = {
        topics.MASTER_DEVICE_STATE: encode_joint_arrays(
            joints(c["q_m"], c["v_m"], c["u_m"]), "master"),
        topics.MASTER_DEVICE_COMMAND: encode_joint_arrays(joints(nan, nan, c["u_m"]), "master"),
        topics.MASTER_STATE: encode_joint_arrays(joints(c["q_m"], c["v_m"], c["f_m"]), "master"),
        topics.SLAVE_DEVICE_STATE: encode_joint_arrays(
            joints(c["q_s"], c["v_s"], c["u_s"]), "slave"),
        topics.SLAVE_DEVICE_COMMAND: encode_joint_arrays(joints(nan, nan, c["u_s"]), "slave"),
        topics.SLAVE_STATE: encode_joint_arrays(
            joints(c["q_s"], c["v_s"], c["f_s"], c["echo"]), "slave"),
        topics.MASTER_SIM_OPERATOR_FORCE: encode_wrench_arrays(t, c["f_operator"]),
        topics.SLAVE_SIM_ENVIRONMENT_FORCE: encode_wrench_arrays(t, c["f_environment"]),
    }
    ns = stamps_to_ns(t)
    with BagWriter(path, overwrite=True) as bag:
        if len(ns):
            # The first period one message at a time, each topic declared right before its
            # first message (as the typed helpers declare them): the file is then byte for
            # byte the one that writing every message singly gives.
            for topic, msgtype, qos in _PERIOD_TOPICS:
                bag.add_topic(topic, msgtype, qos)
                bag.write_raw(topic, int(ns[0]), messages[topic].message(0))
            bag.write_interleaved(ns[1:], [(topic, messages[topic].part(1))
                                           for topic, _, _ in _PERIOD_TOPICS])
        for estimate in rec.estimates:
            bag.write_environment(topics.SLAVE_ENVIRONMENT, estimate)
    return path


Array = npt.NDArray[np.float64]
_COLUMNS = ("t", "q_m", "v_m", "u_m", "f_m", "q_s", "v_s", "u_s", "f_s", "echo", "f_operator",
            "f_environment")
_PERIOD_TOPICS = (
    (topics.MASTER_DEVICE_STATE, JOINT_STATE, "control"),
    (topics.MASTER_DEVICE_COMMAND, JOINT_STATE, "control"),
    (topics.MASTER_STATE, JOINT_STATE, "control"),
    (topics.SLAVE_DEVICE_STATE, JOINT_STATE, "control"),
    (topics.SLAVE_DEVICE_COMMAND, JOINT_STATE, "control"),
    (topics.SLAVE_STATE, JOINT_STATE, "control"),
    (topics.MASTER_SIM_OPERATOR_FORCE, WRENCH_STAMPED, "event"),
    (topics.SLAVE_SIM_ENVIRONMENT_FORCE, WRENCH_STAMPED, "event"),
)
"""The topics written once per logged period: (topic, type, offered QoS), in write order."""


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
    figures: bool | FigureWorker,
) -> list[Path]:
    """Write metrics.json (with the resolved settings), the figure and the bag into `out`
    (`figures`: a `FigureWorker` draws it next to the bag, True here, False not at all)."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    metrics_path = out / METRICS_FILE
    document = {"metrics": metrics, "settings": rec.setup.settings}
    metrics_path.write_text(json.dumps(json_safe(document), indent=2) + "\n", encoding="utf-8")
    written.append(metrics_path)
    drawn = figures.draw(rec, out / FIGURE_FILE) if isinstance(figures, FigureWorker) else None
    if figures is True:
        written.append(response_figure(rec, out / FIGURE_FILE))
    if bag_rate_hz is not None:
        written.append(write_bag(rec, out / BAG_DIR, bag_rate_hz))
    if drawn is not None:
        written.append(drawn.result())
    return written
