"""`teleop_container`: several nodes composed in one process, on one executor.

The rclpy counterpart of ROS 2's component container: ::

    teleop_container --node teleop_sim_node:/slave/sim --node teleop_slave_node:/slave/controller \\
        --node teleop_estimator_node:/slave/estimator --ros-args --params-file site.params.yaml

Each `--node EXECUTABLE:/namespace/name` is looked up among the components the packages
register under the entry-point group `teleop.components` (one per node console script, same
name) and built with that name and namespace; params files and remaps after `--ros-args`
apply to every node (params files select by node name, as for separate processes). The nodes
are then wired in-process where they meet (`teleop_runtime.composition.compose`): a device
and its site controller without the DDS hop, the slave controller's state to the estimator.
Exit status: 0, 2 for a bad node list or bad parameters.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points

from teleop_core.errors import ConfigError

from teleop_runtime.composition import compose
from teleop_runtime.session import EXIT_CONFIG, Component, Session, run

PROGRAM = "teleop_container"
COMPONENT_GROUP = "teleop.components"
"""Entry-point group of the node components: name = the node's console script."""

ComponentFactory = Callable[[Session, str, str | None], Component]


def components() -> dict[str, ComponentFactory]:
    """The registered components by executable name."""
    return {ep.name: ep.load() for ep in entry_points(group=COMPONENT_GROUP)}


def parse_node(text: str) -> tuple[str, str, str]:
    """``EXECUTABLE:/namespace/name`` -> (executable, namespace, name); ConfigError."""
    executable, sep, fqn = text.partition(":")
    if not sep or not executable or not fqn.startswith("/") or fqn.endswith("/"):
        raise ConfigError(f"--node {text!r}: expected EXECUTABLE:/namespace/name")
    namespace, _, name = fqn.rpartition("/")
    return executable, namespace or "/", name


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.split("\n\n")[0])
    parser.add_argument("--node", action="append", default=[], required=True,
                        metavar="EXECUTABLE:/NS/NAME", help="a node to host (repeatable)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_container`."""
    full = list(sys.argv if argv is None else argv)
    own = full[1:full.index("--ros-args")] if "--ros-args" in full else full[1:]
    args = _parser().parse_args(own)
    try:
        specs = [parse_node(text) for text in args.node]
        registry = components()
        unknown = sorted({exe for exe, _, _ in specs} - set(registry))
        if unknown:
            raise ConfigError(f"no component {', '.join(unknown)}; known: "
                              f"{', '.join(sorted(registry))}")
    except ConfigError as exc:
        print(f"{PROGRAM}: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG

    def build(session: Session) -> list[Component]:
        built = [registry[exe](session, name, namespace) for exe, namespace, name in specs]
        for line in compose([node for node, _ in built]):
            print(f"{PROGRAM}: in-process {line}", flush=True)
        return built

    return run(PROGRAM, build, full)


if __name__ == "__main__":
    sys.exit(main())
