"""`teleop estimate BAG [--model M] [--estimator E] [--forgetting λ] [--window r]
[--contact-threshold N] [--out DIR] [--json]`: offline environment estimation over a bag."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

_MODELS = ("spring_damper", "mass_spring_damper", "hardening_spring", "spring_damper_affine",
           "hunt_crossley")
_ESTIMATORS = ("rls", "averaged_rls", "sliding_window_rls")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop estimate`."""
    parser.add_argument("bag", type=Path,
                        help="rosbag2 directory, .mcap or .db3 file (ours or another tool's)")
    parser.add_argument("--model", default="spring_damper", metavar="M",
                        help="contact model: " + ", ".join(_MODELS) + " (default spring_damper)")
    parser.add_argument("--estimator", default="rls", metavar="E",
                        help="estimator: " + ", ".join(_ESTIMATORS) + " (default rls)")
    parser.add_argument("--forgetting", type=float, default=None, metavar="λ",
                        help="forgetting factor in (0, 1] of rls / averaged_rls (default 0.999)")
    parser.add_argument("--window", type=int, default=None, metavar="r",
                        help="window in samples: averaged_rls (default 10), "
                             "sliding_window_rls (default 500)")
    parser.add_argument("--contact-threshold", type=float, default=None, metavar="N",
                        help="RFOB force above which the slave is in contact (default 0.5 N)")
    parser.add_argument("--force-lag", type=float, default=None, metavar="RAD_S",
                        help="RFOB bandwidth g_r of the recording, for filter matching "
                             "(default 500 rad/s; 0 = no matching)")
    parser.add_argument("--latch", choices=("refined", "crossing"), default="refined",
                        help="contact position: model-refined touch (default) or the thesis' "
                             "threshold crossing")
    parser.add_argument("--topic", default="/slave/state",
                        help="JointState topic to read (default /slave/state)")
    parser.add_argument("--skip-nonfinite", action="store_true",
                        help="skip samples with NaN/inf values instead of failing")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="write estimate.json, trace.csv, force.png and parameters.png")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Validate the options, stream the bag, print and write the results."""
    from teleop_core.errors import ConfigError
    from teleop_core.estimation.detection import DEFAULT_THRESHOLD_N

    from teleop_bringup.estimate import DEFAULT_FORCE_LAG_RAD_S, EstimateConfig, estimate_bag

    lag = DEFAULT_FORCE_LAG_RAD_S if args.force_lag is None else args.force_lag
    if lag < 0.0:
        raise ConfigError(f"--force-lag {lag:g}: must be ≥ 0 rad/s (0 disables matching)")
    config = EstimateConfig(
        model=args.model,
        estimator=args.estimator,
        forgetting=args.forgetting,
        window=args.window,
        contact_threshold_n=(DEFAULT_THRESHOLD_N if args.contact_threshold is None
                             else args.contact_threshold),
        force_lag_rad_s=lag if lag > 0.0 else None,
        contact_latch=args.latch,
        topic=args.topic,
        skip_nonfinite=args.skip_nonfinite,
    )
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out}: exists and is not a folder")
    result = estimate_bag(args.bag, config)
    written = []
    if args.out is not None:
        from teleop_bringup.estimation_figures import write_outputs

        written = write_outputs(result, args.out)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
        return 0
    print(f"{result.bag}: {config.model} + {config.estimator}, {result.samples} samples "
          f"({result.contact_samples} in contact) in {result.wall_s:.2f} s "
          f"({result.samples_per_s:,.0f} samples/s)")
    for name, value in result.parameters.items():
        conv = result.convergence_time_s.get(name, float("nan"))
        print(f"  {name:18s} {value:14.6g}   converged after {conv:.3g} s")
    print(f"  force reconstruction rms {result.force_reconstruction_rmse_n:.4g} N "
          f"(batch least-squares optimum {result.batch_rmse_n:.4g} N)")
    for path in written:
        print(f"  wrote {path}")
    return 0
