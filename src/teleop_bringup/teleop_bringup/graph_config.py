"""Graph configs: which nodes run, in which processes, with which parameters and topology.

A *graph config* (``config/<name>.yaml``)::

    description: one line
    extends: default            # optional: inherit everything, params are appended
    time: real                  # real | sim (every process gets use_sim_time)
    params: [default.params.yaml]
    processes:
      # several nodes composed in one process and executor (`teleop_container`); a device
      # and its controller there are wired in-process (teleop_runtime.composition)
      - name: master
        priority: 30            # SCHED_FIFO where permitted (`realtime`); nice: 0-19
        nodes:
          - {executable: teleop_sim_node, node: /master/sim}
          - {executable: teleop_master_node, node: /master/controller}
      # one node in its own process (its console script)
      - {name: channel, executable: teleop_channel_node, node: /channel, priority: 28}
      - {name: drive, executable: teleop_emulated_drive, node: /sim, args: [--operator]}
    start: [/master/sim]        # nodes whose scenario clock (`epoch`) starts once connected
    realtime: true
    expect: {/master/slave_command: [1, 1]}   # topic: [publishers, subscribers] at least
    expect_split: {/master/device/state: [1, 1]}  # more, when run one process per node
    record: [/master/device/state]           # what --record records (default: everything)

`GraphConfig.with_layout("per-node")` runs the same nodes one process each (a device on its
own host, the layout the benchmark compares against); `GraphConfig.with_apart(node)` moves
one node out into a process of its own and keeps the rest composed (a controller that can
die while its device lives on: `test/graph/test_faults.py`).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import yaml
from teleop_core.errors import ConfigError


def config_dirs() -> list[Path]:
    """Where named configs are looked for: the source tree, then the installed share dir."""
    here = Path(__file__).resolve().parent.parent / "config"
    share = Path(sys.prefix) / "share" / "teleop_bringup" / "config"
    return [d for d in (here, share) if d.is_dir()]


def list_configs() -> list[str]:
    """Names of the graph configs found (files with a `processes` list or an `extends`)."""
    names: set[str] = set()
    for d in config_dirs():
        for path in d.glob("*.yaml"):
            if path.name.endswith(".params.yaml"):
                continue
            names.add(path.stem)
    return sorted(names)


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph: the console script (or component) and its name."""

    executable: str
    node: str
    """Fully qualified node name, e.g. /master/sim."""
    nice: int | None = None
    """Niceness of its own process when the layout runs one process per node (None: the
    composed process's)."""
    priority: int | None = None
    """SCHED_FIFO priority of its own process in the one-process-per-node layout."""

    @property
    def namespace(self) -> str:
        """The node's namespace."""
        return self.node.rsplit("/", 1)[0] or "/"

    @property
    def basename(self) -> str:
        """The node's name without namespace."""
        return self.node.rsplit("/", 1)[1]

    @property
    def split_name(self) -> str:
        """Its process name in the one-process-per-node layout: site_name (slave_sim)."""
        return f"{self.namespace.strip('/').replace('/', '_')}_{self.basename}".strip("_")


@dataclass(frozen=True)
class ProcessSpec:
    """One process of the graph: one node's console script, or several nodes composed on
    one executor (`teleop_container`)."""

    name: str
    nodes: tuple[NodeSpec, ...]
    params: tuple[Path, ...] = ()
    """Params files of this process only (after the graph's)."""
    nice: int = 0
    """Scheduling niceness added to the process (0: as the harness; > 0: yields the CPU to
    the real-time chain)."""
    priority: int = 0
    """SCHED_FIFO priority (1-99) when the graph runs real-time scheduling; 0: normal."""
    args: tuple[str, ...] = ()
    """Program arguments before `--ros-args` (e.g. the options of `teleop_emulated_drive`);
    single-node processes only."""

    @property
    def composed(self) -> bool:
        """True when the process hosts several nodes."""
        return len(self.nodes) > 1

    def split(self) -> tuple[ProcessSpec, ...]:
        """One process per node (each with this process's params and scheduling unless
        the node sets its own)."""
        if not self.composed:
            return (self,)
        return tuple(
            ProcessSpec(n.split_name, (n,), self.params,
                        self.nice if n.nice is None else n.nice,
                        self.priority if n.priority is None else n.priority)
            for n in self.nodes)


Layout = Literal["composed", "per-node"]
"""How nodes map to processes: as the config composes them, or one process per node."""


@dataclass(frozen=True)
class GraphConfig:
    """A parsed graph config (see the module docstring)."""

    name: str
    path: Path
    description: str
    time: Literal["real", "sim"]
    params: tuple[Path, ...]
    processes: tuple[ProcessSpec, ...]
    start: tuple[str, ...]
    expect: Mapping[str, tuple[int, int]]
    record: tuple[str, ...] | None
    realtime: bool = False
    """Run the processes with a `priority` under SCHED_FIFO, where permitted."""
    expect_split: Mapping[str, tuple[int, int]] = field(default_factory=dict)
    """Extra topology of the one-process-per-node layout (the device links that composed
    processes wire in-process)."""

    @property
    def nodes(self) -> tuple[NodeSpec, ...]:
        """Every node of the graph."""
        return tuple(n for p in self.processes for n in p.nodes)

    def with_layout(self, layout: Layout) -> GraphConfig:
        """This config with its composed processes split into one process per node."""
        if layout == "composed":
            return self
        if layout != "per-node":
            raise ConfigError(f"layout must be composed or per-node, got {layout!r}")
        processes = tuple(s for p in self.processes for s in p.split())
        return replace(self, processes=processes,
                       expect={**self.expect, **self.expect_split}, expect_split={})

    def with_apart(self, node: str) -> GraphConfig:
        """This config with `node` in a process of its own (named as in the per-node
        layout) and the other nodes of its process still composed; the topology expected
        grows by the links of that node's site (`expect_split` in its namespace; none for a
        node in the root namespace, such as the channel)."""
        processes: list[ProcessSpec] = []
        moved: NodeSpec | None = None
        for p in self.processes:
            apart = [n for n in p.nodes if n.node == node]
            if not apart or not p.composed:
                processes.append(p)
                continue
            moved = apart[0]
            rest = tuple(n for n in p.nodes if n.node != node)
            processes.append(replace(p, nodes=rest))
            processes.extend(s for s in p.split() if s.nodes == (moved,))
        if moved is None:
            raise ConfigError(f"config {self.name}: no composed process has the node {node!r}; "
                              f"nodes: {', '.join(n.node for n in self.nodes)}")
        # A site's node takes its site's links over DDS now; a node of no site (the channel)
        # none that the composed processes had in-process.
        site = f"{moved.namespace.rstrip('/')}/"
        links = ({t: c for t, c in self.expect_split.items() if t.startswith(site)}
                 if moved.namespace != "/" else {})
        return replace(self, processes=tuple(processes), expect={**self.expect, **links})

    def process(self, name: str) -> ProcessSpec:
        """The process called `name` (ConfigError listing the names)."""
        for p in self.processes:
            if p.name == name:
                return p
        raise ConfigError(
            f"config {self.name}: no process {name!r}; "
            f"processes: {', '.join(p.name for p in self.processes)}")


def _resolve_config_path(name_or_file: str | Path) -> Path:
    candidate = Path(name_or_file)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        if not candidate.is_file():
            raise ConfigError(f"graph config {candidate}: no such file")
        return candidate.resolve()
    for d in config_dirs():
        path = d / f"{name_or_file}.yaml"
        if path.is_file():
            return path
    raise ConfigError(
        f"unknown graph config {str(name_or_file)!r}; known: {', '.join(list_configs())}")


def _load_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"graph config {path}: cannot read: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"graph config {path}: expected a mapping at the top level")
    return data


def _strings(path: Path, data: Mapping[str, Any], key: str) -> list[str]:
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"graph config {path}: {key} must be a list of strings")
    return list(value)


def _params_file(path: Path, name: str) -> Path:
    file = (path.parent / name).resolve()
    if not file.is_file():
        raise ConfigError(f"graph config {path}: params file {name} not found")
    return file


_KEYS = {"description", "extends", "time", "params", "processes", "start", "expect",
         "expect_split", "record", "realtime"}


def load_config(name_or_file: str | Path, _seen: tuple[Path, ...] = ()) -> GraphConfig:
    """A graph config by name (config/<name>.yaml) or path; ConfigError says what is wrong."""
    path = _resolve_config_path(name_or_file)
    if path in _seen:
        raise ConfigError(f"graph config {path}: `extends` loops")
    data = _load_yaml(path)
    unknown = set(data) - _KEYS
    if unknown:
        raise ConfigError(f"graph config {path}: unknown keys {', '.join(sorted(unknown))}")
    base = load_config(str(data["extends"]), (*_seen, path)) if "extends" in data else None
    params = tuple(_params_file(path, n) for n in _strings(path, data, "params"))
    processes: tuple[ProcessSpec, ...] = base.processes if base else ()
    if "processes" in data:
        raw = data["processes"]
        if not isinstance(raw, list):
            raise ConfigError(f"graph config {path}: processes must be a list")
        processes = tuple(_process(path, entry) for entry in raw)
    names = [p.name for p in processes]
    if not processes or len(set(names)) != len(names):
        raise ConfigError(f"graph config {path}: needs processes with distinct names")
    time_mode = data.get("time", base.time if base else "real")
    if time_mode not in ("real", "sim"):
        raise ConfigError(f"graph config {path}: time must be real or sim, got {time_mode!r}")
    expect = _expect(path, data, "expect", base.expect if base else {})
    expect_split = _expect(path, data, "expect_split", base.expect_split if base else {})
    nodes = {n.node for p in processes for n in p.nodes}
    if len(nodes) != sum(len(p.nodes) for p in processes):
        raise ConfigError(f"graph config {path}: a node appears twice")
    start = tuple(_strings(path, data, "start")) if "start" in data else (
        base.start if base else ())
    if set(start) - nodes:
        raise ConfigError(f"graph config {path}: start names unknown nodes "
                          f"{', '.join(sorted(set(start) - nodes))}")
    record = (tuple(_strings(path, data, "record")) if "record" in data
              else base.record if base else None)
    realtime = data.get("realtime", base.realtime if base else False)
    if not isinstance(realtime, bool):
        raise ConfigError(f"graph config {path}: realtime must be true or false")
    return GraphConfig(
        name=path.stem,
        path=path,
        description=str(data.get("description", base.description if base else "")),
        time=time_mode,
        params=(*(base.params if base else ()), *params),
        processes=processes,
        start=start,
        expect=expect,
        record=record,
        realtime=realtime,
        expect_split=expect_split,
    )


def _expect(path: Path, data: Mapping[str, Any], key: str,
            base: Mapping[str, tuple[int, int]]) -> dict[str, tuple[int, int]]:
    expect = dict(base)
    for topic, counts in (data.get(key) or {}).items():
        if not (isinstance(counts, list) and len(counts) == 2
                and all(isinstance(c, int) and c >= 0 for c in counts)):
            raise ConfigError(
                f"graph config {path}: {key} {topic}: needs [publishers, subscribers]")
        expect[str(topic)] = (counts[0], counts[1])
    return expect


def _scheduling(path: Path, entry: Mapping[str, Any], default: int | None
                ) -> tuple[int | None, int | None]:
    nice, priority = entry.get("nice", default), entry.get("priority", default)
    if nice is not None and not (isinstance(nice, int) and 0 <= nice <= 19):
        raise ConfigError(f"graph config {path}: nice must be an integer in [0, 19]")
    if priority is not None and not (isinstance(priority, int) and 0 <= priority <= 99):
        raise ConfigError(f"graph config {path}: priority must be an integer in [0, 99]")
    return nice, priority


def _node(path: Path, entry: object) -> NodeSpec:
    if not isinstance(entry, dict) or not {"executable", "node"} <= set(entry):
        raise ConfigError(f"graph config {path}: each node needs executable and node")
    node = str(entry["node"])
    if not node.startswith("/") or node.endswith("/"):
        raise ConfigError(f"graph config {path}: node {node!r} must be /ns/name")
    nice, priority = _scheduling(path, entry, None)
    return NodeSpec(str(entry["executable"]), node, nice, priority)


def _process(path: Path, entry: object) -> ProcessSpec:
    """One `processes` entry: `{name, executable, node, ...}` or `{name, nodes: [...]}`."""
    if not isinstance(entry, dict) or "name" not in entry or (
            ("nodes" in entry) == ("executable" in entry or "node" in entry)):
        raise ConfigError(f"graph config {path}: each process needs a name and either "
                          "executable and node, or nodes")
    name = str(entry["name"])
    if "nodes" in entry:
        raw = entry["nodes"]
        if not isinstance(raw, list) or not raw:
            raise ConfigError(f"graph config {path}: nodes of {name} must be a list")
        nodes = tuple(_node(path, n) for n in raw)
        if "args" in entry and len(nodes) > 1:
            raise ConfigError(f"graph config {path}: a composed process ({name}) takes no "
                              "args")
    else:
        nodes = (_node(path, {k: entry[k] for k in ("executable", "node") if k in entry}),)
    nice, priority = _scheduling(path, entry, 0)
    args = entry.get("args", [])
    if not (isinstance(args, list) and all(isinstance(a, str) for a in args)):
        raise ConfigError(f"graph config {path}: args of {name} must be a list of strings")
    return ProcessSpec(name, nodes,
                       tuple(_params_file(path, n) for n in _strings(path, entry, "params")),
                       nice or 0, priority or 0, tuple(args))
