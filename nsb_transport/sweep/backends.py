"""Where a sweep's samples run: worker processes on this machine, or a Dask cluster.

Both take the tasks (``worker.run_task``'s input) and call ``on_result`` in the caller's thread
for each result as it arrives; both run every sample in a ``WorkerProcess`` (on Dask: one per
Dask worker thread, kept between tasks). Ctrl-C (KeyboardInterrupt) stops them: local workers
are sent SIGTERM (their runs end early and are not reported), results that arrived are kept;
on Dask the unfinished tasks are cancelled (runs already started finish on the workers and are
dropped).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nsb_transport.sweep.worker import STATUS_INTERRUPTED, WorkerDiedError, WorkerProcess, error_result

ResultCallback = Callable[[dict[str, Any]], None]
POLL_S = 0.5
"""How often the waiting caller wakes (to redraw the progress line) [s]."""
DASK_CONNECT_TIMEOUT = "10s"
"""How long to try to reach a Dask scheduler."""


class SchedulerError(ConnectionError):
    """The Dask scheduler cannot be reached."""


def run_local(
    tasks: list[dict], workers: int, on_result: ResultCallback, log_dir: Path, on_idle: Callable[[], None]
) -> None:
    """Run ``tasks`` on ``workers`` worker processes (stderr of worker i to log_dir/worker-i.log);
    ``on_idle`` is called at least every POLL_S while waiting."""
    todo: queue.SimpleQueue[dict] = queue.SimpleQueue()
    for task in tasks:
        todo.put(task)
    results: queue.SimpleQueue[dict] = queue.SimpleQueue()
    stopping = threading.Event()
    processes: dict[int, WorkerProcess] = {}
    lock = threading.Lock()

    def serve(slot: int) -> None:
        with open(log_dir / f"worker-{slot}.log", "a") as log:
            process: WorkerProcess | None = None
            while not stopping.is_set():
                try:
                    task = todo.get_nowait()
                except queue.Empty:
                    break
                with lock:
                    if stopping.is_set():
                        break
                    if process is None:
                        process = processes[slot] = WorkerProcess(stderr=log)
                try:
                    result = process.run(task)
                except WorkerDiedError as exc:
                    process = None
                    if stopping.is_set():
                        break
                    result = error_result(task, str(exc))
                results.put(result)
                if result["status"] == STATUS_INTERRUPTED:
                    process = None  # the worker exits after an interrupted run
            if process is not None and not stopping.is_set():
                process.close()

    threads = [
        threading.Thread(target=serve, args=(slot,), daemon=True) for slot in range(min(workers, len(tasks)))
    ]
    for thread in threads:
        thread.start()
    received = 0
    try:
        while received < len(tasks):
            try:
                result = results.get(timeout=POLL_S)
            except queue.Empty:
                on_idle()
                if not any(thread.is_alive() for thread in threads):
                    break
                continue
            received += 1
            on_result(result)
    except KeyboardInterrupt:
        with lock:
            stopping.set()
        for process in list(processes.values()):
            process.stop()
        for thread in threads:
            thread.join()
        while not results.empty():  # runs that finished while we stopped are kept
            on_result(results.get())
        raise
    for thread in threads:
        thread.join()


_thread_state = threading.local()


def dask_run_task(task: dict) -> dict[str, Any]:
    """A Dask task: run ``task`` in this Dask worker thread's own WorkerProcess (started on
    first use, kept for the next tasks)."""
    process: WorkerProcess | None = getattr(_thread_state, "process", None)
    if process is None or process.process.poll() is not None:
        process = _thread_state.process = WorkerProcess()
    try:
        return process.run(task)
    except WorkerDiedError as exc:
        _thread_state.process = None
        return error_result(task, str(exc))


def connect(address: str) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address``; SchedulerError if unreachable."""
    from distributed import Client

    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


def run_dask(tasks: list[dict], client: Any, on_result: ResultCallback, on_idle: Callable[[], None]) -> None:
    """Run ``tasks`` on the Dask cluster of ``client`` (``connect``), then close it."""
    from distributed import as_completed

    futures: list[Any] = []
    try:
        futures = [client.submit(dask_run_task, task, pure=False) for task in tasks]
        task_of = {future.key: task for future, task in zip(futures, tasks, strict=True)}
        pending = as_completed(futures)
        while True:
            batch = pending.next_batch(block=False) if pending.count() else None
            if batch is None:
                break
            if not batch:
                on_idle()
                _wait(POLL_S)
                continue
            for future in batch:
                on_result(_dask_result(future, task_of[future.key]))
    except KeyboardInterrupt:
        client.cancel(futures)
        raise
    finally:
        client.close()


def _wait(seconds: float) -> None:
    threading.Event().wait(seconds)


def _dask_result(future: Any, task: dict) -> dict[str, Any]:
    if future.status == "finished":
        return future.result()
    return error_result(task, f"Dask task {future.status}: {future.exception()!r}")
