"""`teleop graph [--config NAME|FILE] [--duration S] [--record DIR] [--set NODE:KEY=VALUE]...`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

EXIT_NODE_FAILED = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop graph`."""
    parser.add_argument("--config", default="default", metavar="NAME|FILE",
                        help="graph config: a name from src/teleop_bringup/config or a YAML "
                             "file (default: default; --list shows them)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="run for S seconds after the graph is connected (default: until "
                             "Ctrl-C)")
    parser.add_argument("--record", type=Path, default=None, metavar="DIR",
                        help="record the config's topics into a rosbag2 MCAP bag DIR")
    parser.add_argument("--domain-id", type=int, default=None, metavar="N",
                        help="ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID, else 42)")
    parser.add_argument("--set", dest="assignments", action="append", default=[],
                        metavar="NODE:KEY=VALUE",
                        help="override a node parameter, e.g. /channel:forward.delay=0.1 "
                             "(YAML value; repeatable)")
    parser.add_argument("--logs", type=Path, default=None, metavar="DIR",
                        help="keep each process's stdout/stderr in DIR (default: a temporary "
                             "folder, kept only when something failed)")
    parser.add_argument("--timeout", type=float, default=30.0, metavar="S",
                        help="how long to wait for the graph to connect (default 30)")
    parser.add_argument("--layout", choices=("composed", "per-node"), default="composed",
                        help="processes as the config composes them (default), or one "
                             "process per node")
    parser.add_argument("--apart", action="append", default=[], metavar="NODE",
                        help="run NODE in a process of its own, the rest as composed (e.g. "
                             "--apart /channel: the channel as its own process, DESIGN §2's "
                             "three-process layout; repeatable)")
    parser.add_argument("--recorder", choices=("composed", "process"), default="composed",
                        help="with --record: every process records what it publishes and the "
                             "parts are merged (default), or a `teleop bag record` process "
                             "subscribes to everything")
    parser.add_argument("--list", action="store_true", help="list the configs and exit")
    parser.set_defaults(run=run)


def parse_assignments(items: list[str]) -> dict[str, dict[str, Any]]:
    """`/node:key=value` strings → overrides (ConfigError on a malformed one)."""
    import yaml
    from teleop_core.errors import ConfigError

    out: dict[str, dict[str, Any]] = {}
    for item in items:
        node, sep, rest = item.partition(":")
        key, eq, text = rest.partition("=")
        if not (sep and eq and node.startswith("/") and key):
            raise ConfigError(f"--set {item!r}: expected /node:key=value")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(f"--set {item!r}: value is not YAML") from None
        out.setdefault(node, {})[key.strip()] = value
    return out


def print_status(statuses: dict[str, dict[str, str]]) -> None:
    """The latest diagnostics of every node and channel direction, one block each."""
    for name in sorted(statuses):
        values = statuses[name]
        text = ", ".join(f"{k}={_short(v)}" for k, v in values.items())
        print(f"  {name}: {text}")


def _short(value: str) -> str:
    try:
        number = float(value)
    except ValueError:
        return value
    return f"{number:.4g}"


def run(args: argparse.Namespace) -> int:
    """Start the graph, run it, stop it; status 1 when a node failed."""
    from teleop_core.errors import StopRequested
    from teleop_runtime.session import stop_on_signals

    from teleop_bringup.graph import (
        Graph,
        NodeFailedError,
        list_configs,
        load_config,
        watch,
    )

    if args.list:
        for name in list_configs():
            print(f"  {name:12s} {load_config(name).description}")
        return 0
    config = load_config(args.config)
    for node in args.apart:
        config = config.with_apart(node)
    overrides = parse_assignments(args.assignments)
    graph = Graph(config, domain_id=args.domain_id, overrides=overrides, run_dir=args.logs,
                  record=args.record, stop=stop_on_signals(), layout=args.layout,
                  recorder=args.recorder)
    for note in graph.notes:
        print(f"teleop graph: note: {note}", file=sys.stderr)
    try:
        with graph:
            took = graph.wait_connected(args.timeout)
            statuses = watch(graph)
            graph.start_scenario()
            span = "until Ctrl-C" if args.duration is None else f"for {args.duration:g} s"
            print(f"teleop graph: {config.name} connected in {took:.1f} s on domain "
                  f"{graph.domain_id}; running {span}", flush=True)
            try:
                if args.duration is None:
                    while True:
                        graph.run(3600.0)
                else:
                    graph.run(args.duration)
            except StopRequested:
                print("teleop graph: stopping", file=sys.stderr, flush=True)
            print("status:")
            print_status(statuses)
    except NodeFailedError as exc:
        print(f"teleop graph: node failed: {exc}", file=sys.stderr)
        print(f"teleop graph: logs in {graph.run_dir}", file=sys.stderr)
        return EXIT_NODE_FAILED
    escalated = graph.result.escalated
    if escalated:
        print("teleop graph: did not stop on SIGINT: "
              + ", ".join(f"{n} ({how})" for n, how in escalated.items()), file=sys.stderr)
    for note in graph.recording_notes():
        print(f"teleop graph: warning: {note}", file=sys.stderr)
    if args.record is not None:
        print(f"  recorded {args.record}")
    return 0
