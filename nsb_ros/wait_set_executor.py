"""A lean single-threaded executor for the graph's node processes.

Each message that crosses two processes costs the receiver ~140 us of CPU under the
EventsExecutor and ~85 us with a bare rcl wait set (measured here, ping-pong of a ServoCommand
between two processes, Fast DDS, 2 cores); in lockstep the simulator and the adaptation nodes
wait for each other every 2 ms period, so that difference is on the critical path. This
executor waits on one rcl wait set over every subscription, timer and service of its nodes (the
services: the nodes' parameter services, so ``set_parameters`` requests work at run time) and
runs their callbacks in the waiting thread, nothing else: no clients, guard conditions, waitables
or coroutine callbacks. An rcl wait costs ~1 us more per service (~7 per node) on top of ~35 us,
so the services are in at most one wait every ``SERVICE_PERIOD_S``: a request is answered within
that time, and the waits between cost what they did without services.

It uses rclpy's binding layer (``rclpy.impl.implementation_singleton``), as rclpy's own
executors do; the nodes are ordinary ``rclpy.node.Node``s that run under any executor.
"""

from __future__ import annotations

import math
import time

import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

SERVICE_PERIOD_S = 0.1  # wall time [s] between the waits that include the services


class WaitSetExecutor:
    """``add_node``, ``spin_once(timeout_sec)``, ``shutdown`` like an rclpy executor; ``spin_once``
    raises KeyboardInterrupt once the context is shut down (Ctrl-C under rclpy's signal handler)."""

    def __init__(self, *, context: Context | None = None) -> None:
        self._context = context or rclpy.get_default_context()
        self._nodes: list[Node] = []
        self._entities: tuple = ()
        self._wait_set = None
        self._services_due_s = 0.0  # time.monotonic() from which the next wait has the services

    def add_node(self, node: Node) -> bool:
        """Serve ``node``'s subscriptions, timers and services (also those it creates later)."""
        if node in self._nodes:
            return False
        self._nodes.append(node)
        return True

    def remove_node(self, node: Node) -> None:
        """Stop serving ``node``."""
        if node in self._nodes:
            self._nodes.remove(node)

    def _refresh(self) -> tuple[list, list, list]:
        subs = [s for n in self._nodes for s in n.subscriptions]
        timers = [t for n in self._nodes for t in n.timers]
        services = [s for n in self._nodes for s in n.services]
        entities = tuple(id(e) for e in subs + timers + services)
        if entities != self._entities:
            self._entities = entities
            self._wait_set = _rclpy.WaitSet(
                len(subs), 0, len(timers), 0, len(services), 0, self._context.handle
            )
            self._subs, self._timers, self._services = subs, timers, services
        return self._subs, self._timers, self._services

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` [s] (None: forever) for messages, due timers or service
        requests, then take every message waiting on a ready subscription, run every ready timer
        and answer one request of every ready service."""
        if not self._context.ok():
            raise KeyboardInterrupt
        subs, timers, services = self._refresh()
        wait_set = self._wait_set
        wait_set.clear_entities()
        for sub in subs:
            wait_set.add_subscription(sub.handle)
        for timer in timers:
            wait_set.add_timer(timer.handle)
        timeout_s = math.inf if timeout_sec is None else max(timeout_sec, 0.0)
        now = time.monotonic()
        if services and (now >= self._services_due_s or not (subs or timers)):  # never empty
            self._services_due_s = now + SERVICE_PERIOD_S
            for service in services:
                wait_set.add_service(service.handle)
        else:
            services = []
            timeout_s = min(timeout_s, self._services_due_s - now)  # to the next wait with them
        wait_set.wait(-1 if math.isinf(timeout_s) else int(timeout_s * 1e9))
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
        if services:
            for handle in wait_set.get_ready_entities("service"):
                self._answer(next(s for s in services if s.handle.pointer == handle))

    @staticmethod
    def _answer(service) -> None:
        """Take one request of ``service`` and send the callback's response."""
        try:
            with service.handle:
                request, header = service.handle.service_take_request(service.srv_type.Request)
            if header is None:
                return
            service.send_response(service.callback(request, service.srv_type.Response()), header)
        except InvalidHandle:  # destroyed by an earlier callback of this round
            return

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
