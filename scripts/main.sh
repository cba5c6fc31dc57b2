#!/usr/bin/env bash
# The main command: sets up .venv on first use, then runs the testbed benchmark
# (until the paper-scenario runner exists). Extra arguments go to the benchmark.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/env.sh
exec .venv/bin/nsb-transport-bench "$@"
