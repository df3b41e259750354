"""`teleop`: the project's command line.

Each subcommand lives in `teleop_bringup.commands.<name>` and is imported only when used, so
`teleop experiment` does not pay for rclpy and `teleop graph` does not pay for matplotlib.
Errors the project raises on purpose (`TeleopError`) become one line on stderr and exit
status 2; nothing is written before the input has been validated.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from teleop_core.errors import StopRequested, TeleopError

COMMANDS = {
    "experiment": "run a thesis scenario offline, in closed loop, faster than real time",
    "sweep": "compare delay compensation: delay x force-feedback mode x passivity layer",
    "bag": "record, play and inspect rosbag2 MCAP bags on the live ROS graph",
    "graph": "start the live node graph of a config (composed site processes) and run it",
    "params": "print a scenario as the live nodes' ROS 2 parameters (a params file)",
    "demo": "run the live graph in simulation, record it, print its metrics and figures",
    "estimate": "estimate the environment (contact model + RLS) offline from a bag",
    "dataset": "simulate estimation data sets as bags (table 6.1, the 6.2.4 experiments)",
    "compare": "compare contact models × estimators over a data set (and the LSTM baseline)",
}
"""Subcommand → one-line help; the module `teleop_bringup.commands.<name>` implements it."""

EXIT_USAGE = 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="teleop",
        description="Time-delayed bilateral teleoperation with virtual environment reconstruction.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS.items():
        module = importlib.import_module(f"teleop_bringup.commands.{name.replace('-', '_')}")
        module.add_arguments(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `teleop` console script."""
    args = _parser().parse_args(argv)
    try:
        status: int = args.run(args)
    except StopRequested:
        print(f"teleop {args.command}: interrupted", file=sys.stderr)
        return 130
    except TeleopError as exc:
        print(f"teleop {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"teleop {args.command}: interrupted", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())
