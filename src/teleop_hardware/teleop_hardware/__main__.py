"""Console script `teleop_hardware_node`, also `python -m teleop_hardware`: `teleop_hardware.node`
behind the start-up guard of `teleop_runtime.launch`."""

import sys

from teleop_runtime.launch import launch


def main() -> int:
    """Run `teleop_hardware.node.main` once SIGINT and SIGTERM are guarded."""
    return launch("teleop_hardware.node")


if __name__ == "__main__":
    sys.exit(main())
