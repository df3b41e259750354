#!/usr/bin/env bash
# Create .venv at the repository root (when missing or stale) and install the pinned
# dependencies plus every package under src/ in editable mode. Sourced by the other scripts.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.teleop-installed"
if [ ! -x "$VENV/bin/python" ]; then
    python3.11 -m venv "$VENV" 2>/dev/null || python3 -m venv "$VENV"
fi
want="$(cat "$ROOT/requirements.txt" "$ROOT"/src/*/setup.py | sha256sum | cut -d' ' -f1)"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$want" ]; then
    echo "teleop: installing dependencies into $VENV" >&2
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$ROOT/requirements.txt" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
    pkgs=()
    for p in "$ROOT"/src/*/; do pkgs+=(-e "$p"); done
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps "${pkgs[@]}" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
    echo "$want" > "$STAMP"
fi
export PATH="$VENV/bin:$PATH"
