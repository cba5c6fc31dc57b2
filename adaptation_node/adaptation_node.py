"""adaptation_node: one vehicle's X-Cell adaptation stage (paper VI-C) as a ROS 2 node, 500 Hz.

Subscribes ``/uav{i}/state_compact``, ``/uav{i}/cmd_vel``, ``/uav{i}/cable_force_reading`` (the
first reading sets the hover trim, as the embedded runner's) and /lockstep/tick; publishes
``/uav{i}/servo_cmd`` stamped with the state it answers (lockstep: once the period's inputs are
all there; real time: on every state, as an onboard loop clocked by its state estimate).
Parameters: ``scenario`` (path, required), ``mode`` (lockstep | realtime),
``vehicle`` (from 1; 0: from the namespace
``/uav{i}``), ``command_timeout_s`` (real time: v_c older than this sim time [s] is stale, 0.1),
``fallback_hold_s`` (stale v_c is held this long [s], then v_c = 0, hover; 1.0).

``adaptation_node --compose 1,2,3,4 --ros-args ...`` runs the nodes of several vehicles in one
process (namespaces /uav1 ...), on one executor.
"""

from __future__ import annotations

import argparse
import re
import sys

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from nsb_ros import convert as cv
from nsb_ros import lockstep as ls
from nsb_ros.realtime import CommandWatchdog
from nsb_transport import frames
from nsb_transport.bag.writer import MODE_ROTOR_SPEED
from nsb_transport.control.xcell_adaptation import XCellAdaptation
from nsb_transport.scenario import load_scenario
from nsb_transport.sim.closed_loop import LoopRates
from nsb_transport.vehicles.trim import hover_trim


class AdaptationNode(Node):
    """XCellAdaptation of one vehicle between its state and v_c and its servo commands."""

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
        p = self.get_parameter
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
            found = re.fullmatch(r"/uav(\d+)", self.get_namespace())
            if not found:
                raise ValueError(
                    "adaptation_node: set parameter vehicle or run in namespace /uav<i>, "
                    f"not {self.get_namespace()!r}"
                )
            i = int(found.group(1))
        if not 1 <= i <= n:
            raise ValueError(f"adaptation_node: vehicle must be in 1..{n} for this scenario, got {i}")
        self.vehicle = i
        dt = self.scenario.testbed.physics_step_s
        self.adapt_dt = LoopRates().physics_steps_per_adaptation(dt) * dt
        self.watchdog = CommandWatchdog(
            float(p("command_timeout_s").value), float(p("fallback_hold_s").value), start_s=0.0
        )
        self.adapter: XCellAdaptation | None = None
        self.v_c = np.zeros(4)
        self.v_c_ns = -1
        self.state_msg: cv.HelicopterState | None = None
        self.state_ns = -1
        self.pending: cv.LockstepTick | None = None
        self.answered_ns = -1
        self.fallback = "ok"
        self.finished = False

        qos = ls.graph_qos()
        vt = ls.vehicle_topic
        self.pub_servo = self.create_publisher(cv.ServoCommand, vt(i, "servo_cmd"), qos)
        self.create_subscription(cv.HelicopterState, vt(i, "state_compact"), self._on_state, qos)
        self.create_subscription(cv.TwistStamped, vt(i, "cmd_vel"), self._on_cmd_vel, qos)
        self.create_subscription(cv.CableForce, vt(i, "cable_force_reading"), self._on_force, qos)
        self.create_subscription(cv.LockstepTick, ls.TICK_TOPIC, self._on_tick, qos)

    def _on_force(self, m: cv.CableForce) -> None:
        if self.adapter is not None:
            return
        sc = self.scenario
        force = np.array([m.force_n.x, m.force_n.y, m.force_n.z])
        trim = hover_trim(
            sc.heli,
            load_force_ned=frames.enu_to_ned(force),
            yaw_ned_rad=frames.yaw_enu_to_ned(float(sc.vehicle_yaw_enu_rad[self.vehicle - 1])),
        )
        self.adapter = XCellAdaptation(sc.adaptation, trim=trim, heli=sc.heli)
        if self.state_msg is not None:
            self.adapter.reset(cv.vehicle_state(self.state_msg))
        self._try_answer()

    def _on_state(self, m: cv.HelicopterState) -> None:
        first = self.state_msg is None
        self.state_msg = m
        self.state_ns = cv.time_ns(m.header.stamp)
        if first and self.adapter is not None:
            self.adapter.reset(cv.vehicle_state(m))
        if self.mode == "realtime":
            self._on_state_realtime()
        else:
            self._try_answer()

    def _on_cmd_vel(self, m: cv.TwistStamped) -> None:
        self.v_c = cv.cmd_vel_array(m)
        self.v_c_ns = cv.time_ns(m.header.stamp)
        self.watchdog.fresh(self.v_c_ns / cv.NS_PER_S)
        self._try_answer()

    def _on_tick(self, m: cv.LockstepTick) -> None:
        if m.final:
            self.finished = True
            return
        if self.mode == "lockstep":
            self.pending = m
            self._try_answer()

    def _try_answer(self) -> None:
        """Lockstep: answer the pending period once its state (and v_c when due) is here."""
        m = self.pending
        if m is None or self.adapter is None:
            return
        ns = cv.time_ns(m.header.stamp)
        if self.state_ns != ns or (m.controller_due and self.v_c_ns != ns) or ns <= self.answered_ns:
            return
        self.pending = None
        self._publish(ns)

    def _on_state_realtime(self) -> None:
        """Real time: every state the simulator sends (500 Hz) is answered at once with the
        newest v_c, with the fallback for a stale v_c stream."""
        if self.adapter is None or self.state_msg is None or self.state_ns <= self.answered_ns:
            return
        state = self.watchdog.state(self.state_ns / cv.NS_PER_S)
        if state != self.fallback:
            self.fallback = state
            self.get_logger().warning(
                {"ok": "v_c stream back", "hold": "v_c stream stale: holding the last v_c",
                 "safe": "v_c stream lost: hovering"}[state]
            )  # fmt: skip
        if state == "safe":
            self.v_c = np.zeros(4)
        self._publish(self.state_ns)

    def _publish(self, ns: int) -> None:
        cmd = self.adapter.update(self.v_c, cv.vehicle_state(self.state_msg), self.adapt_dt)
        self.answered_ns = ns
        self.pub_servo.publish(cv.servo_msg(ns, self.vehicle, cmd, MODE_ROTOR_SPEED))


def main(args: list[str] | None = None) -> int:
    """Console script ``adaptation_node`` (``--compose 1,2,...`` for several in one process)."""
    from rclpy.experimental import EventsExecutor

    argv = sys.argv if args is None else args
    parser = argparse.ArgumentParser(prog="adaptation_node")
    parser.add_argument("--compose", help="vehicles (from 1) to run in this process, e.g. 1,2,3,4")
    options = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    try:
        if options.compose:
            nodes = [AdaptationNode(f"/uav{int(v)}", int(v)) for v in options.compose.split(",")]
        else:
            nodes = [AdaptationNode()]
    except ValueError as exc:
        print(f"adaptation_node: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = EventsExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok() and not all(n.finished for n in nodes):
            executor.spin_once(timeout_sec=0.5)
    except KeyboardInterrupt:
        pass
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
