#!/usr/bin/env bash
# Creates (once) the project-local virtual environment .venv with the pinned versions of
# requirements.lock and the project installed in it; prints nothing when it is up to date.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.installed-lock"
PYTHON="${PYTHON:-python3}"
if [[ ! -x "$VENV/bin/python" ]]; then
    echo "nsb_transport: creating $VENV" >&2
    "$PYTHON" -m venv "$VENV"
fi
if [[ ! -f "$STAMP" ]] || ! cmp -s "$ROOT/requirements.lock" "$STAMP"; then
    echo "nsb_transport: installing pinned dependencies (requirements.lock)" >&2
    "$VENV/bin/python" -m pip install --quiet -r "$ROOT/requirements.lock" >&2
    "$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e "$ROOT" >&2
    cp "$ROOT/requirements.lock" "$STAMP"
fi
