"""controller_node: the null-space-based formation controller (Sections III-V) as a ROS 2 node.

Subscribes every vehicle's ``state_telemetry`` (its VehicleState at the controller's periods),
``cable_force_reading`` (raw CDR bytes,
``nsb_ros.wire``) and ``lidar/points``, /payload/state (raw) and /lockstep/tick; publishes
``/uav{i}/cmd_vel`` (v_c, TwistStamped, as bytes) and /controller/status at the scenario's
``controller.rate_hz`` (60 Hz by default): on every
tick, which the simulator publishes at the controller's periods after their sensor messages.
Parameters: ``scenario`` (path, required), ``mode`` (lockstep: a tick is answered once its
inputs of the same stamp are all here; realtime: at once, on the newest inputs, as a controller
triggered by its sensor frames); ``run_id`` (the run's id, ``nsb_ros.run_id``: its messages carry
it, a message of another run stops the node).
"""

from __future__ import annotations

import sys

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from nsb_ros import convert as cv
from nsb_ros import lockstep as ls
from nsb_ros import wire
from nsb_ros.node_main import run_nodes
from nsb_ros.run_id import RunGuard, check_message, check_run_id, on_topic
from nsb_transport.composition import scenario_controller
from nsb_transport.scenario import load_scenario

KEEP = 64  # messages kept per topic and vehicle while waiting for a lockstep period


def _keep(buffer: dict, ns: int, value: object) -> None:
    buffer[ns] = value
    if len(buffer) > KEEP:
        del buffer[min(buffer)]


class ControllerNode(Node):
    """NsbController of the scenario on the graph's messages."""

    def __init__(self, **kwargs) -> None:
        super().__init__("controller", **kwargs)
        self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.declare_parameter("scenario", "")
        self.declare_parameter("mode", "lockstep")
        self.run_id = check_run_id(self.declare_parameter("run_id", "").value)
        path = self.get_parameter("scenario").value
        if not path:
            raise ValueError("controller_node: parameter scenario (a scenario file) is required")
        self.mode = self.get_parameter("mode").value
        if self.mode not in ls.MODES:
            raise ValueError(f"controller_node: parameter mode must be one of {ls.MODES}, got {self.mode!r}")
        sc = load_scenario(path)
        self.n = n = len(sc.vehicle_pos_enu)
        self.controller = scenario_controller(sc)
        self.physics_step_s = sc.testbed.physics_step_s
        self.steps = sc.rates.physics_steps_per_adaptation(self.physics_step_s)
        self.states = [dict() for _ in range(n)]
        self.forces = [dict() for _ in range(n)]
        self.clouds = [dict() for _ in range(n)]
        self.payload: dict = {}
        self.pending: list[cv.LockstepTick] = []
        state_unpack = [wire.vehicle_state(v.kind, self.run_id).unpack for v in sc.vehicles]
        self._force_unpack = wire.cable_force(self.run_id).unpack
        self._payload_unpack = wire.payload_odometry().unpack
        self.scan_consumed_ns = -1
        self.last_run_ns = -1
        self.finished = False
        self.updates = 0

        qos = ls.graph_qos()
        vt = ls.vehicle_topic
        self.pub_cmd = [
            self.create_publisher(cv.TwistStamped, vt(i, "cmd_vel"), qos) for i in range(1, n + 1)
        ]
        self.pub_status = self.create_publisher(cv.ControllerStatus, ls.STATUS_TOPIC, qos)
        sub = self.create_subscription
        for i in range(n):
            state_topic, force_topic = vt(i + 1, "state_telemetry"), vt(i + 1, "cable_force_reading")
            sub(
                cv.VehicleState,
                state_topic,
                on_topic(self._store(self.states[i], state_unpack[i]), state_topic),
                qos,
                raw=True,
            )
            sub(
                cv.CableForce,
                force_topic,
                on_topic(self._store(self.forces[i], self._force_unpack), force_topic),
                qos,
                raw=True,
            )
            sub(cv.PointCloud2, vt(i + 1, "lidar/points"), self._on_cloud(i), qos)
        sub(
            cv.Odometry,
            ls.PAYLOAD_TOPIC,
            self._store(self.payload, self._payload_unpack),
            qos,
            raw=True,
        )
        sub(cv.LockstepTick, ls.TICK_TOPIC, self._on_tick, qos)
        # The standard types it takes carry no run id: their publishers are checked instead.
        standard = [ls.PAYLOAD_TOPIC, *(vt(i, "lidar/points") for i in range(1, n + 1))]
        self.guard = RunGuard(self, self.run_id, standard).start()

    def _store(self, buffer: dict, unpack):
        """Callback keeping unpacked values by stamp; an arrival may complete a pending tick."""

        def callback(data: bytes) -> None:
            values = unpack(data)
            _keep(buffer, wire.stamp_of(values), values)
            self._try_run()

        return callback

    def _on_cloud(self, index: int):
        def callback(m: cv.PointCloud2) -> None:
            _keep(self.clouds[index], cv.time_ns(m.header.stamp), cv.cloud_scan(m))
            self._try_run()

        return callback

    def _on_tick(self, m: cv.LockstepTick) -> None:
        check_message(m, self.run_id, ls.TICK_TOPIC)
        if m.final:
            self.finished = True
        elif self.mode == "realtime":
            self._run_newest(m)
        elif m.controller_due:
            self.pending.append(m)
            self._try_run()

    def _try_run(self) -> None:
        """Lockstep: run the oldest pending controller tick once all of its inputs are here."""
        while self.pending:
            m = self.pending[0]
            ns = cv.time_ns(m.header.stamp)
            scan_ns = (
                cv.time_ns(m.scan_stamp)
                if m.has_scans and cv.time_ns(m.scan_stamp) > self.scan_consumed_ns
                else None
            )
            ready = (
                all(ns in b for b in self.states)
                and all(ns in b for b in self.forces)
                and ns in self.payload
                and (scan_ns is None or all(scan_ns in c for c in self.clouds))
            )
            if not ready:
                return
            self.pending.pop(0)
            t_s = (m.tick * self.steps) * self.physics_step_s  # the testbed's time arithmetic
            self._update(ns, t_s, ns, ns, scan_ns)

    def _run_newest(self, m: cv.LockstepTick) -> None:
        """Real time: the controller at the tick's time on the newest input of each kind."""
        if not (all(self.states) and all(self.forces) and self.payload):
            return
        ns = cv.time_ns(m.header.stamp)
        if ns <= self.last_run_ns:
            return
        common = set.intersection(*(set(c) for c in self.clouds)) if all(self.clouds) else set()
        newest = max(common) if common else None
        scan_ns = newest if newest is not None and newest > self.scan_consumed_ns else None
        t_s = (m.tick * self.steps) * self.physics_step_s
        self._update(ns, t_s, None, max(self.payload), scan_ns)

    def _update(
        self, ns: int, t_s: float, state_ns: int | None, payload_ns: int, scan_ns: int | None
    ) -> None:
        states = [b[state_ns] if state_ns is not None else b[max(b)] for b in self.states]
        forces = [b[state_ns] if state_ns is not None else b[max(b)] for b in self.forces]
        pos = np.array([s[cv.S_POS : cv.S_POS + 3] for s in states])
        vel = np.array([s[cv.S_VEL : cv.S_VEL + 3] for s in states])
        yaw = np.array([s[cv.S_YAW] for s in states])
        payload_pos, payload_vel = cv.payload_position_velocity(self.payload[payload_ns])
        norms = np.array([f[5] for f in forces])  # CableForce values: stamp, force xyz, norm, ...
        scans = None
        if scan_ns is not None:
            scans = [c[scan_ns] for c in self.clouds]
            self.scan_consumed_ns = scan_ns
        v_c, status = self.controller.update(t_s, pos, vel, yaw, payload_pos, payload_vel, norms, scans)
        self.last_run_ns = ns
        self.updates += 1
        for i in range(self.n):
            self.pub_cmd[i].publish(cv.cmd_vel_bytes(ns, v_c[i].tolist()))
        self.pub_status.publish(cv.status_msg(ns, status, self.run_id))


def main(args: list[str] | None = None) -> int:
    """Console script ``controller_node`` (``--ros-args -p scenario:=FILE ...``)."""

    def spin(executor: object, nodes: list) -> int:
        while rclpy.ok() and not nodes[0].finished:
            executor.spin_once(timeout_sec=0.5)
        return 0

    return run_nodes("controller_node", args, lambda: [ControllerNode()], spin)


if __name__ == "__main__":
    sys.exit(main())
