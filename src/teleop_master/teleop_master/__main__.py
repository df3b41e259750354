"""Console script `teleop_master_node`, also `python -m teleop_master`: `teleop_master.node`
behind the start-up guard of `teleop_runtime.launch`."""

import sys

from teleop_runtime.launch import launch


def main() -> int:
    """Run `teleop_master.node.main` once SIGINT and SIGTERM are guarded."""
    return launch("teleop_master.node")


if __name__ == "__main__":
    sys.exit(main())
