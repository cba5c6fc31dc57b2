#!/usr/bin/env bash
# The test command: sets up .venv on first use, then the static checks (ruff lint and format on
# every package, the import contracts of .importlinter, mypy on the library) and the whole test
# suite; any of them failing fails it.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/env.sh
PACKAGES=(nsb_transport nsb_ros sim_node controller_node adaptation_node launch test scripts setup.py)
.venv/bin/ruff check "${PACKAGES[@]}"
.venv/bin/ruff format --check --quiet "${PACKAGES[@]}"
.venv/bin/lint-imports --no-cache --config .importlinter
.venv/bin/mypy --config-file mypy.ini  # nsb_transport (mypy.ini: files)
exec .venv/bin/python -m pytest "$@"
