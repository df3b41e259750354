"""Console script `teleop_channel_node`, also `python -m teleop_channel`: `teleop_channel.node`
behind the start-up guard of `teleop_runtime.launch`."""

import sys

from teleop_runtime.launch import launch


def main() -> int:
    """Run `teleop_channel.node.main` once SIGINT and SIGTERM are guarded."""
    return launch("teleop_channel.node")


if __name__ == "__main__":
    sys.exit(main())
