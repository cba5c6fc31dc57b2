#!/usr/bin/env bash
# Creates (once) the project-local virtual environment .venv with the pinned versions of
# requirements.lock and the project installed in it (editable); silent when it is up to date.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.installed-stamp"
PYTHON="${PYTHON:-python3}"
WANTED="$(cat "$ROOT/requirements.lock" "$ROOT/setup.py" "$ROOT/setup.cfg" | sha256sum | cut -d' ' -f1)"
if [[ ! -x "$VENV/bin/python" ]]; then
    echo "nsb_transport: creating $VENV" >&2
    "$PYTHON" -m venv "$VENV"
fi
if [[ ! -f "$STAMP" ]] || [[ "$(cat "$STAMP")" != "$WANTED" ]]; then
    echo "nsb_transport: installing pinned dependencies (requirements.lock)" >&2
    "$VENV/bin/python" -m pip install --quiet -r "$ROOT/requirements.lock" >&2
    "$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e "$ROOT" >&2
    # ament_python puts console scripts in lib/<package> (for `ros2 run`); expose them in bin.
    for script in "$VENV"/lib/nsb_transport/*; do
        [[ -e "$script" ]] && ln -sf "$script" "$VENV/bin/$(basename "$script")"
    done
    echo "$WANTED" > "$STAMP"
fi
