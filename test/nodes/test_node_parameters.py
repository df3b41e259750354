"""Parameters of the node processes: rejected at declaration (exit 2, one line) and at run time."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from teleop_bringup.graph import Graph, load_config
from teleop_core.parameters import Param, parameter_table_markdown
from teleop_runtime.parameters import UNBOUNDED, descriptor

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent


BAD = [
    ("teleop_sim_node", "rate_hz:=0.5", "rate_hz"),
    ("teleop_sim_node", "rate_hz:=3000.0", "must divide sim_rate_hz"),
    ("teleop_sim_node", "material:=granite", "granite"),
    ("teleop_sim_node", "rate_hz:=1000", "must be of type float"),
    ("teleop_master_node", "force_feedback:=bogus", "force_feedback"),
    ("teleop_master_node", "bilateral.force_gain:=-1.0", "bilateral.force_gain"),
    ("teleop_slave_node", "hold_damping:=-1.0", "hold_damping"),
    ("teleop_estimator_node", "forgetting:=1.5", "forgetting"),
    ("teleop_channel_node", "forward.delay:=-0.1", "forward.delay"),
    ("teleop_channel_node", "backward.routes:=['/a']", "SOURCE DESTINATION"),
]


@pytest.mark.usefixtures("ros_domain")  # the node processes inherit its environment
def test_bad_values_exit_2_with_one_line() -> None:
    procs = [
        (subprocess.Popen([str(BIN / exe), "--ros-args", "-p", arg],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), exe, word)
        for exe, arg, word in BAD
    ]
    try:
        for proc, exe, word in procs:
            _, err = proc.communicate(timeout=30)
            lines = [line for line in err.splitlines() if line.strip()]
            assert proc.returncode == 2, (exe, err)
            assert len(lines) == 1, (exe, err)
            assert lines[0].startswith(f"{exe}: error: "), lines[0]
            assert word in lines[0], lines[0]
    finally:
        for proc, _, _ in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_runtime_changes_are_validated(tmp_path: Path, ros_domain: int) -> None:
    config = tmp_path / "params-test.yaml"
    config.write_text(
        "description: two nodes for parameter tests\n"
        "processes:\n"
        "  - {name: channel, executable: teleop_channel_node, node: /channel}\n"
        "  - {name: master, executable: teleop_master_node, node: /master/controller}\n",
        encoding="utf-8")
    with Graph(load_config(config), domain_id=ros_domain, run_dir=tmp_path / "logs") as g:
        def results(node: str, **values: object) -> list[tuple[bool, str]]:
            return [(r.successful, r.reason) for r in g.set_parameters(node, values, 20.0)]

        ok, reason = results("/channel", **{"forward.delay": -0.1})[0]
        assert not ok
        assert "forward.delay" in reason
        ok, reason = results("/channel", **{"forward.jitter_distribution": "cauchy"})[0]
        assert not ok
        assert "uniform" in reason
        ok, reason = results("/channel", **{"forward.trace": str(tmp_path / "none.csv")})[0]
        assert not ok
        assert "trace" in reason
        assert results("/channel", **{"forward.delay": 0.05, "backward.loss": 0.5}) == [
            (True, ""), (True, "")]
        ok, reason = results("/channel", seed=3)[0]
        assert not ok
        assert "read-only" in reason
        ok, reason = results("/master/controller", **{"bilateral.force_gain": -1.0})[0]
        assert not ok
        assert "bilateral.force_gain" in reason
        assert results("/master/controller", **{"bilateral.force_gain": 2.0})[0][0]
        ok, reason = results("/master/controller", mode="motion")[0]
        assert not ok
        assert "read-only" in reason
        ok, _ = results("/master/controller", stale_timeout=math.nan)[0]
        assert not ok


def test_descriptor_carries_range_choices_and_reason() -> None:
    ranged = descriptor(Param("x", 1.0, "a float", 0.0, 2.0))
    assert ranged.floating_point_range[0].from_value == 0.0
    assert ranged.floating_point_range[0].to_value == 2.0
    open_ended = descriptor(Param("y", 1.0, "open", 0.0))
    assert open_ended.floating_point_range[0].to_value == UNBOUNDED
    counted = descriptor(Param("n", 3, "an int", 1, 9, read_only=True, reason="fixed"))
    assert (counted.integer_range[0].from_value, counted.integer_range[0].to_value) == (1, 9)
    assert counted.read_only
    assert "read-only: fixed" in counted.additional_constraints
    chosen = Param("c", "a", "a choice", choices=("a", "b"))
    assert "one of: a, b" in descriptor(chosen).additional_constraints
    assert chosen.check("z") is not None
    assert chosen.check("b") is None
    assert Param("f", 0.0, "finite").check(math.inf) is not None


def test_markdown_table_lists_every_parameter() -> None:
    table = [Param("a", 1.0, "first", 0.0), Param("b", "x", "second", choices=("x", "y"),
                                                  read_only=True, reason="why")]
    text = parameter_table_markdown(table)
    assert text.count("\n") == len(table) + 1
    assert "| `a` | 1.0 | [0, ∞) | yes | first |" in text
    assert "| `b` | `x` | `x` \\| `y` | no (why) | second |" in text


def test_docs_list_every_parameter_of_every_node() -> None:
    import teleop_channel.node
    import teleop_estimator.node
    import teleop_master.node
    import teleop_sim.node
    import teleop_slave.node

    docs = (Path(__file__).resolve().parents[2] / "docs" / "nodes.md").read_text(
        encoding="utf-8")
    for module in (teleop_sim.node, teleop_master.node, teleop_slave.node,
                   teleop_estimator.node, teleop_channel.node):
        assert parameter_table_markdown(module.PARAMETERS) in docs, module.__name__
