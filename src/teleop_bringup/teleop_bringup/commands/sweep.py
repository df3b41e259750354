"""`teleop sweep`: delay × force-feedback mode × passivity layer, as a table and a figure."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        msg = f"expected comma-separated numbers, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None


def _words(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop sweep`."""
    parser.add_argument("--scenario", default="thesis-6.2.5-2", help="scenario to sweep")
    parser.add_argument("--delays", type=_floats, default=[0.0, 0.2, 0.4, 0.6, 0.8, 1.0],
                        help="one-way delays in s (comma-separated)")
    parser.add_argument("--feedback", type=_words, default=["local", "delayed", "none"],
                        help="force-feedback modes, comma-separated: local, delayed, none, "
                        "or ground_truth (local rendering of the true material)")
    parser.add_argument("--passivity", type=_words, default=["off", "on"],
                        help="passivity layer settings (comma-separated on/off)")
    parser.add_argument("--set", dest="assignments", action="append", default=[],
                        metavar="KEY=VALUE", help="extra setting for every run (repeatable)")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: cores)")
    parser.add_argument("--out", type=Path, default=Path("out/sweep"),
                        help="folder for sweep.json and transparency_vs_delay.png")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Validate the whole grid, run it, print the table, write JSON and the figure."""
    from teleop_core.errors import ConfigError

    from teleop_bringup.experiment import sweep
    from teleop_bringup.experiment.export import check_output, json_safe

    flags = {"on": True, "off": False}
    if bad := [p for p in args.passivity if p not in flags]:
        raise ConfigError(f"--passivity {','.join(bad)}: expected on or off")
    if any(d < 0 for d in args.delays) or not args.delays:
        raise ConfigError(f"--delays {args.delays}: need one or more delays >= 0")
    grid = sweep.points(args.delays, args.feedback, [flags[p] for p in args.passivity])
    sweep.validate(args.scenario, grid, args.assignments)
    check_output(args.out)
    rows = sweep.sweep(args.scenario, grid, args.assignments, args.jobs)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep.json").write_text(json.dumps(json_safe({"rows": rows}), indent=2) + "\n")
    figure = sweep.figure(rows, args.scenario, args.out / "transparency_vs_delay.png")
    if args.json:
        print(json.dumps(json_safe(rows), indent=2))
    else:
        print(sweep.table(rows))
        print(f"  wrote {args.out / 'sweep.json'}\n  wrote {figure}")
    return 0
