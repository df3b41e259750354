"""Console script `teleop_estimator_node`, also `python -m teleop_estimator`:
`teleop_estimator.node` behind the start-up guard of `teleop_runtime.launch`."""

import sys

from teleop_runtime.launch import launch


def main() -> int:
    """Run `teleop_estimator.node.main` once SIGINT and SIGTERM are guarded."""
    return launch("teleop_estimator.node")


if __name__ == "__main__":
    sys.exit(main())
