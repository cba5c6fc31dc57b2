"""Run ids: what keeps two runs of the node graph apart when they share a ROS domain.

Every run has an id (``new_run_id``, 8 hex digits, made by the launcher and given to each node as parameter
``run_id``; "" for nodes started by hand without one). It reaches other nodes two ways:

- the project's messages carry it (``run_id`` of VehicleState, ActuatorCommand, CableForce,
  ControllerStatus, LockstepTick): ``wire.Codec`` and ``check_message`` compare it on every
  message they take;
- the standard messages (TwistStamped, Odometry, PointCloud2, String ...) have no field for it
  (their header's frame_id is the frame): the run's nodes live in the namespace ``/run_<id>``
  (``run_namespace``; topic names are absolute, so the topics and the bags stay the same), and
  ``RunGuard`` checks, on a steady-clock timer and at once, the publishers of every standard
  topic a node takes (``get_publishers_info_by_topic``): one in another run's namespace is a
  foreign run.

Either way ``ForeignRunError`` names the foreign run and the topic; the node stops with it: one
line (``foreign_run_line`` finds it), exit status ``EXIT_FOREIGN_RUN`` (the simulator: 1, and the
line in summary.json's ``error``, the run and topic in its ``foreign_run``). The launcher stops
the run when any node stops so and exits 1.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable

from nsb_transport.runner import new_run_id

__all__ = ["ForeignRunError", "RunGuard", "check_message", "check_run_id", "new_run_id", "on_topic"]
RUN_ID_PATTERN = re.compile(r"[0-9a-z]{1,32}")
RUN_NAMESPACE_PREFIX = "/run_"
EXIT_FOREIGN_RUN = 4  # a node's exit status when another run's traffic stopped it (not the CLI's)
_FOREIGN_LINE = re.compile(r".*foreign run '([0-9a-z]*)' on (\S+):.*")
GUARD_PERIOD_S = 0.5  # wall time [s] between two checks of the standard topics' publishers
_RUN_NAMESPACE = re.compile(r"/run_([0-9a-z]+)(?:/.*)?")


class ForeignRunError(RuntimeError):
    """A message (or a publisher) of another run: ``run_id`` is its run id, ``expected`` this
    run's, ``topic`` where it was seen (None while unknown: ``on``)."""

    def __init__(self, run_id: str, expected: str, topic: str | None = None, what: str = "a message") -> None:
        self.run_id, self.expected, self.topic, self.what = run_id, expected, topic, what
        where = f" on {topic}" if topic else ""
        super().__init__(f"foreign run {run_id!r}{where}: {what} of another run (this run is {expected!r})")

    def on(self, topic: str) -> ForeignRunError:
        """The same error, seen on ``topic``."""
        return ForeignRunError(self.run_id, self.expected, topic, self.what)


def check_run_id(run_id: str) -> str:
    """``run_id`` if it is "" or matches ``RUN_ID_PATTERN``; ValueError otherwise."""
    if run_id and not RUN_ID_PATTERN.fullmatch(run_id):
        raise ValueError(f"run_id must be 1-32 lower-case letters and digits (or empty), got {run_id!r}")
    return run_id


def run_namespace(run_id: str) -> str:
    """The namespace of a run's nodes: ``/run_<id>``, "" (the root) for the run id ""."""
    return f"{RUN_NAMESPACE_PREFIX}{check_run_id(run_id)}" if run_id else ""


def without_run_namespace(name: str) -> str:
    """A node's full name without its run's namespace (``/run_ab12/uav1/adaptation`` ->
    ``/uav1/adaptation``)."""
    found = _RUN_NAMESPACE.fullmatch(name)
    return name[len(RUN_NAMESPACE_PREFIX) + len(found.group(1)) :] if found else name


def run_of_namespace(namespace: str) -> str | None:
    """The run id of a node namespace (``/run_<id>`` or below it); None for any other namespace
    (the root, ``/uav1``: nodes started by hand, a user's tools)."""
    found = _RUN_NAMESPACE.fullmatch(namespace)
    return found.group(1) if found else None


def foreign_run_line(text: str) -> tuple[str, str, str] | None:
    """(line, foreign run id, topic) of the last ``ForeignRunError`` line of a node's output
    ``text``, None if it has none."""
    for line in reversed(text.splitlines()):
        found = _FOREIGN_LINE.fullmatch(line)
        if found:
            return line, found.group(1), found.group(2)
    return None


def check_message(message: object, expected: str, topic: str) -> None:
    """ForeignRunError if the rclpy message ``message`` (a project type) is of another run."""
    if message.run_id != expected:
        raise ForeignRunError(message.run_id, expected, topic)


def on_topic(callback: Callable[[bytes], None], topic: str) -> Callable[[bytes], None]:
    """``callback`` whose ForeignRunError (raised by a ``wire.Codec``) names ``topic``."""

    def guarded(data: bytes) -> None:
        try:
            callback(data)
        except ForeignRunError as exc:
            raise exc.on(topic) from None

    return guarded


class RunGuard:
    """Checks that no node of another run publishes on the standard topics ``topics`` a node
    takes: ``check()`` raises ForeignRunError for the first publisher in another run's namespace
    (nodes outside every run namespace, a user's tools, are left alone). ``node``: an rclpy Node;
    ``run_id``: its run's. ``start()`` checks at once and then every ``GUARD_PERIOD_S`` on a
    steady-clock timer of the node (the error comes out of the executor's spin)."""

    def __init__(self, node: object, run_id: str, topics: Iterable[str]) -> None:
        self.node = node
        self.run_id = run_id
        self.topics = list(topics)
        self.timer = None

    def check(self) -> None:
        """ForeignRunError naming the run and topic of a foreign publisher, if there is one."""
        for topic in self.topics:
            for info in self.node.get_publishers_info_by_topic(topic):
                run = run_of_namespace(info.node_namespace)
                if run is not None and run != self.run_id:
                    node = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                    raise ForeignRunError(run, self.run_id, topic, what=f"publisher {node}")

    def start(self) -> RunGuard:
        """Check now and every ``GUARD_PERIOD_S`` from now on."""
        from rclpy.clock import Clock, ClockType

        self.check()
        self.timer = self.node.create_timer(
            GUARD_PERIOD_S, self.check, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        return self
