"""Controller regression check: feed a recorded run's sim topics to a fresh NsbController and
compare its velocity commands v_c with the recorded /uav{i}/cmd_vel.

The controller runs in-process (no DDS), so the check is deterministic and needs no node graph:
at every recorded controller tick t_k (the stamps of /uav1/cmd_vel) it gets

* vehicle position, velocity [m, m/s, ENU] and yaw [rad] from /uav{i}/state_compact,
* payload position and velocity from /payload/state (without it: the vehicles' mean, as the
  embedded loop does when there is no payload),
* the cable-force norms f_i [N] from /uav{i}/cable_force_reading,

each linearly interpolated to t_k in its stamps (exact when the bag holds a sample at t_k, i.e.
its period 1 / ``record.states_hz`` a whole number of adaptation periods; before the first sample the
first one is used: the embedded runner records no state at t = 0), and the scans of
/uav{i}/lidar/points stamped in (t_{k-1}, t_k] (all of them only when ``record.scans_hz``
equals ``lidar.rate_hz``; the clouds hold float32 ranges and angles).

The check needs the full rates: a state sample of every vehicle at every controller tick and
every scan. A graph bag has them at the default rates (the simulator publishes every period's
state and every scan); an embedded bag at the defaults (``record.states_hz`` 50 Hz against the
60 Hz controller) does not, and interpolated inputs differ from the controller's by ~2e-4 m/s,
so ``check_controller`` refuses it (``InexactInputsError``, naming the keys to set:
``record.states_hz`` = ``adaptation.rate_hz``, ``record.scans_hz`` = ``lidar.rate_hz``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader, ReaderError

from nsb_transport.bag.reader import (
    BagError,
    BagNotFoundError,
    CorruptBagError,
    TopicNotFoundError,
    TopicSeries,
    decode_scan,
    read_run,
    refuse_old_layout,
)
from nsb_transport.composition import scenario_controller
from nsb_transport.scenario import Scenario

# Stamps come from integer nanoseconds: two equal sim times differ by less than this [s].
STAMP_TOLERANCE_S = 1e-9


class InexactInputsError(BagError):
    """The bag lacks inputs the controller had (a state at a controller tick, a scan)."""


@dataclass(frozen=True)
class ControllerCheck:
    """Result of the check.

    times_s: controller ticks compared (k,) [s]; v_c_recorded, v_c_replayed: (k, n, 4)
    [m/s, m/s, m/s, rad/s]; max_abs_diff: largest |difference| over all ticks, vehicles and
    components, at tick ``worst_time_s``, vehicle ``worst_vehicle`` (from 1), component
    ``worst_component`` (0..3 = vx, vy, vz, yaw rate); exact_inputs: ticks whose state inputs
    had a sample at exactly that time.
    """

    times_s: np.ndarray
    v_c_recorded: np.ndarray
    v_c_replayed: np.ndarray
    max_abs_diff: float
    worst_time_s: float
    worst_vehicle: int
    worst_component: int
    exact_inputs: int


def yaw_from_quat_wxyz(quat_wxyz: np.ndarray) -> np.ndarray:
    """Heading [rad] from +x counter-clockwise of scalar-first quaternions (k, 4) (body FLU ->
    world ENU): the z-y-x Euler yaw."""
    w, x, y, z = quat_wxyz.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _interp_columns(t: float, stamps: np.ndarray, values: np.ndarray) -> np.ndarray:
    """values (k, m) linearly interpolated at t (clamped at the ends)."""
    return np.array([np.interp(t, stamps, values[:, c]) for c in range(values.shape[1])])


def check_controller(scenario: Scenario, bag_dir: Path | str) -> ControllerCheck:
    """Run a fresh NsbController of ``scenario`` on the recorded inputs of the bag ``bag_dir``
    and compare with its recorded v_c. Raises BagError subclasses for a bad or incomplete bag
    (TopicNotFoundError names the missing topics)."""
    n = len(scenario.vehicle_pos_enu)
    bag = _read_inputs(bag_dir, n)
    controller = scenario_controller(scenario)
    cmd = [bag[f"/uav{i}/cmd_vel"] for i in range(1, n + 1)]
    times = cmd[0].stamp_s
    if any(len(c) != len(times) or np.any(np.abs(c.stamp_s - times) > STAMP_TOLERANCE_S) for c in cmd):
        raise CorruptBagError(f"bag {bag_dir}: the vehicles' cmd_vel topics do not share their stamps")
    recorded = np.stack([c["v_c"] for c in cmd], axis=1)  # (k, n, 4)
    states = [bag[f"/uav{i}/state_compact"] for i in range(1, n + 1)]
    forces = [bag[f"/uav{i}/cable_force_reading"] for i in range(1, n + 1)]
    _require_exact_inputs(
        bag_dir, times, states, [bag.get(f"/uav{i}/lidar/points") for i in range(1, n + 1)], scenario
    )
    yaws = [np.unwrap(yaw_from_quat_wxyz(s["quat_wxyz"])) for s in states]
    payload = bag.get("/payload/state")
    scan_series = [bag.get(f"/uav{i}/lidar/points") for i in range(1, n + 1)]
    scans = [
        [] if s is None else [(float(t), decode_scan(m)) for t, m in zip(s.stamp_s, s.messages, strict=True)]
        for s in scan_series
    ]
    replayed = np.empty_like(recorded)
    exact = 0
    previous_t = -math.inf
    for k, t in enumerate(times):
        pos = np.array([_interp_columns(t, s.stamp_s, s["position_m"]) for s in states])
        vel = np.array([_interp_columns(t, s.stamp_s, s["velocity_m_s"]) for s in states])
        yaw = np.array(
            [
                math.remainder(float(np.interp(t, s.stamp_s, y)), 2.0 * math.pi)
                for s, y in zip(states, yaws, strict=True)
            ]
        )
        norm = np.array([np.interp(t, f.stamp_s, f["norm_n"]) for f in forces])
        if payload is not None:
            payload_pos = _interp_columns(t, payload.stamp_s, payload["position_m"])
            payload_vel = _interp_columns(t, payload.stamp_s, payload["velocity_m_s"])
        else:
            payload_pos, payload_vel = pos.mean(axis=0), vel.mean(axis=0)
        new_scans = []
        for vehicle_scans in scans:
            due = [
                scan
                for stamp, scan in vehicle_scans
                if previous_t + STAMP_TOLERANCE_S < stamp <= t + STAMP_TOLERANCE_S
            ]
            new_scans.append((due[-1].range_m, due[-1].azimuth_rad, due[-1].elevation_rad) if due else None)
        exact += all(np.any(np.abs(s.stamp_s - t) < STAMP_TOLERANCE_S) for s in states)
        v_c, _ = controller.update(
            float(t),
            pos,
            vel,
            yaw,
            payload_pos,
            payload_vel,
            norm,
            new_scans if any(s is not None for s in new_scans) else None,
        )
        replayed[k] = v_c
        previous_t = t
    diff = np.abs(replayed - recorded)
    worst = np.unravel_index(int(np.argmax(diff)), diff.shape) if diff.size else (0, 0, 0)
    return ControllerCheck(
        times_s=times,
        v_c_recorded=recorded,
        v_c_replayed=replayed,
        max_abs_diff=float(diff.max()) if diff.size else 0.0,
        worst_time_s=float(times[worst[0]]) if diff.size else math.nan,
        worst_vehicle=int(worst[1]) + 1,
        worst_component=int(worst[2]),
        exact_inputs=int(exact),
    )


def _has_stamp(stamps_s: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Which of the times ``t_s`` (k,) [s] are among the sorted ``stamps_s`` [s]."""
    at = np.clip(np.searchsorted(stamps_s, t_s - STAMP_TOLERANCE_S), 0, max(len(stamps_s) - 1, 0))
    return np.abs(stamps_s[at] - t_s) < STAMP_TOLERANCE_S if len(stamps_s) else np.zeros(len(t_s), bool)


def _require_exact_inputs(
    bag_dir: Path | str,
    ticks_s: np.ndarray,
    states: list[TopicSeries],
    scans: list[TopicSeries | None],
    scenario: Scenario,
) -> None:
    """InexactInputsError unless every vehicle's state has a sample at every controller tick
    (the first excepted: the embedded runner records no state at t = 0) and no scan is missing."""
    needed = ticks_s[ticks_s > ticks_s[0]] if len(ticks_s) else ticks_s
    missing = sum(int(np.count_nonzero(~_has_stamp(s.stamp_s, needed))) for s in states)
    fix = (
        f"record.states_hz = adaptation.rate_hz ({scenario.rates.adaptation_hz:g}) and record.scans_hz ="
        f" lidar.rate_hz ({scenario.lidar.rate_hz:g}), or check a bag of `nsb-transport launch`"
    )
    if missing:
        raise InexactInputsError(
            f"bag {bag_dir}: the controller check needs every vehicle's state at every controller tick;"
            f" {missing} of {len(needed) * len(states)} are not recorded (record.states_hz"
            f" {scenario.record.states_hz:g} Hz): record with {fix}"
        )
    period_s = 1.0 / scenario.lidar.rate_hz
    for series in scans:
        if series is not None and len(series) > 1 and np.diff(series.stamp_s).max() > 1.5 * period_s:
            raise InexactInputsError(
                f"bag {bag_dir}: the controller check needs every LiDAR scan; this bag keeps one in"
                f" {round(float(np.diff(series.stamp_s).max()) / period_s)} (record.scans_hz"
                f" {scenario.record.scans_hz:g} Hz): record with {fix}"
            )


def bag_topics(bag_dir: Path | str) -> dict[str, str]:
    """Topic -> message type name of the rosbag2 bag ``bag_dir``. BagNotFoundError without a
    bag there, CorruptBagError when its metadata or MCAP file cannot be opened,
    OldBagLayoutError for a bag of the old messages."""
    path = Path(bag_dir)
    if not (path / "metadata.yaml").is_file():
        raise BagNotFoundError(f"no rosbag2 bag at {path}: metadata.yaml missing")
    try:
        with Reader(path) as reader:
            present = {c.topic: c.msgtype for c in reader.connections}
    except (ReaderError, OSError, ValueError, KeyError) as exc:
        raise CorruptBagError(f"cannot read bag {path}: {exc}") from exc
    refuse_old_layout(path, present.values())
    return present


def _read_inputs(bag_dir: Path | str, n_vehicles: int) -> dict[str, TopicSeries]:
    """The topics the check needs (topic -> TopicSeries); the payload and scans are optional."""
    present = bag_topics(bag_dir)
    wanted = []
    for i in range(1, n_vehicles + 1):
        wanted += [f"/uav{i}/cmd_vel", f"/uav{i}/state_compact", f"/uav{i}/cable_force_reading"]
    missing = [t for t in wanted if t not in present]
    if missing:
        raise TopicNotFoundError(
            f"bag {bag_dir} lacks topics the controller check needs: {missing}; it has {sorted(present)}"
        )
    optional = ["/payload/state", *(f"/uav{i}/lidar/points" for i in range(1, n_vehicles + 1))]
    return dict(read_run(bag_dir, topics=wanted + [t for t in optional if t in present]))
