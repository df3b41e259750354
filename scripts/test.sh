#!/usr/bin/env bash
# Install what is needed (first run only), then run the linters and the whole test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=bootstrap.sh
source "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
ruff check src test scripts
mypy
pytest "$@"
