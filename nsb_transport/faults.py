"""Write faults of a run (disk full, permissions, I/O errors): their one-line message, and the
disk reserve that keeps room for summary.json once the disk is full (``RUN_DIR/.disk_reserve``,
allocated when the run starts and released to write the summary)."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

# Held free in the run directory while the run goes: summary.json takes ~0.2 MB (its path
# samples), and what is left lets the stopped bag be rebuilt at once on a small disk.
DISK_RESERVE_BYTES = 2**20
DISK_RESERVE_NAME = ".disk_reserve"


FAULT_PREFIX = "cannot write "  # how a fault's message (summary.json ``error``) starts


def fault_message(exc: OSError, what: str) -> str:
    """One line for ``exc`` raised while writing ``what``."""
    return f"{FAULT_PREFIX}{what}: {exc.strerror or type(exc).__name__}"


def is_fault(error: str | None) -> bool:
    """Whether a summary's ``error`` is a write fault's message."""
    return error is not None and error.startswith(FAULT_PREFIX)


def reserve_disk(run_dir: Path, size_bytes: int = DISK_RESERVE_BYTES) -> None:
    """Allocate ``size_bytes`` in ``run_dir`` (``release_disk`` frees them for summary.json);
    nothing if the file system cannot (the run then goes as far as the disk lets it)."""
    path = Path(run_dir, DISK_RESERVE_NAME)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    except OSError:
        return
    try:
        os.posix_fallocate(fd, 0, size_bytes)
    except OSError:
        release_disk(run_dir)
    finally:
        os.close(fd)


def release_disk(run_dir: Path) -> None:
    """Free the space ``reserve_disk`` held."""
    with contextlib.suppress(OSError):
        Path(run_dir, DISK_RESERVE_NAME).unlink(missing_ok=True)
