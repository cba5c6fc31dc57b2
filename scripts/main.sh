#!/usr/bin/env bash
# The main command: sets up .venv on first use, then runs the paper's Section VII experiment in
# the embedded runner (scenarios/paper.yaml) and prints the run directory, the checks of the
# paper's result and the paths of the figures. Extra arguments go to `nsb-transport run`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/env.sh
exec .venv/bin/nsb-transport run scenarios/paper.yaml "$@"
