"""One configuration source per role: the live graph's parameters and the offline scenario
build the same controllers, estimator and channel through the nodes' own builders."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from teleop_bringup.commands.demo import SCENARIO, scenario_values
from teleop_bringup.experiment.node_parameters import (
    CHANNEL,
    ESTIMATOR,
    MASTER,
    MASTER_SIM,
    SLAVE,
    SLAVE_SIM,
    TABLES,
    live_parameters,
    node_parameters,
    node_values,
)
from teleop_bringup.experiment.scenarios import build_teleoperation, scenario
from teleop_bringup.graph_config import load_config
from teleop_core.errors import ConfigError
from teleop_core.parameters import Values, values_of
from teleop_estimator.config import environment_estimator
from teleop_master.config import master_config, rendering_config
from teleop_sim.config import simulated_site
from teleop_slave.config import slave_config


def _params_files(paths: tuple[Path, ...]) -> dict[str, dict[str, Any]]:
    """What a node gets from ROS 2 params files: the `/**` section, then its own."""
    merged: dict[str, dict[str, Any]] = {}
    for path in paths:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        for node, section in doc.items():
            merged.setdefault(node, {}).update((section or {}).get("ros__parameters", {}))
    wildcard = merged.pop("/**", {})
    return {node: {**{k: v for k, v in wildcard.items()
                      if any(p.name == k for p in table)}, **merged.get(node, {})}
            for node, table in TABLES.items()}


def _estimator_state(values: Values) -> dict[str, Any]:
    estimator = environment_estimator(values)
    return {k: v for k, v in vars(estimator).items() if isinstance(v, int | float | str | bool)}


DEVICE_ONLY = {"command_timeout", "setpoint_latency", "publish_clock", "time_scale", "epoch",
               "joint"}
"""Sim parameters of the live device's timing and naming, not of the simulated site (the
offline runner's devices always get their command in time)."""


def _site(values: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in values.items() if k not in DEVICE_ONLY}


def test_default_graph_and_its_offline_scenario_configure_every_node_alike() -> None:
    config = load_config("default")
    live = _params_files(config.params)
    offline = node_parameters(scenario_values(config.params, 12.0, 1000.0))
    for node, table in TABLES.items():
        assert _site(values_of(table, live[node])) == _site(values_of(table, offline[node])), node
    for node in (MASTER_SIM, SLAVE_SIM):  # the same plant, load and random streams
        live_site = Values(values_of(TABLES[node], live[node]))
        device, _ = simulated_site(live_site)
        again, _ = simulated_site(node_values(offline, node))
        forces = [device.advance(0.5, 1e-3).sample for _ in range(300)]
        assert forces == [again.advance(0.5, 1e-3).sample for _ in range(300)], node
    live_master, offline_master = Values(values_of(TABLES[MASTER], live[MASTER])), node_values(
        offline, MASTER)
    assert master_config(live_master) == master_config(offline_master)
    assert rendering_config(live_master) == rendering_config(offline_master)
    assert slave_config(Values(values_of(TABLES[SLAVE], live[SLAVE]))) == slave_config(
        node_values(offline, SLAVE))
    assert _estimator_state(Values(values_of(TABLES[ESTIMATOR], live[ESTIMATOR]))) == \
        _estimator_state(node_values(offline, ESTIMATOR))
    assert values_of(TABLES[CHANNEL], live[CHANNEL]) == values_of(TABLES[CHANNEL], offline[CHANNEL])


def test_the_offline_run_uses_the_builders_configuration() -> None:
    values = scenario(SCENARIO).resolve(["control_rate_hz=1000"])
    setup = build_teleoperation(SCENARIO, values)
    params = node_parameters(values)
    assert setup.master.config == master_config(node_values(params, MASTER))
    assert setup.slave.config == slave_config(node_values(params, SLAVE))


def test_predictor_off_is_one_law_live_and_offline() -> None:
    """Without the predictor there are no convergence terms, at either site (4.25/4.26)."""
    values = scenario("thesis-6.2.2").resolve(["predictor=off", "control_rate_hz=1000"])
    params = live_parameters(values)
    assert params[MASTER]["predictor"] is False
    slave = slave_config(node_values(params, SLAVE))
    assert (slave.convergence.convergence_position, slave.convergence.convergence_velocity) == (
        0.0, 0.0)
    setup = build_teleoperation("thesis-6.2.2", values)
    assert setup.slave.config == slave
    assert setup.master.config == master_config(node_values(params, MASTER))
    on = slave_config(node_values(live_parameters(scenario("thesis-6.2.2").resolve(
        ["control_rate_hz=1000"])), SLAVE))
    assert on.convergence.convergence_position > 0.0


def test_settings_without_a_live_counterpart_are_refused() -> None:
    values = scenario("thesis-6.2.5-2").resolve(["rendering.source=ground_truth"])
    with pytest.raises(ConfigError, match="ground_truth"):
        live_parameters(values)
    node_parameters(values)  # offline: fine
    live_parameters(scenario("material-change").resolve([]))  # the backing material is live too


def test_params_command_prints_a_params_file(capsys: pytest.CaptureFixture[str]) -> None:
    from teleop_bringup.cli import main

    assert main(["params", "thesis-6.2.2", "--set", "predictor=off",
                 "--set", "control_rate_hz=1000"]) == 0
    doc = yaml.safe_load(capsys.readouterr().out)
    assert doc[MASTER]["ros__parameters"]["predictor"] is False
    assert doc[SLAVE]["ros__parameters"]["motion.convergence_position"] == 0.0
    assert doc[SLAVE]["ros__parameters"]["rate_hz"] == 1000.0
    assert main(["params", "thesis-6.2.5-2", "--set", "rendering.source=ground_truth"]) == 2
