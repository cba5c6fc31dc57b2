"""adaptation_node: one vehicle's adaptation stage (paper VI-C), its kind's
(``composition.scenario_adapter``: X-Cell, quadrotor), as a ROS 2 node, at the scenario's
``adaptation.rate_hz`` (500 Hz by default).

Subscribes (raw CDR bytes, ``nsb_ros.wire``) ``/uav{i}/state_compact``, ``/uav{i}/cmd_vel``,
``/uav{i}/cable_force_reading`` (the first reading sets the hover trim, as the embedded
runner's; then it unsubscribes); publishes ``/uav{i}/servo_cmd`` (ActuatorCommand, bytes)
stamped with the state it answers. Lockstep: the node knows the controller schedule itself
(``engine.Schedule`` on the state stamps), so it answers a state at once, or, at a
controller tick, once the v_c of the same stamp is there. Real time: every state is answered at
once with the newest v_c, as an onboard loop clocked by its state estimate.
Parameters: ``scenario`` (path, required), ``mode`` (lockstep | realtime),
``vehicle`` (from 1; 0: from the namespace ``/uav{i}`` or ``/run_<id>/uav{i}``),
``command_timeout_s`` (real time: v_c older than this sim time [s] is stale, 0.1),
``fallback_hold_s`` (stale v_c is held this long [s], then v_c = 0, hover; 1.0): the simulator's
fallback for a silent vehicle, ``realtime.CommandWatchdog``, on the v_c stream; each change is a
fallback event (JSON) on ``/uav{i}/fallback_events``, which the simulator records; ``run_id``
(the run's id, ``nsb_ros.run_id``: its messages carry it, a message of another run stops the
node).

``adaptation_node --compose 1,2,3,4 [--namespace /run_<id>] --ros-args ...`` runs the nodes of
several vehicles in one process (namespaces /uav1 ..., under the run's), on one executor.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from nsb_ros import convert as cv
from nsb_ros import lockstep as ls
from nsb_ros import wire
from nsb_ros.node_main import run_nodes
from nsb_ros.realtime import FALLBACK_TOPIC, CommandWatchdog, event_line, watchdog_events
from nsb_ros.run_id import RunGuard, check_run_id, on_topic, without_run_namespace
from nsb_transport.composition import scenario_adapter
from nsb_transport.engine import Schedule
from nsb_transport.scenario import load_scenario
from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.kind import FusedAdapter

LINK_CHECK_S = 0.05  # wall-time period [s] of the check that the v_c link has matched
END_CHECK_S = 0.5  # wall-time period [s] of the check that the simulator is gone


class AdaptationNode(Node):
    """The adaptation stage of one vehicle between its state and v_c and its actuator commands."""

    def __init__(self, namespace: str | None = None, vehicle: int | None = None, **kwargs) -> None:
        overrides = list(kwargs.pop("parameter_overrides", []))
        if vehicle is not None:
            overrides.append(Parameter("vehicle", Parameter.Type.INTEGER, vehicle))
        super().__init__("adaptation", namespace=namespace or "", parameter_overrides=overrides, **kwargs)
        self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.declare_parameter("scenario", "")
        self.declare_parameter("mode", "lockstep")
        self.declare_parameter("vehicle", 0)
        self.declare_parameter("command_timeout_s", 0.1)
        self.declare_parameter("fallback_hold_s", 1.0)
        self.declare_parameter("run_id", "")
        p = self.get_parameter
        self.run_id = check_run_id(p("run_id").value)
        path = p("scenario").value
        if not path:
            raise ValueError("adaptation_node: parameter scenario (a scenario file) is required")
        self.mode = p("mode").value
        if self.mode not in ls.MODES:
            raise ValueError(f"adaptation_node: parameter mode must be one of {ls.MODES}, got {self.mode!r}")
        self.scenario = load_scenario(path)
        n = len(self.scenario.vehicle_pos_enu)
        i = int(p("vehicle").value)
        if i == 0:
            found = re.fullmatch(r"(?:/run_[0-9a-z]+)?/uav(\d+)", self.get_namespace())
            if not found:
                raise ValueError(
                    "adaptation_node: set parameter vehicle or run in namespace [/run_<id>]/uav<i>, "
                    f"not {self.get_namespace()!r}"
                )
            i = int(found.group(1))
        if not 1 <= i <= n:
            raise ValueError(f"adaptation_node: vehicle must be in 1..{n} for this scenario, got {i}")
        self.vehicle = i
        dt = self.scenario.testbed.physics_step_s
        rates = self.scenario.rates
        self.steps = rates.physics_steps_per_adaptation(dt)
        self.adapt_dt = self.steps * dt
        self.watchdog = CommandWatchdog(
            float(p("command_timeout_s").value), float(p("fallback_hold_s").value), start_s=0.0
        )
        self.adapter: FusedAdapter | None = None
        self.physics_step_s = dt
        self.period_ns = round(self.adapt_dt * cv.NS_PER_S)
        self.schedule = Schedule(1.0 / rates.controller_hz)
        self.v_c = np.zeros(4)
        self.v_c_ns = -1
        self.state: VehicleState | None = None
        self.state_ns = -1
        self.waits_for_v_c = False  # lockstep: the state's period is a controller tick
        self.answered_ns = -1

        self._warm_up()
        qos = ls.graph_qos()
        vt = ls.vehicle_topic
        kind = self.scenario.vehicles[i - 1].kind
        self._state_codec = wire.vehicle_state(kind, self.run_id)
        self._cmd_codec = wire.twist_stamped()
        self._force_codec = wire.cable_force(self.run_id)
        self._actuator_codec = wire.actuator_command(i, kind, self.run_id)
        self.pub_servo = self.create_publisher(cv.ActuatorCommand, vt(i, "servo_cmd"), qos)
        self.pub_fallback = self.create_publisher(String, vt(i, FALLBACK_TOPIC), qos)
        sub = self.create_subscription
        self._cmd_sub = sub(cv.TwistStamped, vt(i, "cmd_vel"), self._on_cmd_vel, qos, raw=True)
        force_topic = vt(i, "cable_force_reading")
        on_force = on_topic(self._on_force, force_topic)
        self._force_sub = sub(cv.CableForce, force_topic, on_force, qos, raw=True)
        self.guard = RunGuard(self, self.run_id, [vt(i, "cmd_vel")]).start()  # v_c: a standard type
        # The state subscription (what the simulator waits for) comes once the v_c link has
        # matched: a v_c sent before would be lost and the lockstep would stall.
        self._state_topic = vt(i, "state_compact")
        self._state_sub = None
        self._link_timer = self.create_timer(
            LINK_CHECK_S, self._subscribe_states, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def _warm_up(self) -> None:
        """Load the trim solver's and the adaptation kernel's compiled code (its kind's) now
        (~0.8 s), not at the first cable-force reading, when a real-time run has already started."""
        still = VehicleState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 0.0)
        adapter = scenario_adapter(self.scenario, self.vehicle - 1, np.zeros(3))
        adapter.update(np.zeros(4), still, self.adapt_dt)

    def _subscribe_states(self) -> None:
        if self._cmd_sub.get_publisher_count() == 0:
            return
        self.destroy_timer(self._link_timer)
        self._state_sub = self.create_subscription(
            cv.VehicleState,
            self._state_topic,
            on_topic(self._on_state, self._state_topic),
            ls.graph_qos(),
            raw=True,
        )

    def _on_force(self, data: bytes) -> None:
        if self.adapter is not None:
            return
        # Only the first reading is used: unsubscribe, each later delivery would cost ~0.1 ms.
        self.destroy_subscription(self._force_sub)
        force = np.array(self._force_codec.unpack(data)[2:5])
        self.adapter = scenario_adapter(self.scenario, self.vehicle - 1, force)
        if self.state is not None:
            self.adapter.reset(self.state)
        self._try_answer()

    def _on_state(self, data: bytes) -> None:
        values = self._state_codec.unpack(data)
        first = self.state is None
        self.state = cv.adaptation_input(values)
        self.state_ns = wire.stamp_of(values)
        if first and self.adapter is not None:
            self.adapter.reset(self.state)
        if self.mode == "realtime":
            self._on_state_realtime()
            return
        # The period's start as the testbed computes it (steps * physics step), for the schedule.
        period = round(self.state_ns / self.period_ns)
        self.waits_for_v_c = self.schedule.due((period * self.steps) * self.physics_step_s)
        self._try_answer()

    def _on_cmd_vel(self, data: bytes) -> None:
        values = self._cmd_codec.unpack(data)
        self.v_c = cv.cmd_vel_array(values)
        self.v_c_ns = wire.stamp_of(values)
        self.watchdog.fresh(self.v_c_ns / cv.NS_PER_S)
        if self.mode == "lockstep":
            self._try_answer()

    @property
    def finished(self) -> bool:
        """The run is over: states came and their publisher (the simulator) is gone."""
        return (
            self._state_sub is not None
            and self.state is not None
            and self._state_sub.get_publisher_count() == 0
        )

    def _try_answer(self) -> None:
        """Lockstep: answer the newest state once the adapter exists and, at a controller tick,
        the v_c of its stamp is here."""
        ns = self.state_ns
        if self.adapter is None or ns <= self.answered_ns or (self.waits_for_v_c and self.v_c_ns != ns):
            return
        self._publish(ns)

    def _on_state_realtime(self) -> None:
        """Real time: every state the simulator sends (one per period) is answered at once with the
        newest v_c, with the fallback for a stale v_c stream."""
        if self.adapter is None or self.state_ns <= self.answered_ns:
            return
        t_s, previous = self.state_ns / cv.NS_PER_S, self.watchdog.mode
        change = self.watchdog.update(t_s)
        if change is not None:
            node = without_run_namespace(self.get_fully_qualified_name())  # the run's is the summary's
            for event in watchdog_events(
                previous, change, t_s=t_s, vehicle=self.vehicle, node=node,
                lost="/controller", stream="v_c commands", kind="v_c", silent_s=t_s - self.watchdog.last_s,
                hold_s=self.watchdog.hold_s, held_v_c=self.v_c,
            ):  # fmt: skip
                self.get_logger().warning(event_line(event))
                self.pub_fallback.publish(String(data=json.dumps(event)))
        self.v_c = self.watchdog.v_c(self.v_c)
        self._publish(self.state_ns)

    def _publish(self, ns: int) -> None:
        cmd = self.adapter.update(self.v_c, self.state, self.adapt_dt)
        self.answered_ns = ns
        self.pub_servo.publish(cv.actuator_bytes(self._actuator_codec, ns, cmd.tolist()))


def main(args: list[str] | None = None) -> int:
    """Console script ``adaptation_node`` (``--compose 1,2,...`` for several in one process)."""
    argv = sys.argv if args is None else args
    parser = argparse.ArgumentParser(prog="adaptation_node")
    parser.add_argument("--compose", help="vehicles (from 1) to run in this process, e.g. 1,2,3,4")
    parser.add_argument("--namespace", default="", help="the run's namespace, e.g. /run_<id> (default: root)")
    options = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])

    def make_nodes() -> list:
        if options.compose:
            return [
                AdaptationNode(f"{options.namespace}/uav{int(v)}", int(v)) for v in options.compose.split(",")
            ]
        return [AdaptationNode()]

    def spin(executor: object, nodes: list) -> int:
        check_s = 0.0
        while rclpy.ok():
            executor.spin_once(timeout_sec=END_CHECK_S)
            if time.monotonic() >= check_s:  # a graph query, not on every message
                if all(n.finished for n in nodes):
                    break
                check_s = time.monotonic() + END_CHECK_S
        return 0

    return run_nodes("adaptation_node", argv, make_nodes, spin)


if __name__ == "__main__":
    sys.exit(main())
