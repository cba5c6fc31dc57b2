"""The common ``main`` of the graph's node processes: init rclpy, build the node(s) (a bad
parameter or scenario exits 2 with one line), spin them on a ``WaitSetExecutor`` until done, and
always shut down cleanly; traffic of another run (``run_id.ForeignRunError``) ends them with one
line and exit status ``run_id.EXIT_FOREIGN_RUN``.

A node started by ``nsb-transport launch`` (``LAUNCHER_PID_ENV`` set) does not outlive its
launcher, also when that is killed with -9: the kernel signals it when the launcher dies
(``PR_SET_PDEATHSIG``), and it sends itself one SIGINT (it ends as on Ctrl-C, summary written and
bag closed); a watch thread kills it ``ORPHAN_GRACE_S`` later if it is still there (a node stuck
in its teardown). Not SIGINT itself as the death signal: every thread started after the prctl
inherits the setting and the kernel signals the process once per such thread, and a second
Ctrl-C in the middle of writing the summary loses it (seen: the sim node's DDS threads).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.node import Node

from nsb_ros.run_id import EXIT_FOREIGN_RUN, ForeignRunError

LAUNCHER_PID_ENV = "NSB_TRANSPORT_LAUNCHER_PID"
ORPHAN_GRACE_S = 15.0  # launcher gone -> SIGKILL of a node still running [s]
LAUNCHER_DEATH_SIGNAL = signal.SIGUSR2  # used by neither rclpy nor Fast DDS
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_WATCH_PERIOD_S = 0.5


def watch_launcher() -> None:
    """End this process with its launcher (see the module docstring); nothing without
    ``LAUNCHER_PID_ENV`` (a node started by hand)."""
    value = os.environ.get(LAUNCHER_PID_ENV)
    if not value:
        return
    launcher = int(value)

    def launcher_died(signum: int, frame: object) -> None:
        signal.signal(LAUNCHER_DEATH_SIGNAL, signal.SIG_IGN)  # once, however many arrive
        os.kill(os.getpid(), signal.SIGINT)

    signal.signal(LAUNCHER_DEATH_SIGNAL, launcher_died)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(LAUNCHER_DEATH_SIGNAL), 0, 0, 0)
    if os.getppid() != launcher:  # it died before the prctl took effect
        os.kill(os.getpid(), LAUNCHER_DEATH_SIGNAL)

    def watch() -> None:
        while os.getppid() == launcher:
            time.sleep(_WATCH_PERIOD_S)
        if not sys.platform.startswith("linux"):
            os.kill(os.getpid(), LAUNCHER_DEATH_SIGNAL)
        time.sleep(ORPHAN_GRACE_S)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="launcher-watch", daemon=True).start()


def error_message(program: str, exc: BaseException) -> str:
    """``exc``'s message with ``program: `` once at the start of every line: the nodes' own
    errors name their node already (they are raised in-process too), the loader's do not."""
    prefix = f"{program}: "
    lines = str(exc).splitlines() or [type(exc).__name__]
    return "\n".join(line if line.startswith(prefix) else prefix + line for line in lines)


def run_nodes(
    program: str,
    args: list[str] | None,
    make_nodes: Callable[[], Sequence[Node]],
    spin: Callable[[object, Sequence[Node]], int],
    interrupted_status: int = 0,
) -> int:
    """Run the nodes ``make_nodes()`` builds with ``spin(executor, nodes) -> exit status``;
    Ctrl-C returns ``interrupted_status``."""
    from nsb_ros.wait_set_executor import WaitSetExecutor

    watch_launcher()
    rclpy.init(args=args)
    try:
        nodes = list(make_nodes())
    except ValueError as exc:
        print(error_message(program, exc), file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except KeyboardInterrupt:  # stopped while setting up: nothing ran
        rclpy.try_shutdown()
        return interrupted_status
    except ForeignRunError as exc:  # another run's publisher seen while setting up
        print(error_message(program, exc), file=sys.stderr)
        rclpy.try_shutdown()
        return EXIT_FOREIGN_RUN
    executor = WaitSetExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        return spin(executor, nodes)
    except KeyboardInterrupt:
        return interrupted_status
    except ForeignRunError as exc:  # another run's traffic on this domain (``nsb_ros.run_id``)
        print(error_message(program, exc), file=sys.stderr)
        return EXIT_FOREIGN_RUN
    finally:
        # The run is over: a Ctrl-C now (the launcher stopping a node that is ending by itself)
        # must not kill the teardown with an uncaught KeyboardInterrupt (exit status -2).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
