#!/usr/bin/env bash
# The main job: install what is needed (first run only), then run the whole live graph in
# simulation (`teleop demo`: 300 ms each way, local force feedback), record a bag and print the
# metrics. Extra arguments go to `teleop demo`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=bootstrap.sh
source "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
exec teleop demo "$@"
