"""The launch-free harness: configs, start-up, connection, clean stop, failure reports."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from xml.etree import ElementTree

import pytest
from teleop_bringup.graph import (
    RESTART_PARTICIPANT_IDS,
    Graph,
    NodeFailedError,
    list_configs,
    load_config,
    watch,
)
from teleop_bringup.processes import PROFILE_VARIABLE, fastdds_profile, fastdds_udp_profile
from teleop_core.bag import bag_info
from teleop_core.errors import ConfigError, TeleopError


def _alive_on_domain(domain: int) -> list[int]:
    """Pids of teleop processes running with ROS_DOMAIN_ID=domain (orphans, if any)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            environ = (entry / "environ").read_bytes().split(b"\0")
            cmdline = (entry / "cmdline").read_bytes()
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if (f"ROS_DOMAIN_ID={domain}".encode() in environ and b"teleop" in cmdline
                and state != "Z"):
            pids.append(int(entry.name))
    return pids


def test_configs_parse_and_bad_configs_are_reported(tmp_path: Path, ros_domain: int) -> None:
    assert {"default", "sim-time"} <= set(list_configs())
    default = load_config("default")
    assert [[n.node for n in p.nodes] for p in default.processes] == [
        ["/master/sim", "/master/controller"],
        ["/channel", "/slave/sim", "/slave/controller", "/slave/estimator"]]
    split = default.with_layout("per-node")
    assert [p.name for p in split.processes] == [
        "master_sim", "master_controller", "channel", "slave_sim", "slave_controller",
        "slave_estimator"]
    assert [p.nodes for p in split.processes] == [(n,) for n in default.nodes]
    assert split.expect["/slave/state"] == (1, 2)  # the estimator's subscription too
    assert split.process("slave_estimator").nice == 5
    apart = default.with_apart("/slave/controller")
    assert [[n.node for n in p.nodes] for p in apart.processes] == [
        ["/master/sim", "/master/controller"], ["/channel", "/slave/sim", "/slave/estimator"],
        ["/slave/controller"]]
    assert apart.process("slave_controller").priority == 25
    assert apart.expect["/slave/device/command"] == (1, 1)  # its site's links, over DDS
    assert "/master/device/command" not in apart.expect  # still in-process
    # DESIGN §2's three processes: the channel on its own.
    three = default.with_apart("/channel")
    assert [p.name for p in three.processes] == ["master", "slave", "channel"]
    assert three.process("channel").priority == 28
    assert three.expect == default.expect  # the sites' links stay in-process
    with pytest.raises(ConfigError, match="no composed process has the node '/channel'"):
        three.with_apart("/channel")
    assert default.start == ("/master/sim", "/slave/sim")
    assert default.time == "real"
    sim = load_config("sim-time")
    assert sim.time == "sim"
    assert sim.processes == default.processes
    assert sim.params[: len(default.params)] == default.params
    assert sim.expect["/clock"] == (1, 1)

    with pytest.raises(ConfigError, match=r"known: .*default"):
        load_config("no-such-config")
    cases = {
        "unknown: 1\nprocesses: []\n": "unknown keys",
        "processes: [{name: a, executable: x}]\n": "each node needs executable and node",
        "processes: [{name: a}]\n": "either executable and node, or nodes",
        "processes: [{name: a, nodes: [{executable: x, node: /a}, {executable: y, node: /b}],"
        " args: [-v]}]\n": "takes no args",
        "processes: [{name: a, executable: x, node: /a}, {name: b, executable: x, node: /a}]"
        "\n": "appears twice",
        "processes: [{name: a, executable: x, node: a}]\n": "must be /ns/name",
        "params: [nope.params.yaml]\nprocesses: [{name: a, executable: x, node: /a}]\n":
            "not found",
        "processes: [{name: a, executable: x, node: /a}]\nstart: [/b]\n": "unknown nodes",
        "processes: [{name: a, executable: x, node: /a}]\ntime: warp\n": "real or sim",
        "processes: [{name: a, executable: x, node: /a}]\nexpect: {/t: [1]}\n":
            "publishers, subscribers",
        f"extends: {tmp_path / 'loop.yaml'}\n": "loops",
    }
    for i, (text, message) in enumerate(cases.items()):
        path = tmp_path / ("loop.yaml" if "extends" in text else f"bad{i}.yaml")
        path.write_text(text, encoding="utf-8")
        with pytest.raises(ConfigError, match=message):
            load_config(path)
    with pytest.raises(ConfigError, match="unknown nodes"):
        Graph(default, domain_id=ros_domain, overrides={"/nobody": {"x": 1.0}})


@pytest.mark.ros
def test_default_graph_connects_runs_and_stops_cleanly(tmp_path: Path, ros_domain: int) -> None:
    overrides = {"/channel": {"forward.delay": 0.02, "backward.delay": 0.02}}
    graph = Graph(load_config("default"), domain_id=ros_domain, overrides=overrides,
                  run_dir=tmp_path / "logs", record=tmp_path / "bag")
    with graph as g:
        g.wait_connected(60.0)
        status = watch(g)
        epoch = g.start_scenario()
        assert abs(epoch - time.time()) < 5.0
        nodes = {"/master/sim", "/slave/sim", "/master/controller", "/slave/controller",
                 "/slave/estimator", "channel/forward", "channel/backward"}
        g.spin_until(lambda: nodes <= set(status), 10.0, "every node's diagnostics")
        first = int(status["/master/controller"]["steps"])
        g.run(1.2)
        assert int(status["/master/controller"]["steps"]) > first
        # Both sites engaged (a stale link on a starved machine may put one in its safe state
        # for a moment, which is the watchdog doing its job: test_stalls is about that).
        g.spin_until(lambda: status["/master/controller"]["safe"] == "false"
                     and status["/slave/controller"]["safe"] == "false", 5.0,
                     "both sites engaged")
        assert float(status["channel/forward"]["delivered"]) > 0.0
        pids = [p.pid for p in g.processes.values()]
    assert set(graph.processes) == {"master", "slave"}
    assert graph.result.status == dict.fromkeys(graph.processes, 0)
    # Every topic of the graph, as each process published it (the composed recorder).
    info = bag_info(tmp_path / "bag")
    counts = {t.name: t.count for t in info.topics}
    assert {"/master/device/state", "/master/device/command", "/master/slave_command",
            "/master/state", "/master/slave_prediction", "/master/sim/operator_force",
            "/slave/device/state", "/slave/device/command", "/slave/state",
            "/slave/sim/environment_force", "/slave/environment", "/slave/remote/slave_command",
            "/master/remote/slave_state", "/master/remote/environment", "/diagnostics",
            "/channel/statistics"} <= set(counts), counts
    assert counts == graph.recorded
    # Nothing lost between a publisher and the bag: every device period the controller ran
    # (its diagnostics' last count) has its command in the bag.
    assert counts["/master/device/command"] >= int(status["/master/controller"]["steps"])
    assert graph.result.escalated == {}
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert _alive_on_domain(ros_domain) == []


@pytest.mark.ros
def test_a_failing_node_is_named_with_its_stderr(tmp_path: Path, ros_domain: int) -> None:
    config = tmp_path / "failing.yaml"
    config.write_text(
        "processes:\n"
        "  - {name: fine, executable: teleop_channel_node, node: /channel}\n"
        "  - {name: broken, executable: teleop_sim_node, node: /master/sim}\n"
        "expect: {/never/published: [1, 0]}\n", encoding="utf-8")
    overrides = {"/master/sim": {"rate_hz": 3.0}}
    with pytest.raises(NodeFailedError) as failure, Graph(
            load_config(config), domain_id=ros_domain, overrides=overrides,
            run_dir=tmp_path / "logs") as g:
        g.wait_connected(30.0)
    text = str(failure.value)
    assert "process broken (teleop_sim_node) exited with status 2" in text
    assert "teleop_sim_node: error: parameter rate_hz" in text
    assert _alive_on_domain(ros_domain) == []


@pytest.mark.ros
def test_cli_stops_everything_on_sigint(tmp_path: Path, ros_domain: int) -> None:
    cli = subprocess.Popen(
        [sys.executable, "-m", "teleop_bringup.cli", "graph", "--domain-id",
         str(ros_domain), "--logs", str(tmp_path / "logs"), "--set",
         "/channel:forward.delay=0.02"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert cli.stdout is not None
        line = cli.stdout.readline()  # blocks until connected (or the CLI failed)
        assert "connected" in line, line + cli.stderr.read() if cli.stderr else ""
        # The CLI itself inherits ROS_DOMAIN_ID from the fixture: count its children only
        # (the default graph's two site processes).
        assert len(set(_alive_on_domain(ros_domain)) - {cli.pid}) >= 2
        cli.send_signal(signal.SIGINT)
        out, err = cli.communicate(timeout=30)
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    assert cli.returncode == 0, err
    assert "status:" in out
    assert "did not stop" not in err
    assert _alive_on_domain(ros_domain) == []


def test_overrides_file_is_written_once_not_at_every_spawn(
        tmp_path: Path, ros_domain: int) -> None:
    """Processes spawned earlier may still be reading the overrides file: building the next
    command line must not rewrite it (a reader once saw it empty) unless the overrides changed,
    and then it is replaced whole (a new file, not truncated in place)."""
    config = load_config("default")
    graph = Graph(config, domain_id=ros_domain, run_dir=tmp_path,
                  overrides={"/channel": {"forward.delay": 0.02}})
    spec = config.processes[0]
    graph.argv(spec)
    path = tmp_path / "overrides.params.yaml"
    first = path.stat()
    graph.argv(spec)
    assert path.stat().st_ino == first.st_ino
    assert path.stat().st_mtime_ns == first.st_mtime_ns
    graph.overrides["/channel"]["forward.delay"] = 0.03
    graph.argv(spec)
    assert path.stat().st_ino != first.st_ino
    assert "0.03" in path.read_text(encoding="utf-8")



def _participant_id(profile: Path) -> int | None:
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    found = ElementTree.parse(profile).getroot().find("f:participant/f:rtps/f:participantID", ns)
    return None if found is None else int(found.text or "")


def test_a_restarted_process_is_a_participant_of_its_own(
        tmp_path: Path, ros_domain: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """After a SIGKILL, the dead participant's id and shared-memory ports are free again: a
    restart gets an id nobody had, from 31 down (rmw_fastrtps announces to ids 0-31 on
    localhost), and says so when none is left."""
    monkeypatch.delenv(PROFILE_VARIABLE, raising=False)
    config = load_config("default")
    graph = Graph(config, domain_id=ros_domain, run_dir=tmp_path)
    assert _participant_id(Path(graph.env[PROFILE_VARIABLE])) is None  # Fast DDS chooses
    spawned: list[int | None] = []
    monkeypatch.setattr(graph, "_spawn", lambda spec, participant_id: spawned.append(
        participant_id))
    name = config.processes[0].name
    graph.processes[name] = object()  # type: ignore[assignment]  # "started" once
    for _ in RESTART_PARTICIPANT_IDS:
        graph.restart(name)
    assert spawned == list(range(31, 15, -1))
    with pytest.raises(TeleopError, match="every participant id kept for restarts is taken"):
        graph.restart(name)
    with pytest.raises(ConfigError, match=r"outside the 0\.\.31"):
        fastdds_profile(32)


def test_profiles_of_a_participant_on_shared_memory_and_on_udp_only() -> None:
    """The graph's profile keeps shared memory; the UDP-only one (for a process the caller
    kills) has one loopback UDP transport, announces to the localhost ids, and fixes the id
    when asked."""
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    shm = ElementTree.fromstring(fastdds_profile(30))
    assert [t.text for t in shm.iterfind(".//f:transport_descriptor/f:type", ns)] == \
        ["SHM", "UDPv4"]
    assert shm.findtext(".//f:participantID", namespaces=ns) == "30"
    udp = ElementTree.fromstring(fastdds_udp_profile())
    assert [t.text for t in udp.iterfind(".//f:transport_descriptor/f:type", ns)] == ["UDPv4"]
    assert udp.findtext(".//f:interfaceWhiteList/f:address", namespaces=ns) == "127.0.0.1"
    assert udp.findtext(".//f:maxInitialPeersRange", namespaces=ns) == "32"
    assert udp.findtext(".//f:initialPeersList//f:address", namespaces=ns) == "127.0.0.1"
    assert udp.find(".//f:participantID", ns) is None
    assert ElementTree.fromstring(fastdds_udp_profile(31)).findtext(
        ".//f:participantID", namespaces=ns) == "31"
    with pytest.raises(ConfigError, match="unknown processes nope"):
        Graph(load_config("default"), udp_only=["nope"])
