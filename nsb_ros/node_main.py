"""The common ``main`` of the graph's node processes: init rclpy, build the node(s) (a bad
parameter or scenario exits 2 with one line), spin them on a ``WaitSetExecutor`` until done, and
always shut down cleanly."""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.node import Node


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

    rclpy.init(args=args)
    try:
        nodes = list(make_nodes())
    except ValueError as exc:
        print(error_message(program, exc), file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = WaitSetExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        return spin(executor, nodes)
    except KeyboardInterrupt:
        return interrupted_status
    finally:
        # The run is over: a Ctrl-C now (the launcher stopping a node that is ending by itself)
        # must not kill the teardown with an uncaught KeyboardInterrupt (exit status -2).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
