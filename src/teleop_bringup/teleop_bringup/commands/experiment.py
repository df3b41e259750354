"""`teleop experiment SCENARIO [--set key=value]... [--out DIR] [--json]`."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop experiment`."""
    parser.add_argument("scenario", nargs="?", help="scenario name (see --list)")
    parser.add_argument("--set", dest="assignments", action="append", default=[],
                        metavar="KEY=VALUE", help="override a setting (repeatable)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder for the bag, metrics.json and figures "
                             "(default: out/SCENARIO)")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.add_argument("--bag-rate", type=float, default=1000.0, metavar="HZ",
                        help="sample rate of the recorded bag (default 1000, the live graph's "
                             "device rate; at most the control rate)")
    parser.add_argument("--no-bag", action="store_true", help="do not write the MCAP bag")
    parser.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    parser.add_argument("--list", action="store_true",
                        help="list the scenarios and every settable key, then exit")
    parser.set_defaults(run=run)


def _list() -> int:
    from teleop_bringup.experiment.scenarios import SCENARIOS, SETTINGS

    print("scenarios:")
    for s in SCENARIOS.values():
        print(f"  {s.name:16s} {s.summary}")
    print("\nkeys (--set key=value):")
    for setting in SETTINGS.settings.values():
        rng = ""
        if setting.choices:
            rng = " {" + ", ".join(c or "''" for c in setting.choices) + "}"
        elif not isinstance(setting.default, (bool, str)):
            rng = f" [{setting.minimum:g}, {setting.maximum:g}]"
        print(f"  {setting.name:28s} {setting.default!s:>10s}{rng}  {setting.description}")
    return 0


def _progress(done: float, total: float) -> None:
    print(f"\r  {done:7.2f} / {total:.2f} s simulated", end="", file=sys.stderr, flush=True)
    if done >= total:
        print(file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Validate everything, run the scenario, then write the outputs."""
    if args.list:
        return _list()
    from teleop_core.errors import ConfigError

    from teleop_bringup.experiment import export
    from teleop_bringup.experiment.figures import FigureWorker
    from teleop_bringup.experiment.metrics import compute_metrics
    from teleop_bringup.experiment.runner import run as run_loop
    from teleop_bringup.experiment.scenarios import scenario

    if not args.scenario:
        raise ConfigError("no scenario given; `teleop experiment --list` shows them")
    chosen = scenario(args.scenario)
    values = chosen.resolve(args.assignments)
    setup = chosen.build(values)
    out: Path = args.out if args.out is not None else Path("out") / chosen.name
    export.check_output(out)
    if not 0.0 < args.bag_rate <= 1.0 / setup.dt:
        raise ConfigError(f"--bag-rate {args.bag_rate:g}: must be in (0, {1.0 / setup.dt:g}] Hz")
    long_run = setup.duration_s >= 5.0 and sys.stderr.isatty()
    with contextlib.ExitStack() as stack:
        figures = None if args.no_figures else stack.enter_context(FigureWorker())
        recording = run_loop(setup, _progress if long_run else None)
        metrics = compute_metrics(recording)
        written = export.write_outputs(
            recording, metrics, out,
            bag_rate_hz=None if args.no_bag else args.bag_rate,
            figures=figures if figures is not None else False,
        )
    if args.json:
        print(json.dumps(export.json_safe(metrics), indent=2))
    else:
        print(export.summary(metrics))
        for path in written:
            print(f"  wrote {path}")
    return 0
