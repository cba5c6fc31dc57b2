"""Sweep worker: a process that builds and runs samples with the embedded runner, one at a time.

``python -m nsb_transport.sweep.worker`` reads one task per line on stdin (JSON: ``family``, the
family mapping with its base inline; ``source``, its file name; ``index``; ``run_dir``, where to
keep the run, bag included, or null: then no bag is written and only the summary kept) and
answers each with one JSON line on stdout (``run_task``'s result). The process stays up between
samples, so imports and numba's cache load are paid once per worker, not per sample; every run
still gets a process of its own, outside any thread (the runner's signal handling needs the
main thread). SIGTERM during a run ends it early (``status: interrupted``) and the worker exits;
EOF on stdin ends it between runs.

``WorkerProcess`` is the parent's side: it starts the worker and exchanges the lines.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Any

from nsb_transport.runner import run_scenario
from nsb_transport.scenario import load_scenario
from nsb_transport.sweep.family import Family, family_from_mapping
from nsb_transport.sweep.sampling import build_sample, sample_name, scenario_yaml

STATUS_PASSED, STATUS_FAILED, STATUS_DIVERGED = "passed", "failed", "diverged"
STATUS_ERROR, STATUS_SKIPPED, STATUS_INTERRUPTED = "error", "skipped", "interrupted"
FINISHED_STATUSES = (STATUS_PASSED, STATUS_FAILED, STATUS_DIVERGED, STATUS_SKIPPED)
"""Outcomes ``--resume`` keeps; ``error`` samples (the runner raised, or the worker process died)
run again, and ``interrupted`` ones are never saved."""
EXIT_STATUS = {STATUS_PASSED: 0, STATUS_FAILED: 1, STATUS_DIVERGED: 3}
"""The ``nsb-transport run`` exit status of each outcome of a run."""
STOP_WAIT_S = 10.0
"""How long ``WorkerProcess.stop`` waits for an interrupted run to end before killing it [s]."""


class WorkerDiedError(RuntimeError):
    """The worker process ended without answering a task."""


class _NullStream:
    """A progress stream that drops everything (sweeps draw their own progress)."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


_families: dict[str, Family] = {}


def _family(task: dict) -> Family:
    key = json.dumps(task["family"], sort_keys=True)
    if key not in _families:
        _families.clear()  # one family per sweep: keep only the latest
        _families[key] = family_from_mapping(task["family"], task["source"])
    return _families[key]


def run_task(task: dict) -> dict[str, Any]:
    """Build sample ``task["index"]`` and run it; the result (JSON-ready): ``index``, ``seed``,
    ``attempt``, ``rejections``, ``parameters``, ``scenario``, ``status`` (passed, failed,
    diverged, error, skipped, interrupted), ``exit_status`` (that of ``nsb-transport run``, None
    without a run), ``error``, ``wall_time_s`` (build and run) and ``summary`` (summary.json)."""
    t0 = time.perf_counter()
    family = _family(task)
    sample = build_sample(family, task["index"])
    result: dict[str, Any] = {
        "index": sample.index,
        "seed": sample.seed,
        "attempt": sample.attempt,
        "rejections": list(sample.rejections),
        "parameters": sample.parameters,
        "scenario": sample.scenario,
        "status": STATUS_SKIPPED,
        "exit_status": None,
        "error": None,
        "wall_time_s": None,
        "summary": None,
    }
    if sample.scenario is None:
        result["error"] = f"no valid scenario in {family.max_attempts} attempts"
        return result
    with tempfile.TemporaryDirectory(prefix="nsb-sweep-run-") as tmp:
        scenario_file = Path(tmp) / f"{sample_name(sample.index)}.yaml"
        scenario_file.write_text(scenario_yaml(sample.scenario))
        keep = bool(task.get("run_dir"))
        run_dir = Path(task["run_dir"]) if keep else Path(tmp) / "run"
        try:
            run = run_scenario(
                load_scenario(scenario_file),
                run_dir,
                progress_stream=_NullStream(),
                plot=False,
                overwrite=True,
                record=keep,  # a bag only for a run directory that is kept
            )
            result["summary"] = json.loads((run_dir / "summary.json").read_text())
        except Exception as exc:  # a sweep reports a sample that breaks the runner and goes on
            result.update(status=STATUS_ERROR, error=f"{type(exc).__name__}: {exc}")
            result["wall_time_s"] = time.perf_counter() - t0
            return result
    if run.error == "interrupted":
        status = STATUS_INTERRUPTED
    elif run.error is not None:
        status = STATUS_DIVERGED
    else:
        status = STATUS_PASSED if result["summary"].get("passed") else STATUS_FAILED
    result.update(status=status, exit_status=EXIT_STATUS.get(status), error=run.error)
    result["wall_time_s"] = time.perf_counter() - t0
    return result


def error_result(task: dict, message: str) -> dict[str, Any]:
    """The result of a task whose worker failed before answering."""
    return {
        "index": task["index"], "seed": None, "attempt": None, "rejections": [], "parameters": {},
        "scenario": None, "status": STATUS_ERROR, "exit_status": None, "error": message,
        "wall_time_s": None, "summary": None,
    }  # fmt: skip


def main() -> int:
    """The worker's loop (see the module docstring)."""
    answers: IO[str] = os.fdopen(os.dup(sys.stdout.fileno()), "w")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints must not reach the protocol
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides (and sends SIGTERM)
    for line in sys.stdin:
        result = run_task(json.loads(line))
        answers.write(json.dumps(result, allow_nan=False) + "\n")
        answers.flush()
        if result["status"] == STATUS_INTERRUPTED:
            return 0
    return 0


class WorkerProcess:
    """A running ``nsb_transport.sweep.worker`` and the pipes to it; ``stderr``: where its
    messages go (a file, or None for the parent's)."""

    def __init__(self, stderr: IO | None = None) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "nsb_transport.sweep.worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
            start_new_session=True,  # a terminal's Ctrl-C reaches the parent only; it stops us
        )

    def run(self, task: dict) -> dict[str, Any]:
        """Send ``task`` and wait for its result; WorkerDiedError if the process ended."""
        assert self.process.stdin is not None and self.process.stdout is not None
        try:
            self.process.stdin.write(json.dumps(task) + "\n")
            self.process.stdin.flush()
        except BrokenPipeError:
            raise WorkerDiedError(f"sweep worker ended (exit status {self.process.wait()})") from None
        line = self.process.stdout.readline()
        if not line:
            raise WorkerDiedError(f"sweep worker ended (exit status {self.process.wait()})")
        return json.loads(line)

    def stop(self) -> None:
        """End the worker: a run in progress ends early, the process then exits."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        try:
            self.process.wait(STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()

    def close(self) -> None:
        """End the worker between runs (EOF on its stdin)."""
        if self.process.stdin is not None:
            self.process.stdin.close()
        self.process.wait()


if __name__ == "__main__":
    sys.exit(main())
