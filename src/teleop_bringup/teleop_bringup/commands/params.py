"""`teleop params SCENARIO [--set key=value]...`: a scenario as the live nodes' parameters.

Prints a ROS 2 params file (`/node: ros__parameters: ...`) with every parameter the offline
scenario sets on each node of the graph, through the one mapping the offline runner builds
its controllers from (`teleop_bringup.experiment.node_parameters`): a graph run with this file
(a graph config's `params`, or `ros2 run ... --ros-args --params-file FILE`) runs the laws
`teleop experiment` runs. Settings with no live counterpart are refused (exit 2).
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop params`."""
    parser.add_argument("scenario", help="a scenario of `teleop experiment --list`")
    parser.add_argument("--set", dest="assignments", action="append", default=[],
                        metavar="KEY=VALUE", help="a scenario setting (repeatable)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Print the params file."""
    import yaml

    from teleop_bringup.experiment.node_parameters import live_parameters
    from teleop_bringup.experiment.scenarios import scenario

    values = scenario(args.scenario).resolve(args.assignments)
    params = live_parameters(values)
    doc = {node: {"ros__parameters": dict(sorted(p.items()))} for node, p in params.items()}
    print(f"# teleop params {args.scenario} " + " ".join(f"--set {a}" for a in args.assignments))
    print(yaml.safe_dump(doc, sort_keys=False, default_flow_style=False), end="")
    return 0
