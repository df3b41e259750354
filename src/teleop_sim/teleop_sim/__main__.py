"""Console script `teleop_sim_node`, also `python -m teleop_sim`: `teleop_sim.node`
behind the start-up guard of `teleop_runtime.launch`."""

import sys

from teleop_runtime.launch import launch


def main() -> int:
    """Run `teleop_sim.node.main` once SIGINT and SIGTERM are guarded."""
    return launch("teleop_sim.node")


if __name__ == "__main__":
    sys.exit(main())
