"""`teleop bag record|play|info`: rosbag2 MCAP bags from and into a live ROS graph.

``record OUT (--topics T... | --all) [--duration S]`` and ``play BAG [--rate R] [--loop]
[--start-offset S] [--topics T...] [--remap FROM:=TO...] [--clock [HZ]]`` stop cleanly on
SIGINT and SIGTERM (the bag is finished, the summary printed, exit status 0);
``info BAG`` prints what ``ros2 bag info`` shows. See docs/bags.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop bag` and its three actions."""
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)

    rec = actions.add_parser("record", help="record topics of the live graph into a bag",
                             description="Record topics of the live ROS graph into an MCAP bag.")
    rec.add_argument("out", type=Path, help="bag directory to create")
    which = rec.add_mutually_exclusive_group(required=True)
    which.add_argument("--topics", nargs="+", metavar="T", help="topics to record")
    which.add_argument("--all", action="store_true",
                       help="every non-hidden topic but /rosout and /parameter_events")
    rec.add_argument("--duration", type=float, default=None, metavar="S",
                     help="stop after S seconds (default: until SIGINT/SIGTERM)")
    rec.add_argument("--use-sim-time", action="store_true",
                     help="stamp messages with the /clock time instead of the system time")
    rec.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    _domain(rec)
    rec.set_defaults(run=_record)

    ply = actions.add_parser("play", help="publish the messages of a bag",
                             description="Publish the messages of a bag with their recorded "
                                         "QoS and timing.")
    ply.add_argument("bag", type=Path, help="bag directory or .mcap file")
    ply.add_argument("--rate", type=float, default=1.0, metavar="R",
                     help="playback speed factor (default 1)")
    ply.add_argument("--loop", action="store_true", help="play again from the start at the end")
    ply.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                     help="skip the first S seconds of the bag")
    ply.add_argument("--topics", nargs="+", metavar="T", default=None,
                     help="play only these topics")
    ply.add_argument("--remap", nargs="+", metavar="FROM:=TO", default=[],
                     help="publish topic FROM as TO")
    ply.add_argument("--clock", type=float, nargs="?", const=None, default=False, metavar="HZ",
                     help="publish /clock at the bag time, HZ times a second (default 40)")
    ply.add_argument("--delay", type=float, default=0.5, metavar="S",
                     help="wait S seconds after creating the publishers, for discovery "
                          "(default 0.5)")
    ply.add_argument("--start-paused", action="store_true",
                     help="wait for a call of the ~/resume service before playing")
    ply.add_argument("--node-name", default="teleop_bag_player",
                     help="player node name; its services are ~/pause and ~/resume")
    _domain(ply)
    ply.set_defaults(run=_play)

    inf = actions.add_parser("info", help="print a bag's topics, counts and time span",
                             description="Print a bag's topics, counts and time span.")
    inf.add_argument("bag", type=Path, help="bag directory or .mcap / .db3 file")
    inf.set_defaults(run=_info)


def _domain(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--domain-id", type=int, default=None, metavar="N",
                        help="ROS domain (default: $ROS_DOMAIN_ID)")


def _record(args: argparse.Namespace) -> int:
    from teleop_runtime.session import stop_on_signals

    from teleop_bringup.bag_tools import record

    summary = record(
        args.out,
        None if args.all else args.topics,
        duration=args.duration,
        stop=stop_on_signals(),
        domain_id=args.domain_id,
        use_sim_time=args.use_sim_time,
        overwrite=args.overwrite,
    )
    print(summary.format(), flush=True)
    return 0


def _play(args: argparse.Namespace) -> int:
    from teleop_runtime.session import stop_on_signals

    from teleop_bringup.bag_tools import DEFAULT_CLOCK_HZ, parse_remaps, play

    clock_hz: float | None
    if args.clock is False:
        clock_hz = None
    else:
        clock_hz = DEFAULT_CLOCK_HZ if args.clock is None else args.clock
    summary = play(
        args.bag,
        rate=args.rate,
        loop=args.loop,
        start_offset=args.start_offset,
        topics=args.topics,
        remap=parse_remaps(args.remap),
        clock_hz=clock_hz,
        delay=args.delay,
        start_paused=args.start_paused,
        domain_id=args.domain_id,
        node_name=args.node_name,
        stop=stop_on_signals(),
    )
    print(summary.format(), flush=True)
    return 0


def _info(args: argparse.Namespace) -> int:
    from teleop_core.bag import bag_info

    print(bag_info(args.bag).format())
    return 0
