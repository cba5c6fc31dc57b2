"""``nsb-transport sweep FAMILY.yaml``: Monte-Carlo runs of a scenario family.

Output directory (default ``bags/sweep-<family>-<date>``)::

    family.yaml            the family with its base inline (runs again as it is)
    sweep.json             family name, identity (hash), seed, backend
    summaries/sample-00042.json   each finished sample: parameters, outcome, summary.json
    failed/sample-00042.yaml      each sample that failed: an ordinary scenario file
    runs/sample-00042/     run directories (bag, summary), with --keep only
    results.csv, results.parquet, report.md, plots/*.png
    logs/worker-0.log      the local workers' messages

Ctrl-C or SIGTERM stops the workers. Exit status: 0 every sample that ran passed its
applicable checks (skipped samples do not count); 1 some sample failed a check, diverged or
broke the runner; 2 bad input (family file, output directory, scheduler); 130 interrupted (what
finished is kept and tabled; ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, TextIO

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The sweep sub-command's arguments."""
    parser.add_argument("family", help="family file (see scenarios/sweeps/README.md)")
    parser.add_argument("--samples", type=_positive_int, help="number of samples (default: the family's)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=_positive_int,
        help="local worker processes (default: the cores this process may use)",
    )
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask cluster of this scheduler")
    parser.add_argument("--out", help="output directory (default: bags/sweep-<family>-<date>)")
    parser.add_argument(
        "--resume", action="store_true", help="continue the sweep in --out, skipping finished samples"
    )
    parser.add_argument(
        "--keep", action="store_true", help="keep every run directory (bag included) under runs/"
    )
    parser.add_argument("--no-plot", action="store_true", help="skip the plots")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


class SweepProgress:
    """One progress line with an ETA on a terminal (silent when the stream is not a tty)."""

    def __init__(self, stream: TextIO, name: str, total: int, done: int, enabled: bool | None = None) -> None:
        self.stream = stream
        self.enabled = stream.isatty() if enabled is None else enabled
        self.name = name
        self.total = total
        self.done = done
        self.not_passed = 0
        self._done_before = done
        self._start = time.perf_counter()
        self._last = 0.0

    def finished(self, passed: bool) -> None:
        """One more sample finished."""
        self.done += 1
        self.not_passed += not passed
        self.update(force=True)

    def update(self, force: bool = False) -> None:
        """Redraw at most five times a second."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.2:
            return
        self._last = now
        elapsed = now - self._start
        new = self.done - self._done_before
        eta = _clock(elapsed / new * (self.total - self.done)) if new else "--:--"
        self.stream.write(
            f"\rsweep {self.name}: {self.done}/{self.total} samples, {self.not_passed} not passed  "
            f"{_clock(elapsed)} elapsed, ETA {eta}  "
        )
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM ends a sweep as Ctrl-C does


def family_identity(raw: dict) -> str:
    """What a sweep directory's samples were drawn from (sha256 of the resolved family)."""
    return hashlib.sha256(json.dumps(raw, sort_keys=True).encode()).hexdigest()


def _write_atomic(path: Path, text: str) -> None:
    partial = path.with_name(path.name + ".partial")
    partial.write_text(text)
    os.replace(partial, path)


def load_records(out_dir: Path, planned: int) -> dict[int, dict]:
    """The samples (index < planned) saved in ``out_dir/summaries``: the sweep's record of what
    ran (a sample's summary is written last, after its failed/ file)."""
    records = {}
    for path in sorted((out_dir / "summaries").glob("sample-*.json")):
        record = json.loads(path.read_text())
        if record["index"] < planned:
            records[record["index"]] = record
    return records


def run(args: argparse.Namespace) -> int:
    """Run the sweep sub-command; returns the exit status."""
    import yaml

    from nsb_transport.sweep.backends import SchedulerError, connect, run_dask, run_local
    from nsb_transport.sweep.family import FamilyError, load_family
    from nsb_transport.sweep.results import results_table, table_rows, write_plots, write_report, write_table
    from nsb_transport.sweep.sampling import check_family, sample_name, scenario_yaml
    from nsb_transport.sweep.worker import (
        FINISHED_STATUSES,
        STATUS_INTERRUPTED,
        STATUS_PASSED,
        STATUS_SKIPPED,
    )

    try:
        family = load_family(args.family)
        check_family(family)
    except FamilyError as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    planned = args.samples or family.samples
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out_dir = Path(args.out) if args.out else Path("bags") / f"sweep-{family.name}-{stamp}"
    identity = family_identity(family.raw)
    meta_path = out_dir / "sweep.json"
    if out_dir.exists() and not out_dir.is_dir():
        print(f"nsb-transport: output {out_dir} exists and is not a directory", file=sys.stderr)
        return EXIT_BAD_INPUT
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not args.resume:
            print(
                f"nsb-transport: output directory {out_dir} exists (use --resume or another --out)",
                file=sys.stderr,
            )
            return EXIT_BAD_INPUT
        if not meta_path.is_file() or json.loads(meta_path.read_text()).get("identity") != identity:
            print(
                f"nsb-transport: {out_dir} holds no sweep of this family ({meta_path.name} missing or for "
                f"another family); use another --out",
                file=sys.stderr,
            )
            return EXIT_BAD_INPUT
    if args.scheduler is not None and not args.scheduler.strip():
        print("nsb-transport: --scheduler: an empty address (give the scheduler's, e.g. tcp://host:8786)",
              file=sys.stderr)  # fmt: skip
        return EXIT_BAD_INPUT
    try:
        client = connect(args.scheduler) if args.scheduler else None  # before anything is written
    except SchedulerError as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for sub in ("summaries", "failed", "logs"):
        (out_dir / sub).mkdir(parents=True, exist_ok=True)
    workers = args.workers or len(os.sched_getaffinity(0))  # the cores this process may use
    backend = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{workers} local worker processes"
    meta = {
        "family": family.name,
        "source": family.source,
        "identity": identity,
        "seed": family.seed,
        "max_attempts": family.max_attempts,
        "samples": planned,
        "backend": backend,
    }
    _write_atomic(meta_path, json.dumps(meta, indent=2))
    _write_atomic(out_dir / "family.yaml", yaml.safe_dump(family.raw, sort_keys=False))

    done_before = {
        k: r for k, r in load_records(out_dir, planned).items() if r["status"] in FINISHED_STATUSES
    }
    tasks = [
        {
            "family": family.raw,
            "source": family.source,
            "index": k,
            "run_dir": str((out_dir / "runs" / sample_name(k)).resolve()) if args.keep else None,
        }
        for k in range(planned)
        if k not in done_before
    ]
    progress = SweepProgress(
        sys.stderr, family.name, planned, len(done_before), False if args.quiet else None
    )
    progress.not_passed = sum(r["status"] != STATUS_PASSED for r in done_before.values())

    def on_result(result: dict[str, Any]) -> None:
        if result["status"] == STATUS_INTERRUPTED:
            return  # not finished: runs again on --resume
        name = sample_name(result["index"])
        if result["status"] not in (STATUS_PASSED, STATUS_SKIPPED) and result["scenario"] is not None:
            header = (
                f"Sample {result['index']} of sweep family {family.name} (seed {family.seed}, draw "
                f"{result['attempt']}): {result['status']}.\nRe-run: nsb-transport run failed/{name}.yaml"
            )
            _write_atomic(out_dir / "failed" / f"{name}.yaml", scenario_yaml(result["scenario"], header))
        # Written last: a sample counts as run once its summary is there (Ctrl-C may come anywhere).
        _write_atomic(out_dir / "summaries" / f"{name}.json", json.dumps(result, allow_nan=False))
        progress.finished(result["status"] == STATUS_PASSED)

    interrupted = False
    t0 = time.perf_counter()
    previous_sigterm = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    try:
        if client is not None:
            run_dask(tasks, client, on_result, progress.update)
        elif tasks:
            run_local(tasks, workers, on_result, out_dir / "logs", progress.update)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signal.signal(signal.SIGTERM, previous_sigterm)
    progress.close()
    wall_s = time.perf_counter() - t0

    finished = list(load_records(out_dir, planned).values())  # what is on disk, whenever Ctrl-C came
    write_table(results_table(table_rows(finished)), out_dir)
    report = write_report(finished, meta, out_dir, planned)
    if not args.no_plot:
        write_plots(finished, out_dir)
    not_passed = [r for r in finished if r["status"] not in (STATUS_PASSED, STATUS_SKIPPED)]
    skipped = sum(r["status"] == STATUS_SKIPPED for r in finished)
    print(f"sweep directory: {out_dir}")
    print(
        f"sweep {family.name}: {len(finished)}/{planned} samples finished in {wall_s:.1f} s: "
        f"{len(finished) - len(not_passed) - skipped} passed, {len(not_passed)} not passed, {skipped} skipped"
    )
    print(f"report: {report}")
    if interrupted:
        print(
            "nsb-transport: interrupted; finished samples are kept (continue with --resume)", file=sys.stderr
        )
        return EXIT_INTERRUPTED
    return EXIT_FAILED if not_passed else EXIT_OK
