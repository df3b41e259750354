"""`teleop dataset PROTOCOL --out DIR [--seed S] [--rate HZ] [--only NAME]...`: simulated bags."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop dataset`."""
    parser.add_argument("protocol", nargs="?",
                        help="table-6.1 (5 materials × 18 references) or thesis-6.2.4 "
                             "(the three estimation experiments)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="folder for the bags, one per experiment (required)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the whole data set")
    parser.add_argument("--rate", type=float, default=5000.0, metavar="HZ",
                        help="bag sample rate (default 5000 = the control rate; lower "
                             "decimates)")
    parser.add_argument("--only", action="append", default=[], metavar="NAME",
                        help="generate only experiments whose name contains NAME (repeatable)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing bags")
    parser.add_argument("--jobs", type=int, default=0,
                        help="worker processes (default: one per core); the bags do not depend "
                             "on it")
    parser.add_argument("--list", action="store_true", help="list the experiments and exit")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Validate, then simulate and write one bag per experiment."""
    import os
    import time

    from teleop_core.errors import ConfigError

    from teleop_bringup.dataset import (
        MANIFEST,
        PROTOCOLS,
        SIM_RATE_HZ,
        describe,
        generate,
        protocol,
        write_manifest,
    )

    if not args.protocol:
        raise ConfigError(f"no protocol given; known: {', '.join(sorted(PROTOCOLS))}")
    experiments = protocol(args.protocol)
    if args.only:
        experiments = [e for e in experiments if any(s in e.name for s in args.only)]
        if not experiments:
            raise ConfigError(f"--only {' '.join(args.only)}: matches no experiment")
    if args.list:
        for e in experiments:
            print(f"{e.name:28s} {describe(e)}")
        return 0
    if args.out is None:
        raise ConfigError("--out DIR is required")
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out}: exists and is not a folder")
    if not 0.0 < args.rate <= SIM_RATE_HZ:
        raise ConfigError(f"--rate {args.rate:g}: must be in (0, {SIM_RATE_HZ:g}] Hz")
    if not args.overwrite:
        taken = [e.name for e in experiments if (args.out / e.name).exists()]
        if taken:
            raise ConfigError(
                f"{len(taken)} bags exist in {args.out} (e.g. {taken[0]}); pass --overwrite"
            )
    if args.jobs < 0:
        raise ConfigError(f"--jobs {args.jobs}: must be ≥ 0")
    jobs = args.jobs or os.cpu_count() or 1
    start = time.perf_counter()
    total = 0
    for i, (experiment, path, samples) in enumerate(
        generate(experiments, args.out, args.seed, rate_hz=args.rate, overwrite=args.overwrite,
                 jobs=jobs)
    ):
        total += samples
        print(f"[{i + 1}/{len(experiments)}] {path}: {samples} samples, {describe(experiment)}")
    wall = time.perf_counter() - start
    write_manifest(args.out / MANIFEST, experiments, args.seed, args.rate)
    print(f"{len(experiments)} bags, {total} samples in {wall:.1f} s; manifest "
          f"{args.out / MANIFEST}")
    return 0
