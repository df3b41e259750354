"""Console script `teleop_container` (also `python -m teleop_runtime`): a composed process,
`teleop_runtime.container`, behind the start-up guard of `teleop_runtime.launch`."""

import sys

from teleop_runtime.launch import launch


def main() -> int:
    """Run `teleop_runtime.container.main` once SIGINT and SIGTERM are guarded."""
    return launch("teleop_runtime.container")


if __name__ == "__main__":
    sys.exit(main())
