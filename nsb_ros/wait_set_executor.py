"""A lean single-threaded executor for the graph's node processes.

Each message that crosses two processes costs the receiver ~140 us of CPU under the
EventsExecutor and ~85 us with a bare rcl wait set (measured here, ping-pong of a ServoCommand
between two processes, Fast DDS, 2 cores); in lockstep the simulator and the adaptation nodes
wait for each other every 2 ms period, so that difference is on the critical path. This
executor waits on one rcl wait set over every subscription and timer of its nodes and runs their
callbacks in the waiting thread, nothing else: no services (a node's parameter services are not
served, its parameters still come from ``--ros-args``), no guard conditions, no futures.

It uses rclpy's binding layer (``rclpy.impl.implementation_singleton``), as rclpy's own
executors do; the nodes are ordinary ``rclpy.node.Node``s that run under any executor.
"""

from __future__ import annotations

import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node


class WaitSetExecutor:
    """``add_node``, ``spin_once(timeout_sec)``, ``shutdown`` like an rclpy executor; ``spin_once``
    raises KeyboardInterrupt once the context is shut down (Ctrl-C under rclpy's signal handler)."""

    def __init__(self, *, context: Context | None = None) -> None:
        self._context = context or rclpy.get_default_context()
        self._nodes: list[Node] = []
        self._entities: tuple = ()
        self._wait_set = None

    def add_node(self, node: Node) -> bool:
        """Serve ``node``'s subscriptions and timers (also those it creates later)."""
        if node in self._nodes:
            return False
        self._nodes.append(node)
        return True

    def _refresh(self) -> tuple[list, list]:
        subs = [s for n in self._nodes for s in n.subscriptions]
        timers = [t for n in self._nodes for t in n.timers]
        entities = tuple(id(e) for e in subs + timers)
        if entities != self._entities:
            self._entities = entities
            self._wait_set = _rclpy.WaitSet(len(subs), 0, len(timers), 0, 0, 0, self._context.handle)
            self._subs, self._timers = subs, timers
        return self._subs, self._timers

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` [s] (None: forever) for messages or due timers, then take
        every message waiting on a ready subscription and run every ready timer."""
        if not self._context.ok():
            raise KeyboardInterrupt
        subs, timers = self._refresh()
        wait_set = self._wait_set
        wait_set.clear_entities()
        for sub in subs:
            wait_set.add_subscription(sub.handle)
        for timer in timers:
            wait_set.add_timer(timer.handle)
        wait_set.wait(-1 if timeout_sec is None else int(max(timeout_sec, 0.0) * 1e9))
        if not self._context.ok():
            raise KeyboardInterrupt
        for index, sub in enumerate(subs):
            if wait_set.is_ready("subscription", index):
                self._take_all(sub)
        for index, timer in enumerate(timers):
            if wait_set.is_ready("timer", index):
                try:
                    with timer.handle:
                        if not timer.handle.is_timer_ready():
                            continue
                        timer.handle.call_timer()
                except InvalidHandle:  # destroyed by an earlier callback of this round
                    continue
                timer.callback()

    @staticmethod
    def _take_all(sub) -> None:
        """Run the callback on every message waiting; stop if a callback destroyed ``sub``."""
        try:
            while True:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    return
                sub.callback(taken[0])
        except InvalidHandle:
            return

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Forget the nodes (they are destroyed by their owner)."""
        self._nodes.clear()
        self._entities = ()
        self._wait_set = None
        return True
