"""sim_node: the testbed of a scenario as a ROS 2 node, a transport over the loop engine
(``nsb_transport.engine.LoopEngine``) speaking the ``nsb_ros.lockstep`` protocol.

Each period it publishes what the engine's ``Period`` says is due (the embedded runner records
the same): ``/uav{i}/state_compact`` (every period), ``state_telemetry`` (the same at
controller ticks, for the controller), ``cable_force_reading`` and /payload/state (controller
ticks and state samples), ``lidar/points`` (new scans), ``state`` and ``cable_force`` (viewer
samples), /tf, /tf_static, /markers and /scene (``nsb_transport.bag.scene``; the latched ones
transient local, as tf2 publishes /tf_static), /clock (``clock_hz``), /lockstep/tick
(controller ticks, then a final one), /sim/events (real-time fallback events, JSON); fixed-size
messages as CDR bytes (``nsb_ros.wire``). It takes ``/uav{i}/servo_cmd``, ``/uav{i}/cmd_vel``
(metrics, fallback) and /controller/status (metrics, path end). Parameters: ``PARAMETERS`` and
``wait_for_nodes`` (node names to wait for, e.g. /controller, /uav1/adaptation, /recorder);
real time: ``command_timeout_s``, ``fallback_hold_s`` (``realtime.ServoStreams``), ``resync_s``
(``realtime.Pacer``); ``record_bag_dir``: a recorder node in this process
(``nsb_ros.recorder``, ``lockstep.run_with_recorder``), drained for ``RECORDER_DRAIN_S`` at the
end. summary.json: the embedded runner's keys plus ``graph`` (mode, real-time factor, fallback
events, wall ms per period publishing / waiting / stepping; in real time latency, missed
deadlines, late commands, overruns, resyncs, lag). Fallback events, its own and the adaptation
nodes' (``/uav{i}/fallback_events``, controller lost), go to /sim/events and to stdout as JSON
lines (``realtime.EVENT_LOG_PREFIX``, printed by the launcher). ``run_id``: the run's id
(``nsb_ros.run_id``), in its messages; a message or publisher of another run on what it takes
ends the run with an error naming that run and the topic (summary.json ``error`` and
``foreign_run``, exit status 1).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from nsb_ros import convert as cv
from nsb_ros import lockstep as ls
from nsb_ros import wire
from nsb_ros.node_main import run_nodes
from nsb_ros.realtime import EVENT_LOG_PREFIX, FALLBACK_TOPIC, Pacer, ServoStreams
from nsb_ros.run_id import ForeignRunError, RunGuard, check_message, check_run_id, on_topic
from nsb_transport.bag import scene
from nsb_transport.bag.types import default_typestore
from nsb_transport.composition import build_loop, run_metrics, warm_up
from nsb_transport.engine import Period, Schedule
from nsb_transport.runner import RunFaultError, fault_message, run_summary, write_summary
from nsb_transport.scenario import load_scenario
from nsb_transport.sim.testbed import SimulationDivergedError

PARAMETERS = {
    "scenario": "", "mode": "lockstep", "duration_s": 0.0, "run_dir": "", "startup_timeout_s": 30.0,
    "lockstep_timeout_s": 10.0, "command_timeout_s": 0.1, "fallback_hold_s": 1.0, "clock_hz": 50.0,
    "resync_s": 0.05, "record_bag_dir": "", "run_id": "",
}  # fmt: skip
VEHICLE_TOPICS = {
    "state_compact": cv.VehicleState, "state_telemetry": cv.VehicleState, "state": cv.Odometry,
    "cable_force_reading": cv.CableForce, "cable_force": cv.WrenchStamped, "lidar/points": cv.PointCloud2,
}  # fmt: skip
VIEWER_CLASSES = {scene.TF_MESSAGE: TFMessage, scene.MARKER_ARRAY: MarkerArray}
RECORDER_DRAIN_S = 0.5  # wall time [s] the in-process recorder takes the run's last messages


class SimNode(Node):
    """Owns the scenario's loop engine; ``run(executor)`` drives the whole run."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sim", **kwargs)
        for name, default in PARAMETERS.items():
            self.declare_parameter(name, default)
        self.declare_parameter("wait_for_nodes", Parameter.Type.STRING_ARRAY)
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.mode = p["mode"]
        finite = "must be a finite number > 0"
        for bad, what in (
            (not p["scenario"], "scenario (a scenario file) is required"),
            (self.mode not in ls.MODES, f"mode must be one of {ls.MODES}, got {self.mode!r}"),
            (not p["duration_s"] >= 0.0, f"duration_s must be >= 0 s, got {p['duration_s']}"),
            (not 0.0 < p["clock_hz"] < math.inf, f"clock_hz {finite} [Hz], got {p['clock_hz']!r}"),
            (not 0.0 < p["resync_s"] < math.inf, f"resync_s {finite} [s], got {p['resync_s']!r}"),
        ):
            if bad:
                raise ValueError(f"sim_node: parameter {what}")
        self.scenario = load_scenario(p["scenario"])
        self.duration_s = p["duration_s"] or self.scenario.duration_s
        self.run_dir, self.record_bag_dir = p["run_dir"], p["record_bag_dir"]
        self.run_id = check_run_id(p["run_id"])
        self.foreign_run: dict | None = None  # the foreign run that ended this one, and where
        self.recorder = None  # the in-process recorder (main sets it), stopped first on a fault
        self.wait_for_nodes = list(
            self.get_parameter_or("wait_for_nodes", Parameter("wait_for_nodes", value=[])).value or []
        )
        self.startup_timeout_s, self.lockstep_timeout_s = p["startup_timeout_s"], p["lockstep_timeout_s"]

        t0 = time.perf_counter()
        self.engine = build_loop(self.scenario)  # the embedded runner's engine
        self.tb = self.engine.testbed
        self.setup_s = time.perf_counter() - t0
        self.metrics = self.engine.metrics = run_metrics(self.scenario)
        self.compile_s = warm_up(self.engine, self.metrics)
        self.n = n = self.tb.n_vehicles
        self.clock_due = Schedule(1.0 / p["clock_hz"])

        qos = ls.graph_qos()
        pub = self.create_publisher
        self.pub_clock = pub(cv.Clock, ls.CLOCK_TOPIC, qos)
        self.pub_tick = pub(cv.LockstepTick, ls.TICK_TOPIC, qos)
        self.pub_payload = pub(cv.Odometry, ls.PAYLOAD_TOPIC, qos)
        latched = ls.latched_qos()
        self.pub_viewer = {
            topic: pub(VIEWER_CLASSES[typename], topic, latched if is_latched else qos).publish
            for topic, (typename, is_latched) in scene.TOPICS.items()
        }
        self.pub_events = pub(String, ls.EVENTS_TOPIC, qos)
        vt, r = ls.vehicle_topic, range(1, n + 1)
        self.pub = {
            topic: [pub(kind, vt(i, topic), qos).publish for i in r] for topic, kind in VEHICLE_TOPICS.items()
        }

        self.v_c = np.zeros((n, 4))
        self.status_ns, self.s_m, self.arrived = -1, 0.0, False
        self.servo = ServoStreams(self.engine, p["command_timeout_s"], p["fallback_hold_s"], self._event)
        self.pacer = Pacer(self.engine.adaptation_period_s, p["resync_s"])
        self.busy_s = {"publish": 0.0, "wait": 0.0, "physics": 0.0}  # wall time per phase [s]
        sub = self.create_subscription
        for i in r:
            on_servo = on_topic(partial(self._on_servo, i - 1), vt(i, "servo_cmd"))
            sub(cv.ActuatorCommand, vt(i, "servo_cmd"), on_servo, qos, raw=True)
            sub(cv.TwistStamped, vt(i, "cmd_vel"), partial(self._on_cmd_vel, i - 1), qos, raw=True)
            sub(String, vt(i, FALLBACK_TOPIC), self._on_fallback, qos)
        kinds = [v.kind for v in self.tb.vehicles]
        self._servo_unpack = [wire.actuator_command(i, kinds[i - 1], self.run_id).unpack for i in r]
        self._state_codecs = [wire.vehicle_state(kind, self.run_id) for kind in kinds]
        self._cmd_unpack = wire.twist_stamped().unpack
        self.create_subscription(cv.ControllerStatus, ls.STATUS_TOPIC, self._on_status, qos)
        self.viewer = scene.ViewerStreams(self.scenario, self.engine, default_typestore())
        self._scan_ns: int | None = None
        # The standard types it takes carry no run id: their publishers are checked instead.
        standard = [vt(i, topic) for i in r for topic in ("cmd_vel", FALLBACK_TOPIC)]
        self.guard = RunGuard(self, self.run_id, standard).start()

    # -- subscriptions -----------------------------------------------------------------------

    def _on_servo(self, index: int, data: bytes) -> None:
        values = self._servo_unpack[index](data)
        self.servo.received(index, wire.stamp_of(values), values[2:])

    def _on_cmd_vel(self, index: int, data: bytes) -> None:
        values = self._cmd_unpack(data)
        self.v_c[index] = cv.cmd_vel_array(values)
        self.metrics.on_command(wire.stamp_of(values) / cv.NS_PER_S, self.v_c[index], vehicle=index)

    def _on_fallback(self, m: String) -> None:
        """An adaptation node's fallback event: one of the run's (``graph.fallback_events``)."""
        event = json.loads(m.data)
        self.servo.events.append(event)
        self._event(event)

    def _on_status(self, m: cv.ControllerStatus) -> None:
        check_message(m, self.run_id, ls.STATUS_TOPIC)
        ns = cv.time_ns(m.header.stamp)
        if ns <= self.status_ns:
            return
        self.status_ns, self.s_m = ns, m.s_m
        self.metrics.on_controller(ns / cv.NS_PER_S, cv.status_metrics_view(m, self.n))
        if self.engine.at_path_end(m.s_m, m.path_error_m):
            self.arrived = True
            self.engine.end_after_period()  # this update's commands act for one period

    # -- publishing ---------------------------------------------------------------------------

    def _publish(self, period: Period, ns: int) -> None:
        e = self.engine
        compact = [a.tolist() for a in e.compact_states()]
        pos, vel, quat, rates = compact[:4]
        states = [
            cv.vehicle_state_bytes(codec, ns, *(column[i] for column in compact))
            for i, codec in enumerate(self._state_codecs)
        ]
        # The states first and back to back: they are what the adaptation nodes wait for.
        self.servo.sent(ns)
        for publish, state in zip(self.pub["state_compact"], states, strict=True):
            publish(state)
        if period.controller_due:
            for publish, state in zip(self.pub["state_telemetry"], states, strict=True):
                publish(state)
        if period.scans is not None:
            self._scan_ns = cv.stamp_ns(period.scans[0].stamp_s)
            for publish, (i, s) in zip(
                self.pub["lidar/points"], enumerate(period.scans, start=1), strict=True
            ):
                publish(
                    cv.cloud_bytes(
                        self._scan_ns, i, s.points_sensor, s.range_m, s.azimuth_rad, s.elevation_rad
                    )
                )
        if period.controller_due or period.state_sample or period.viewer_sample:
            force, norm, filtered = (a.tolist() for a in e.cable_forces())
        if period.controller_due or period.state_sample:
            for i, publish in enumerate(self.pub["cable_force_reading"]):
                publish(cv.cable_force_bytes(ns, force[i], norm[i], filtered[i], self.run_id))
            payload = (self.tb.payload_position_enu().tolist(), self.tb.payload_velocity_enu().tolist())
            self.pub_payload.publish(cv.payload_odometry_bytes(ns, *payload))
        if period.viewer_sample:
            for i in range(self.n):
                self.pub["state"][i](cv.vehicle_odometry_bytes(ns, i + 1, pos[i], quat[i], vel[i], rates[i]))
                self.pub["cable_force"][i](cv.wrench_bytes(ns, force[i]))
        if self.clock_due.due(period.time_s):
            self.pub_clock.publish(cv.clock_bytes(ns))
        if (sample := self.viewer.sample(period)) is not None:
            for message in self.viewer.messages(sample):
                self.pub_viewer[message.topic](message.data)
        if period.controller_due:
            self.pub_tick.publish(cv.tick_msg(ns, period.index, True, self._scan_ns, run_id=self.run_id))

    def _event(self, event: dict) -> None:
        """A fallback event: to /sim/events and to stdout as one ``EVENT_LOG_PREFIX`` JSON line
        (the launcher prints the lines of the simulator's log as they come)."""
        self.pub_events.publish(String(data=json.dumps(event)))
        print(f"{EVENT_LOG_PREFIX}{json.dumps(event)}", flush=True)

    # -- the run ------------------------------------------------------------------------------

    def run(self, executor) -> int:
        """Wait for the graph, run the scenario, write the summary; exit status as the embedded
        CLI's (0 complete, 3 diverged, 130 interrupted, 1 a node stopped answering)."""
        error, complete = None, False
        self.cpu_start_s = time.process_time()
        try:
            ls.wait_for_nodes(self, executor, self.wait_for_nodes, self.n, self.startup_timeout_s)
        except ForeignRunError as exc:  # another run on this domain: nothing of this one ran
            return self._finish(False, self._foreign(exc), 0.0)
        except TimeoutError as exc:  # a node never came up: one line naming what is missing
            self.get_logger().error(str(exc))
            return self._finish(False, str(exc), 0.0)
        self.get_logger().info(f"graph up: {self.scenario.name}, {self.mode}, {self.duration_s:g} s")
        t_start, self.cpu_start_s = time.perf_counter(), time.process_time()
        try:
            complete = self._run_periods(executor)
        except KeyboardInterrupt:
            error = "interrupted"
        except ForeignRunError as exc:
            error = self._foreign(exc)
        except (SimulationDivergedError, TimeoutError) as exc:
            error = str(exc)
            self.get_logger().error(error)
        except OSError as exc:  # the in-process recorder's bag: disk full, permissions
            error = fault_message(exc, f"the bag in {self.record_bag_dir}")
            self.get_logger().error(error)
            if self.recorder is not None:  # stopped while the disk is still full: its writer's
                self.recorder.close(complete=False)  # buffer must not land in the space freed next
        # The run is over: a further Ctrl-C (a user's second, the launcher's) must not cut the
        # summary short (the launcher's SIGTERM and SIGKILL still end it). The caller's handler
        # comes back after: an ignored SIGINT would outlive the node in an embedding process and
        # be inherited by every process it starts (node_main ignores it again for the teardown).
        previous_sigint = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            return self._finish(complete, error, time.perf_counter() - t_start)
        finally:
            signal.signal(signal.SIGINT, previous_sigint)

    def _foreign(self, exc: ForeignRunError) -> str:
        """The error of a run ended by another's traffic, logged; noted for the summary."""
        self.foreign_run = {"run_id": exc.run_id, "topic": exc.topic}
        error = f"sim_node: {exc}"
        self.get_logger().error(error)
        return error

    def _finish(self, complete: bool, error: str | None, wall_time_s: float) -> int:
        """Write the summary and tell the graph the run has ended; the exit status of ``run``."""
        self.summary = self._summary(complete, error, wall_time_s)
        if self.run_dir:
            try:
                write_summary(Path(self.run_dir), self.summary)
            except RunFaultError as exc:
                self.get_logger().error(str(exc))
                return 1
        if self.context.ok():  # after Ctrl-C rclpy has shut the context down: no one to tell
            self.pub_tick.publish(
                cv.tick_msg(
                    cv.stamp_ns(self.tb.time_s), 0, False, self._scan_ns, final=True, run_id=self.run_id
                )
            )
        if error == "interrupted":
            return 130
        if error is not None:
            return 3 if error.startswith("simulation stopped") else 1
        return 0

    def _run_periods(self, executor) -> bool:
        engine = self.engine
        engine.start(self.duration_s)
        while (period := engine.begin_period()) is not None:
            t0 = time.perf_counter()
            ns = cv.stamp_ns(period.time_s)
            self._publish(period, ns)
            t1 = time.perf_counter()
            if self.mode == "lockstep":
                self._wait_answers(executor, ns, period.controller_due)
                cmd = self.servo.cmd
            else:
                self.pacer.wait(lambda timeout: executor.spin_once(timeout_sec=timeout))
                cmd = self.servo.commands(ns, self.v_c)
            t2 = time.perf_counter()
            engine.end_period(cmd)
            t3 = time.perf_counter()
            for phase, seconds in zip(self.busy_s, (t1 - t0, t2 - t1, t3 - t2), strict=True):
                self.busy_s[phase] += seconds
        if (closing := engine.end_sample()) is not None:  # the state the run ended in
            self._publish(closing, cv.stamp_ns(closing.time_s))
        return self.arrived or not self.scenario.ends_at_path_end

    def _wait_answers(self, executor, ns: int, due: bool) -> None:
        deadline = time.monotonic() + self.lockstep_timeout_s
        while self.servo.late(ns) or (due and self.status_ns < ns):
            executor.spin_once(timeout_sec=0.5)
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"lockstep period at t = {ns / cv.NS_PER_S:.3f} s: no answer within "
                    f"{self.lockstep_timeout_s:g} s (servo commands of vehicles {self.servo.late(ns)}"
                    f"{', controller status' if due and self.status_ns < ns else ''})"
                )

    def _summary(self, complete: bool, error: str | None, wall_s: float) -> dict:
        t, periods = self.tb.time_s, max(1, self.engine.index)
        summary = run_summary(
            self.metrics, self.scenario, self.engine, complete=complete, error=error,
            setup_s=self.setup_s, compile_s=self.compile_s, wall_s=wall_s, s_m=self.s_m, run_id=self.run_id,
            cpu_s=time.process_time() - self.cpu_start_s,  # this process's: the simulator's and recorder's
        )  # fmt: skip
        if self.foreign_run is not None:
            summary["foreign_run"] = self.foreign_run
        graph = {
            "mode": self.mode,
            "real_time_factor": t / wall_s if wall_s > 0.0 else None,
            "fallback_events": self.servo.events,
            "sim_ms_per_period": {phase: seconds * 1e3 / periods for phase, seconds in self.busy_s.items()},
        }
        if self.mode == "realtime":
            graph |= self.servo.summary() | self.pacer.summary() | {"periods": self.engine.index}
        summary["graph"] = graph
        return summary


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
            recorder = RecorderNode(
                bag_dir=sim.record_bag_dir, n_vehicles=sim.n, use_sim_time=True,
                vehicle_kinds=[v.kind for v in sim.tb.vehicles], run_id=sim.run_id,
            )  # fmt: skip
        except (BagError, FileExistsError) as exc:
            sim.destroy_node()
            raise ValueError(f"record_bag_dir: {exc}") from exc
        sim.recorder = recorder
        return [sim, recorder]

    def spin(executor, nodes: list[Node]) -> int:
        return ls.run_with_recorder(
            nodes[0], nodes[1] if len(nodes) > 1 else None, executor, RECORDER_DRAIN_S
        )

    return run_nodes("sim_node", args, make_nodes, spin, 130)


if __name__ == "__main__":
    sys.exit(main())
