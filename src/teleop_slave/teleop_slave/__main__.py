"""Console script `teleop_slave_node`, also `python -m teleop_slave`: `teleop_slave.node`
behind the start-up guard of `teleop_runtime.launch`."""

import sys

from teleop_runtime.launch import launch


def main() -> int:
    """Run `teleop_slave.node.main` once SIGINT and SIGTERM are guarded."""
    return launch("teleop_slave.node")


if __name__ == "__main__":
    sys.exit(main())
