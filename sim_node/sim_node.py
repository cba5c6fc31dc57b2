"""sim_node: the physics testbed of a scenario as a ROS 2 node (``nsb_ros.lockstep`` protocol).

Publishes per vehicle ``/uav{i}/state_compact`` (every adaptation period), ``state_telemetry`` (the
same at the controller's periods, for the controller), ``cable_force_reading``
(at controller ticks and at the scenario's ``record.states_hz``), ``lidar/points`` (every
scan), ``state`` and ``cable_force`` (``record.viewer_hz``), and /payload/state (with the
readings), /markers (``record.markers_hz``), /clock (``clock_hz``), /lockstep/tick (at the
controller ticks, and a last one marked final), /sim/events (fallback events, JSON text). The
fixed-size messages go out as CDR bytes (``nsb_ros.wire``). Subscribes (raw)
``/uav{i}/servo_cmd``, ``/uav{i}/cmd_vel`` (real time: for the fallback) and /controller/status.

Parameters: ``scenario`` (path, required), ``mode`` (lockstep | realtime), ``duration_s``
(0: the scenario's), ``run_dir`` (where summary.json goes; '' for none), ``wait_for_nodes``
(fully qualified node names that must be up before the start, e.g. /controller,
/uav1/adaptation, /recorder), ``startup_timeout_s`` (30), ``lockstep_timeout_s`` (wall time a
lockstep period may wait for its answers, 10), ``clock_hz`` (rate of /clock in sim time, 50:
every node receives it and the nodes need sim time only for their logs and the recorder's receive
times; published before the markers of the same period),
``command_timeout_s`` (real time: a vehicle whose newest servo command answers a state older
than this [s] of sim time falls back, 0.1), ``fallback_hold_s`` (sim time [s] the fallback
holds the last v_c before hovering, 1.0), ``resync_s`` (real time: a simulator behind the wall
clock by more than this [s] drops the lag instead of racing to catch up, 0.05),
``record_bag_dir`` ('' for none: a recorder node in this process, ``nsb_ros.recorder``, that
records every topic into this bag; the simulator's messages then reach it without crossing
processes and the adaptation nodes' commands cross once for both; it takes its messages at most
every ``RECORDER_POLL_S`` of wall time, before the simulator waits, and is closed after a drain
of ``RECORDER_DRAIN_S`` at the end of the run).

summary.json gets, besides the embedded runner's keys, ``graph``: ``mode``, ``real_time_factor``,
``fallback_events``, ``sim_ms_per_period`` (wall time [ms] per period the simulator spends
publishing, waiting for the answers, stepping the physics); in real time also
``state_to_servo_latency_ms`` (count, p50, p99, max), per vehicle ``missed_deadlines`` (periods
whose own answer was not there when the physics stepped) and ``late_commands`` (of those, the
ones flown on an older command), ``periods``, ``deadline_s``, ``sim_overruns`` (periods the
simulator itself started late), ``sim_resyncs`` and ``sim_max_lag_ms``.

In real time a vehicle whose adaptation node stopped answering is flown by an X-Cell adaptation
stage inside the simulator (the vehicle's onboard fail-safe): last v_c for ``fallback_hold_s``,
then v_c = 0 (hover); the event is logged, published on /sim/events and put in the summary.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from nsb_ros import convert as cv
from nsb_ros import lockstep as ls
from nsb_ros import wire
from nsb_ros.node_main import run_nodes
from nsb_ros.realtime import LatencyStats
from nsb_transport.bag import markers as mk
from nsb_transport.bag.types import default_typestore
from nsb_transport.composition import build_loop, run_metrics
from nsb_transport.control.adaptation import vehicle_states
from nsb_transport.runner import (
    PATH_MARKER_POINTS,
    RatedSample,
    json_default,
    reached_path_end,
    run_summary,
)
from nsb_transport.scenario import load_scenario
from nsb_transport.sim.testbed import SimulationDivergedError
from nsb_transport.vehicles import xcell60_kernel as xk

STARTUP_GRACE_S = 1.0  # real time: extra sim time [s] a node may take for its first command
# In-process recorder: wall time [s] it takes the run's last messages (final tick, last status),
# and the wall time [s] between its takes. Each rcl wait costs ~2 us per entity waited on: the
# recorder's ~45 subscriptions are not in every wait of the simulator (several per period).
RECORDER_DRAIN_S = 0.5
RECORDER_POLL_S = 0.002


class SimNode(Node):
    """Owns the testbed of the scenario; ``run(executor)`` drives the whole run."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sim", **kwargs)
        self.declare_parameter("scenario", "")
        self.declare_parameter("mode", "lockstep")
        self.declare_parameter("duration_s", 0.0)
        self.declare_parameter("run_dir", "")
        self.declare_parameter("wait_for_nodes", Parameter.Type.STRING_ARRAY)
        self.declare_parameter("startup_timeout_s", 30.0)
        self.declare_parameter("lockstep_timeout_s", 10.0)
        self.declare_parameter("command_timeout_s", 0.1)
        self.declare_parameter("fallback_hold_s", 1.0)
        self.declare_parameter("clock_hz", 50.0)
        self.declare_parameter("resync_s", 0.05)
        self.declare_parameter("record_bag_dir", "")
        p = self.get_parameter
        path = p("scenario").value
        if not path:
            raise ValueError("sim_node: parameter scenario (a scenario file) is required")
        self.mode = p("mode").value
        if self.mode not in ls.MODES:
            raise ValueError(f"sim_node: parameter mode must be one of {ls.MODES}, got {self.mode!r}")
        self.scenario = load_scenario(path)
        duration = float(p("duration_s").value)
        if duration < 0.0:
            raise ValueError(f"sim_node: parameter duration_s must be >= 0 s, got {duration}")
        self.duration_s = duration or self.scenario.duration_s
        self.run_dir = p("run_dir").value
        self.record_bag_dir = p("record_bag_dir").value
        self.wait_for_nodes = list(
            self.get_parameter_or("wait_for_nodes", Parameter("wait_for_nodes", value=[])).value or []
        )
        self.startup_timeout_s = float(p("startup_timeout_s").value)
        self.lockstep_timeout_s = float(p("lockstep_timeout_s").value)
        self.command_timeout_s = float(p("command_timeout_s").value)
        self.fallback_hold_s = float(p("fallback_hold_s").value)
        clock_hz = float(p("clock_hz").value)
        if not (math.isfinite(clock_hz) and clock_hz > 0.0):
            raise ValueError(f"sim_node: parameter clock_hz must be a finite number > 0 [Hz], got {clock_hz}")
        self.resync_s = float(p("resync_s").value)
        if not (math.isfinite(self.resync_s) and self.resync_s > 0.0):
            raise ValueError(
                f"sim_node: parameter resync_s must be a finite number > 0 [s], got {self.resync_s!r}"
            )

        t0 = time.perf_counter()
        self.loop = build_loop(self.scenario)  # the embedded runner's testbed and adapters
        self.tb = self.loop.testbed
        self.setup_s = time.perf_counter() - t0
        self.metrics = run_metrics(self.scenario)
        self.compile_s = self._warm_up()
        self.n = self.tb.n_vehicles
        self.steps = self.loop.rates.physics_steps_per_adaptation(self.tb.params.physics_step_s)
        self.adapt_dt = self.steps * self.tb.params.physics_step_s
        self.period_ns = round(self.adapt_dt * cv.NS_PER_S)
        rec = self.scenario.record
        self.schedule = ls.ControllerSchedule(self.loop.rates.controller_hz, self.tb.time_s)
        self.sample_due = RatedSample(1.0 / rec.states_hz)
        self.viewer_due = RatedSample(1.0 / rec.viewer_hz)
        self.marker_due = RatedSample(1.0 / rec.markers_hz)
        self.physics_due = RatedSample(1.0 / rec.states_hz)
        self.clock_due = RatedSample(1.0 / clock_hz)

        qos = ls.graph_qos()
        pub = self.create_publisher
        self.pub_clock = pub(cv.Clock, ls.CLOCK_TOPIC, qos)
        self.pub_tick = pub(cv.LockstepTick, ls.TICK_TOPIC, qos)
        self.pub_payload = pub(cv.Odometry, ls.PAYLOAD_TOPIC, qos)
        self.pub_markers = pub(mk_type(), ls.MARKERS_TOPIC, qos)
        self.pub_events = pub(String, ls.EVENTS_TOPIC, qos)
        vt = ls.vehicle_topic
        r = range(1, self.n + 1)
        self.pub_state = [pub(cv.HelicopterState, vt(i, "state_compact"), qos).publish for i in r]
        self.pub_telemetry = [pub(cv.HelicopterState, vt(i, "state_telemetry"), qos) for i in r]
        self.pub_odom = [pub(cv.Odometry, vt(i, "state"), qos) for i in r]
        self.pub_force = [pub(cv.CableForce, vt(i, "cable_force_reading"), qos) for i in r]
        self.pub_wrench = [pub(cv.WrenchStamped, vt(i, "cable_force"), qos) for i in r]
        self.pub_cloud = [pub(cv.PointCloud2, vt(i, "lidar/points"), qos) for i in r]

        self.servo_ns = [-1] * self.n
        self.servo_cmd = self.tb.servo_cmd.copy()  # the trim commands until the first answers
        self.v_c = np.zeros((self.n, 4))
        self.status_ns = -1
        self.status_s_m = 0.0
        self.status_path_error_m = float("inf")
        self.published_wall: dict[int, float] = {}
        self.latency = LatencyStats()
        self.missed_deadlines = [0] * self.n
        self.late_commands = [0] * self.n
        self.sim_overruns = 0
        self.resyncs = 0
        self.max_lag_s = 0.0
        self.busy_s = {"publish": 0.0, "wait": 0.0, "physics": 0.0}  # wall time per phase [s]
        self.fallback = [None] * self.n  # None or the sim time [s] the fallback engaged
        self.hovering = [False] * self.n
        self.events: list[dict] = []
        for i in r:
            self.create_subscription(
                cv.ServoCommand, vt(i, "servo_cmd"), self._on_servo(i - 1), qos, raw=True
            )
            # v_c for the metrics' speed check, and in real time for the fallback.
            self.create_subscription(
                cv.TwistStamped, vt(i, "cmd_vel"), self._on_cmd_vel(i - 1), qos, raw=True
            )
        self.create_subscription(cv.ControllerStatus, ls.STATUS_TOPIC, self._on_status, qos)

        self._store = default_typestore()
        s = np.linspace(0.0, self.scenario.path.length_m, PATH_MARKER_POINTS)
        self._path_points = self.scenario.path.position(s)
        self._static_markers_sent = False
        self._scan_ns: int | None = None

    def _warm_up(self) -> float:
        """The embedded runner's warm-up (compiles the kernels; like it, it takes the t = 0
        scans), plus the plain physics step the graph uses."""
        from nsb_transport.composition import warm_up

        return warm_up(self.loop, self.metrics)

    # -- subscriptions -----------------------------------------------------------------------

    def _on_servo(self, index: int):
        unpack = wire.servo_command(index + 1).unpack

        def callback(data: bytes) -> None:
            now = time.perf_counter()
            values = unpack(data)
            ns = wire.stamp_of(values)
            if ns <= self.servo_ns[index]:
                return
            self.servo_ns[index] = ns
            self.servo_cmd[index] = values[2:7]
            sent = self.published_wall.get(ns)
            if sent is not None:
                self.latency.add(now - sent)

        return callback

    def _on_cmd_vel(self, index: int):
        unpack = wire.twist_stamped().unpack

        def callback(data: bytes) -> None:
            values = unpack(data)
            self.v_c[index] = cv.cmd_vel_array(values)
            self.metrics.on_command(wire.stamp_of(values) / cv.NS_PER_S, self.v_c[index], vehicle=index)

        return callback

    def _on_status(self, m: cv.ControllerStatus) -> None:
        ns = cv.time_ns(m.header.stamp)
        if ns <= self.status_ns:
            return
        self.status_ns = ns
        self.status_s_m = m.s_m
        self.status_path_error_m = m.path_error_m
        self.metrics.on_controller(ns / cv.NS_PER_S, cv.status_metrics_view(m, self.n))

    # -- publishing ---------------------------------------------------------------------------

    def _publish_period(self, k: int, ns: int, controller_due: bool) -> None:
        tb = self.tb
        t = tb.time_s
        # The values of vehicle_states(tb), as the embedded loop's adapters read them.
        pos, vel = tb.position_enu().tolist(), tb.velocity_enu().tolist()
        quat, rates = tb.attitude_enu().tolist(), tb.body_rates_flu().tolist()
        rotor, yaw = tb.rotor_speed_rad_s().tolist(), tb.yaw_enu().tolist()
        euler_ned = tb.euler_ned().tolist()
        flaps = tb.heli_states[:, (xk.I_A1, xk.I_B1)].tolist()
        states = [
            cv.helicopter_state_bytes(
                ns, pos[i], vel[i], quat[i], rates[i], rotor[i], *flaps[i],
                (euler_ned[i][0], -euler_ned[i][1], yaw[i]),  # FLU pitch: the FRD one, sign turned
            )
            for i in range(self.n)
        ]  # fmt: skip
        # The states first and back to back: they are what the adaptation nodes wait for.
        self.published_wall[ns] = time.perf_counter()
        self.published_wall.pop(ns - 200 * self.period_ns, None)
        for publish, state in zip(self.pub_state, states, strict=True):
            publish(state)
        if controller_due:
            for publisher, state in zip(self.pub_telemetry, states, strict=True):
                publisher.publish(state)
        scans = tb.latest_scans
        if scans and cv.stamp_ns(scans[0].stamp_s) != self._scan_ns:
            self._scan_ns = cv.stamp_ns(scans[0].stamp_s)
            for i, scan in enumerate(scans):
                self.pub_cloud[i].publish(
                    cv.cloud_bytes(
                        self._scan_ns,
                        i + 1,
                        scan.points_sensor,
                        scan.range_m,
                        scan.azimuth_rad,
                        scan.elevation_rad,
                    )
                )
        if controller_due or self.sample_due.due(t):
            norm = tb.cable_force_norm_n().tolist()
            force = tb.cable_force_enu.tolist()
            for i in range(self.n):
                self.pub_force[i].publish(cv.cable_force_bytes(ns, force[i], norm[i], norm[i]))
            self.pub_payload.publish(
                cv.payload_odometry_bytes(
                    ns, tb.payload_position_enu().tolist(), tb.payload_velocity_enu().tolist()
                )
            )
        if self.viewer_due.due(t):
            force = tb.cable_force_enu.tolist()
            for i in range(self.n):
                self.pub_odom[i].publish(
                    cv.vehicle_odometry_bytes(ns, i + 1, pos[i], quat[i], vel[i], rates[i])
                )
                self.pub_wrench[i].publish(cv.wrench_bytes(ns, force[i]))
        if self.clock_due.due(t):
            self.pub_clock.publish(cv.clock_bytes(ns))
        if self.marker_due.due(t):
            self.pub_markers.publish(self._markers_bytes(ns))
        if controller_due:
            self.pub_tick.publish(cv.tick_msg(ns, k, True, self._scan_ns))

    def _markers_bytes(self, ns: int) -> bytes:
        """/markers as CDR bytes built by the bag layer's marker code (rosbags)."""
        tb = self.tb
        stamp = divmod(ns, cv.NS_PER_S)
        c = tb.cables
        joints = tb.joint_position_enu()[:, None, :]
        payload = np.broadcast_to(c.payload_pos_enu, (self.n, 1, 3))
        chains = np.concatenate((joints, c.mass_pos_enu, payload), axis=1)
        markers = mk.cable_markers(chains, stamp, self._store)
        markers.append(
            mk.payload_marker(c.payload_pos_enu, self.scenario.cables.payload.edge_m, stamp, self._store)
        )
        if not self._static_markers_sent:
            markers.append(mk.path_marker(self._path_points, self._store))
            markers += mk.box_markers(self.scenario.world.boxes, self._store)
            markers += mk.cylinder_markers(self.scenario.world.cylinders, self._store)
            self._static_markers_sent = True
        array = mk.marker_array(markers, self._store)
        return bytes(self._store.serialize_cdr(array, "visualization_msgs/msg/MarkerArray"))

    def _event(self, kind: str, vehicle: int, detail: str, **values: float) -> None:
        event = {"t_s": self.tb.time_s, "vehicle": vehicle, "event": kind, "detail": detail, **values}
        self.events.append(event)
        self.get_logger().warning(f"t = {self.tb.time_s:.3f} s, vehicle {vehicle}: {kind}: {detail}")
        self.pub_events.publish(String(data=json.dumps(event)))

    # -- the run ------------------------------------------------------------------------------

    def _wanted_subscriptions(self) -> list[tuple[str, str]]:
        wanted = []
        for name in self.wait_for_nodes:
            topics = (
                ls.graph_topics(self.n) if name == ls.RECORDER_NODE else ls.subscriptions_of(name, self.n)
            )
            wanted += [(name, t) for t in topics]
        return wanted

    def _matches(self, wanted: list[tuple[str, str]]) -> list:
        """(topic, matched count, expected) of the simulator's own endpoints: its publishers
        matched by every waited-for subscriber, its command subscriptions by their publisher."""
        readers: dict[str, int] = {}
        for _, topic in wanted:
            readers[topic] = readers.get(topic, 0) + 1
        checks = [
            (pub.topic_name, pub.get_subscription_count, readers[pub.topic_name])
            for pub in self.publishers
            if pub.topic_name in readers
        ]
        for sub in self.subscriptions:
            if sub.topic_name in publishers_of(self.wait_for_nodes, self.n):
                checks.append((sub.topic_name, sub.get_publisher_count, 1))
        return checks

    def run(self, executor) -> int:
        """Wait for the graph, run the scenario, write the summary; exit status as the embedded
        CLI's (0 complete, 3 diverged, 130 interrupted, 1 a node stopped answering)."""
        publishers = [ls.vehicle_topic(i, "servo_cmd") for i in range(1, self.n + 1)]
        if ls.CONTROLLER_NODE in self.wait_for_nodes:
            publishers.append(ls.STATUS_TOPIC)
        wanted = self._wanted_subscriptions()
        ls.wait_for_graph(
            self, executor, wanted, publishers, self.startup_timeout_s, matched=self._matches(wanted)
        )
        self.get_logger().info(f"graph up: {self.scenario.name}, {self.mode}, {self.duration_s:g} s")
        error, complete = None, False
        t_start = time.perf_counter()
        try:
            complete = self._run_periods(executor)
        except KeyboardInterrupt:
            error = "interrupted"
        except SimulationDivergedError as exc:
            error = str(exc)
        except TimeoutError as exc:
            error = str(exc)
            self.get_logger().error(error)
        wall_s = time.perf_counter() - t_start
        ns = cv.stamp_ns(self.tb.time_s)
        self.pub_tick.publish(cv.tick_msg(ns, 0, False, self._scan_ns, final=True))
        self.summary = self._summary(complete, error, wall_s)
        if self.run_dir:
            out = Path(self.run_dir, "summary.json")
            out.write_text(json.dumps(self.summary, indent=2, default=json_default, allow_nan=False))
        if error == "interrupted":
            return 130
        if error is not None:
            return 3 if error.startswith("simulation stopped") else 1
        return 0

    def _run_periods(self, executor) -> bool:
        tb = self.tb
        end_s = tb.time_s + self.duration_s - 1e-9
        ends_at_path_end = self.scenario.ends_at_path_end
        path_length = self.scenario.path.length_m
        deadline = time.perf_counter()
        k = 0
        self.start_ns = cv.stamp_ns(tb.time_s)
        while tb.time_s < end_s:
            t0 = time.perf_counter()
            t = tb.time_s
            ns = cv.stamp_ns(t)
            due = self.schedule.due(t)
            self._publish_period(k, ns, due)
            t1 = time.perf_counter()
            if self.mode == "lockstep":
                self._wait_answers(executor, ns, due)
                cmd = self.servo_cmd
            else:
                deadline = self._pace(executor, deadline + self.adapt_dt)
                cmd = self._realtime_commands(ns)
            t2 = time.perf_counter()
            tb.step(cmd, n_steps=self.steps)
            if self.physics_due.due(tb.time_s):
                self.metrics.on_physics(
                    tb.time_s, tb.position_enu(), tb.cables.mass_pos_enu, tb.payload_position_enu(),
                    tb.cable_force_norm_n(),
                )  # fmt: skip
            t3 = time.perf_counter()
            self.busy_s["publish"] += t1 - t0
            self.busy_s["wait"] += t2 - t1
            self.busy_s["physics"] += t3 - t2
            k += 1
            if ends_at_path_end and reached_path_end(path_length, self.status_s_m, self.status_path_error_m):
                return True
        return not ends_at_path_end

    def _pace(self, executor, deadline: float) -> float:
        """Real time: take messages until the wall-clock ``deadline`` [s, perf_counter] of this
        period; returns the deadline used. A simulator behind by more than ``resync_s`` starts
        again from now (counted, the lag reported) rather than racing through late periods."""
        now = time.perf_counter()
        if now > deadline:
            self.sim_overruns += 1
            self.max_lag_s = max(self.max_lag_s, now - deadline)
            if now - deadline > self.resync_s:
                self.resyncs += 1
                deadline = now
        while True:
            executor.spin_once(timeout_sec=max(0.0, deadline - time.perf_counter()))
            if time.perf_counter() >= deadline:
                return deadline

    def _wait_answers(self, executor, ns: int, due: bool) -> None:
        deadline = time.monotonic() + self.lockstep_timeout_s
        while min(self.servo_ns) < ns or (due and self.status_ns < ns):
            executor.spin_once(timeout_sec=0.5)
            if time.monotonic() > deadline:
                late = [i + 1 for i in range(self.n) if self.servo_ns[i] < ns]
                raise TimeoutError(
                    f"lockstep period at t = {ns / cv.NS_PER_S:.3f} s: no answer within "
                    f"{self.lockstep_timeout_s:g} s (servo commands of vehicles {late}"
                    f"{', controller status' if due and self.status_ns < ns else ''})"
                )

    def _realtime_commands(self, ns: int) -> np.ndarray:
        """Newest commands (a late one is used late); a missed deadline when a vehicle's newest
        command is not the answer to this period's state; the fallback for vehicles whose
        commands stopped."""
        cmd = self.servo_cmd.copy()
        states = None
        for i in range(self.n):
            if self.servo_ns[i] < ns and self.fallback[i] is None:
                self.missed_deadlines[i] += 1
                if self.servo_ns[i] >= 0:
                    self.late_commands[i] += 1
            # Silence in sim time: how old the newest answered state is (a stalled simulator sends
            # no states, so its own stalls do not count against the nodes).
            answered = self.servo_ns[i] >= 0
            silent_s = (ns - (self.servo_ns[i] if answered else self.start_ns)) / cv.NS_PER_S
            if self.fallback[i] is None:
                if silent_s > self.command_timeout_s + (0.0 if answered else STARTUP_GRACE_S):
                    self.fallback[i] = self.tb.time_s
                    states = states or vehicle_states(self.tb)
                    self.loop.adapters[i].reset(states[i])
                    self._event(
                        "servo_timeout", i + 1,
                        f"no servo command for {silent_s * 1e3:.0f} ms of sim time: holding v_c "
                        f"{np.round(self.v_c[i], 3).tolist()} for {self.fallback_hold_s:g} s, then hover",
                        silent_s=silent_s,
                    )  # fmt: skip
            elif silent_s < self.command_timeout_s:
                self.fallback[i] = None
                self.hovering[i] = False
                self._event("servo_resumed", i + 1, "servo commands again: fallback off")
            if self.fallback[i] is not None:
                held = self.tb.time_s - self.fallback[i] < self.fallback_hold_s
                if not held and not self.hovering[i]:
                    self.hovering[i] = True
                    self._event(
                        "hover", i + 1, f"fallback: v_c held {self.fallback_hold_s:g} s, now hovering"
                    )
                states = states or vehicle_states(self.tb)
                v_c = np.zeros(4) if self.hovering[i] else self.v_c[i]
                cmd[i] = self.loop.adapters[i].update(v_c, states[i], self.adapt_dt)
        return cmd

    def _summary(self, complete: bool, error: str | None, wall_s: float) -> dict:
        tb = self.tb
        summary = run_summary(
            self.metrics, self.scenario, self.loop, complete=complete, error=error,
            setup_s=self.setup_s, compile_s=self.compile_s, wall_s=wall_s, s_m=self.status_s_m,
        )  # fmt: skip
        graph = {
            "mode": self.mode,
            "real_time_factor": tb.time_s / wall_s if wall_s > 0.0 else None,
            "fallback_events": self.events,
            "sim_ms_per_period": {
                phase: seconds * 1e3 / max(1, round(tb.time_s / self.adapt_dt))
                for phase, seconds in self.busy_s.items()
            },
        }
        if self.mode == "realtime":
            graph |= {
                "state_to_servo_latency_ms": self.latency.percentiles_ms(),
                "missed_deadlines": self.missed_deadlines,
                "late_commands": self.late_commands,
                "periods": int(round(tb.time_s / self.adapt_dt)),
                "deadline_s": self.adapt_dt,
                "sim_overruns": self.sim_overruns,
                "sim_resyncs": self.resyncs,
                "sim_max_lag_ms": self.max_lag_s * 1e3,
            }
        summary["graph"] = graph
        return summary


def publishers_of(node_names: list[str], n_vehicles: int) -> set[str]:
    """Topics the simulator subscribes that the waited-for nodes ``node_names`` publish."""
    topics = {ls.STATUS_TOPIC, *(ls.vehicle_topic(i, "cmd_vel") for i in range(1, n_vehicles + 1))}
    topics = topics if ls.CONTROLLER_NODE in node_names else set()
    for i in range(1, n_vehicles + 1):
        if ls.adaptation_node_name(i) in node_names:
            topics.add(ls.vehicle_topic(i, "servo_cmd"))
    return topics


def mk_type() -> type:
    """visualization_msgs/MarkerArray (published as serialised bytes)."""
    from visualization_msgs.msg import MarkerArray

    return MarkerArray


class PollingExecutor:
    """``executor`` whose ``spin_once`` first takes the messages of ``polled`` (its own wait
    set, timeout 0) when ``poll_s`` [s] of wall time have passed since the last take."""

    def __init__(self, executor, polled: Node, poll_s: float) -> None:
        from nsb_ros.wait_set_executor import WaitSetExecutor

        self._executor = executor
        self._polled = WaitSetExecutor()
        self._polled.add_node(polled)
        self._poll_s = poll_s
        self._next_s = 0.0

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """``spin_once`` of the executor, after a take of the polled node's messages if due."""
        now = time.monotonic()
        if now >= self._next_s:
            self._next_s = now + self._poll_s
            self._polled.spin_once(timeout_sec=0.0)
        self._executor.spin_once(timeout_sec)


def main(args: list[str] | None = None) -> int:
    """Console script ``sim_node``: run the scenario (``--ros-args -p scenario:=FILE ...``), with
    the recorder in this process when ``record_bag_dir`` is set."""

    def make_nodes() -> list[Node]:
        from nsb_ros.recorder import RecorderNode
        from nsb_transport.bag.types import BagError

        sim = SimNode()
        if not sim.record_bag_dir:
            return [sim]
        try:
            recorder = RecorderNode(bag_dir=sim.record_bag_dir, n_vehicles=sim.n, use_sim_time=True)
        except (BagError, FileExistsError) as exc:
            sim.destroy_node()
            raise ValueError(f"record_bag_dir: {exc}") from exc
        return [sim, recorder]

    def spin(executor, nodes: list[Node]) -> int:
        sim, recorder = nodes[0], (nodes[1] if len(nodes) > 1 else None)
        if recorder is not None:
            executor.remove_node(recorder)
            executor = PollingExecutor(executor, recorder, RECORDER_POLL_S)
        complete = False
        try:
            status = sim.run(executor)
            if recorder is not None:
                end = time.monotonic() + RECORDER_DRAIN_S
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
            complete = True
            return status
        except KeyboardInterrupt:
            complete = True  # a signal is how a recording ends
            raise
        finally:
            if recorder is not None:
                counts = recorder.close(complete=complete)
                sim.get_logger().info(f"recorded {counts['messages']} messages into {recorder.bag_dir}")

    return run_nodes("sim_node", args, make_nodes, spin, 130)


if __name__ == "__main__":
    sys.exit(main())
