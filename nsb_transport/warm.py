"""Compiles the numba kernels into their on-disk caches (``python -m nsb_transport.warm``), as
the set-up step (scripts/env.sh) does once per source change, so that the first run of a fresh
clone goes at warm speed (issue 12, item 4). It runs the first ``WARM_SIM_S`` of each of
``WARM_SCENARIOS`` (one per vehicle kind: each kind has its own kernels and fused loop) through
the embedded runner with the bag written and discards the runs: the same kernels, with the same
argument types, as any run, sweep or test of a one-kind fleet (numba caches per argument type,
not per array size, so fleet and cable sizes do not matter; a mixed fleet's loop compiles on its
first run)."""

from __future__ import annotations

import argparse
import dataclasses
import io
import sys
import tempfile
import time
from pathlib import Path

from nsb_transport.runner import run_scenario
from nsb_transport.scenario import load_scenario

WARM_SIM_S = 0.5
"""Simulated time of the warm-up run [s]: past the first controller, LiDAR and recording ticks."""

WARM_SCENARIOS = ("scenarios/paper.yaml", "scenarios/paper_quadrotors.yaml")
"""The scenarios warmed by default: the X-Cells' and the quadrotors' paper runs."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nsb_transport.warm", description=__doc__)
    parser.add_argument(
        "scenarios",
        nargs="*",
        default=list(WARM_SCENARIOS),
        metavar="scenario",
        help=f"scenario YAML files (default: {' '.join(WARM_SCENARIOS)})",
    )
    args = parser.parse_args(argv)
    started = time.perf_counter()
    scenarios = [
        dataclasses.replace(load_scenario(path), duration_s=WARM_SIM_S, ends_at_path_end=False)
        for path in args.scenarios
    ]
    with tempfile.TemporaryDirectory(prefix="nsb_transport-warm-") as tmp:
        for i, scenario in enumerate(scenarios):
            result = run_scenario(scenario, Path(tmp) / f"run{i}", progress_stream=io.StringIO(), plot=False)
            if result.error is not None:
                print(
                    f"nsb_transport.warm: the warm-up run of {args.scenarios[i]} ended with {result.error}",
                    file=sys.stderr,
                )
                return 1
    print(
        f"nsb_transport: numba kernels compiled and cached in {time.perf_counter() - started:.0f} s",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
