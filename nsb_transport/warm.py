"""Compiles the numba kernels into their on-disk caches (``python -m nsb_transport.warm``), as
the set-up step (scripts/env.sh) does once per source change, so that the first run of a fresh
clone goes at warm speed (issue 12, item 4). It runs the first ``WARM_SIM_S`` of
scenarios/paper.yaml through the embedded runner with the bag written and discards the run: the
same kernels, with the same argument types, as any run, sweep or test (numba caches per
argument type, not per array size, so fleet and cable sizes do not matter)."""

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nsb_transport.warm", description=__doc__)
    parser.add_argument("scenario", nargs="?", default="scenarios/paper.yaml", help="scenario YAML file")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    scenario = dataclasses.replace(
        load_scenario(args.scenario), duration_s=WARM_SIM_S, ends_at_path_end=False
    )
    with tempfile.TemporaryDirectory(prefix="nsb_transport-warm-") as tmp:
        result = run_scenario(scenario, Path(tmp) / "run", progress_stream=io.StringIO(), plot=False)
    if result.error is not None:
        print(f"nsb_transport.warm: the warm-up run ended with {result.error}", file=sys.stderr)
        return 1
    print(
        f"nsb_transport: numba kernels compiled and cached in {time.perf_counter() - started:.0f} s",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
