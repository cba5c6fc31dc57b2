"""What every command of the package shares: the exit statuses, ``run_command`` (the top of a
command: Ctrl-C and a closed stdout end it without a traceback), the live-view arguments, and
the entry-point group through which ``nsb-transport`` finds the commands of other packages.

The ROS 2 commands (``launch``, ``replay``) live in ``nsb_ros``, which this library does not
import: setup.py declares each in the group ``COMMAND_GROUP`` (``name = module``), and the
module has ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> exit status``. The
CLI reads the group from the installed metadata (``importlib.metadata.entry_points``), so the
library sits below the ROS tools that use it.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

COMMAND_GROUP = "nsb_transport.commands"

EXIT_OK = 0
EXIT_CHECKS_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130
EXIT_PIPE_CLOSED = 141  # 128 + SIGPIPE: what a shell reports for a tool its reader stopped


def run_command(command: Callable[[], int]) -> int:
    """``command()`` (parsing included: ``--help`` prints too); if stdout's reader goes away
    (``| head``), exit EXIT_PIPE_CLOSED with no traceback, as Python's documentation of SIGPIPE
    recommends: stdout is then pointed at /dev/null, so the interpreter's final flush of the
    unwritten rest raises no second BrokenPipeError."""
    try:
        try:
            return command()
        finally:
            if sys.stdout is not None:  # None when started with fd 1 closed
                sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
    except KeyboardInterrupt:  # any phase the command does not handle itself: no traceback
        print("nsb-transport: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        sys.exit(EXIT_PIPE_CLOSED)


def _port(text: str) -> int:
    value = int(text)
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a TCP port in 0..65535, got {text}")
    return value


def _seconds(text: str) -> float:
    value = float(text)
    if not 0.0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds >= 0, got {text}")
    return value


def add_live_arguments(parser: argparse.ArgumentParser, *, wait: bool = False) -> None:
    """``--live`` and ``--live-port`` (and ``--live-wait``): the Foxglove live view."""
    from nsb_transport.live import LIVE_HOST, LIVE_PORT

    parser.add_argument(
        "--live",
        action="store_true",
        help=f"serve the run to Foxglove over its WebSocket protocol on {LIVE_HOST} "
        "(Open connection > Foxglove WebSocket > ws://127.0.0.1:PORT)",
    )
    parser.add_argument(
        "--live-port", type=_port, default=LIVE_PORT, help=f"TCP port of --live (default {LIVE_PORT})"
    )
    if wait:
        parser.add_argument(
            "--live-wait",
            type=_seconds,
            default=0.0,
            metavar="S",
            help="with --live, wait up to S seconds for a client to subscribe before the run (default 0)",
        )
