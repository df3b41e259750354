"""`teleop compare DIR [--models …] [--estimators …] [--jobs N] [--json] [--lstm]`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop compare`."""
    parser.add_argument("folder", type=Path, help="folder of bags, e.g. from `teleop dataset`")
    parser.add_argument("--models", nargs="+", default=None, metavar="M",
                        help="contact models (default: spring_damper mass_spring_damper "
                             "hardening_spring)")
    parser.add_argument("--estimators", nargs="+", default=None, metavar="E",
                        help="estimators (default: rls averaged_rls sliding_window_rls)")
    parser.add_argument("--contact-threshold", type=float, default=None, metavar="N",
                        help="contact threshold (default 0.5 N)")
    parser.add_argument("--latch", choices=("refined", "crossing"), default="refined",
                        help="contact position latch (default refined)")
    parser.add_argument("--jobs", type=int, default=0,
                        help="worker processes (default: one per core)")
    parser.add_argument("--json", action="store_true", help="print the table as JSON")
    parser.add_argument("--lstm", action="store_true",
                        help="also train the table 6.2 LSTM baseline (needs PyTorch, see "
                             "docs/estimation.md)")
    parser.add_argument("--epochs", type=int, default=100,
                        help="LSTM training epochs (default 100, as the thesis)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the LSTM training")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the 3 × 3 comparison (and the LSTM baseline) and print the tables."""
    from teleop_core.errors import ConfigError
    from teleop_core.estimation.detection import DEFAULT_THRESHOLD_N

    from teleop_bringup.comparison import (
        ESTIMATORS,
        MODELS,
        bags_of,
        compare,
        format_table,
        to_json,
    )
    from teleop_bringup.estimate import EstimateConfig

    if args.jobs < 0:
        raise ConfigError(f"--jobs {args.jobs}: must be ≥ 0")
    config = EstimateConfig(
        contact_threshold_n=(DEFAULT_THRESHOLD_N if args.contact_threshold is None
                             else args.contact_threshold),
        contact_latch=args.latch,
    )
    baseline = None
    if args.lstm:
        from teleop_bringup.lstm import LstmSettings, require_torch

        require_torch()
        baseline = LstmSettings(epochs=args.epochs, seed=args.seed)
        baseline.check()
    bags_of(args.folder)
    comparison = compare(args.folder, config, models=args.models or MODELS,
                         estimators=args.estimators or ESTIMATORS, jobs=args.jobs)
    document: dict[str, object] = to_json(comparison)
    if not args.json:
        print(format_table(comparison))
    if baseline is not None:
        from teleop_bringup.lstm import format_lstm_table, lstm_baseline

        report = lstm_baseline(args.folder, baseline, config)
        document["lstm"] = report.to_json()
        if not args.json:
            print()
            print(format_lstm_table(report))
    if args.json:
        print(json.dumps(document, indent=2))
    return 0
