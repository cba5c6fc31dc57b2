#!/usr/bin/env bash
# The test command: sets up .venv on first use, then lints and runs the whole test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/env.sh
.venv/bin/ruff check nsb_transport sim_node controller_node adaptation_node test scripts
exec .venv/bin/python -m pytest "$@"
