"""Library values <-> rclpy messages of the node graph (ENU world frame, FLU body axes, SI units).

Every field the embedded loop computes in float64 crosses the graph in float64, so a node gets
the very numbers of the embedded loop: positions, velocities, body rates, the Euler angles of
``VehicleState`` (``HelicopterState.roll_rad`` ...), cable forces, servo commands, v_c, and the
LiDAR ranges and angles (the PointCloud2 carries them twice: float32 ``range``, ``azimuth``,
``elevation`` as the embedded bag has them, for viewers and ``nsb_transport.bag.decode_scan``,
and float64 ``range_f64``, ``azimuth_f64``, ``elevation_f64`` for the controller). Stamps are
integer nanoseconds of sim time (``stamp_ns``).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from nsb_transport_msgs.msg import CableForce, ControllerStatus, HelicopterState, LockstepTick, ServoCommand
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from nsb_transport.bag.writer import lidar_frame, stamp_ns, vehicle_frame
from nsb_transport.control.adaptation import VehicleState
from nsb_transport.control.controller import ControllerStatus as LibraryStatus

WORLD_FRAME = "world"
NS_PER_S = 1_000_000_000
# PointCloud2 layout: the embedded bag's six float32 fields, then the float64 copies.
CLOUD_FIELDS = (
    ("x", 0, PointField.FLOAT32),
    ("y", 4, PointField.FLOAT32),
    ("z", 8, PointField.FLOAT32),
    ("range", 12, PointField.FLOAT32),
    ("azimuth", 16, PointField.FLOAT32),
    ("elevation", 20, PointField.FLOAT32),
    ("range_f64", 24, PointField.FLOAT64),
    ("azimuth_f64", 32, PointField.FLOAT64),
    ("elevation_f64", 40, PointField.FLOAT64),
)
CLOUD_POINT_STEP = 48
_CLOUD_DTYPE = np.dtype(
    {
        "names": [name for name, _, _ in CLOUD_FIELDS],
        "formats": ["<f4"] * 6 + ["<f8"] * 3,
        "offsets": [offset for _, offset, _ in CLOUD_FIELDS],
        "itemsize": CLOUD_POINT_STEP,
    }
)

__all__ = ["stamp_ns"]


def to_time(ns: int) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def time_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def header(ns: int, frame_id: str = WORLD_FRAME) -> Header:
    """std_msgs/Header stamped ``ns`` [ns] in ``frame_id``."""
    return Header(stamp=to_time(ns), frame_id=frame_id)


def clock_msg(ns: int) -> Clock:
    """rosgraph_msgs/Clock at ``ns`` [ns]."""
    return Clock(clock=to_time(ns))


def tick_msg(
    ns: int, tick: int, controller_due: bool, scan_ns: int | None, final: bool = False
) -> LockstepTick:
    """The lockstep barrier of period ``tick`` starting at ``ns``; ``scan_ns`` the stamp of the
    newest scans or None (``nsb_ros.lockstep``)."""
    return LockstepTick(
        header=header(ns),
        tick=tick,
        controller_due=controller_due,
        has_scans=scan_ns is not None,
        scan_stamp=to_time(scan_ns or 0),
        final=final,
    )


def helicopter_state_msg(
    ns: int,
    pos_enu: np.ndarray,
    vel_enu: np.ndarray,
    quat_wxyz_enu_flu: np.ndarray,
    rates_flu: np.ndarray,
    rotor_speed_rad_s: float,
    flap_a1_rad: float,
    flap_b1_rad: float,
    euler_flu_enu_rad: tuple[float, float, float],
) -> HelicopterState:
    """HelicopterState: position [m], velocity [m/s] (ENU), attitude (scalar-first, FLU -> ENU),
    body rates [rad/s, FLU], rotor speed [rad/s], flaps a1, b1 [rad], and the (roll, pitch, yaw)
    [rad] of ``VehicleState``."""
    m = HelicopterState(header=header(ns))
    m.position.x, m.position.y, m.position.z = (float(v) for v in pos_enu)
    m.velocity.x, m.velocity.y, m.velocity.z = (float(v) for v in vel_enu)
    q = m.orientation
    q.w, q.x, q.y, q.z = (float(v) for v in quat_wxyz_enu_flu)
    m.body_rates.x, m.body_rates.y, m.body_rates.z = (float(v) for v in rates_flu)
    m.rotor_speed_rad_s = float(rotor_speed_rad_s)
    m.flap_a1_rad = float(flap_a1_rad)
    m.flap_b1_rad = float(flap_b1_rad)
    m.roll_rad, m.pitch_rad, m.yaw_rad = (float(v) for v in euler_flu_enu_rad)
    return m


def vehicle_state(m: HelicopterState) -> VehicleState:
    """The adaptation stage's ``VehicleState`` of a HelicopterState."""
    return VehicleState(
        position_m=(m.position.x, m.position.y, m.position.z),
        velocity_m_s=(m.velocity.x, m.velocity.y, m.velocity.z),
        roll_rad=m.roll_rad,
        pitch_rad=m.pitch_rad,
        yaw_rad=m.yaw_rad,
        body_rates_rad_s=(m.body_rates.x, m.body_rates.y, m.body_rates.z),
        rotor_speed_rad_s=m.rotor_speed_rad_s,
    )


def servo_msg(ns: int, i: int, cmd5: np.ndarray, mode: int) -> ServoCommand:
    """ServoCommand of vehicle ``i`` (from 1): [collective, lon, lat, tail [rad], rotor-speed
    reference [rad/s] or throttle [-]] and its ``mode``."""
    c = [float(v) for v in cmd5]
    return ServoCommand(
        header=header(ns, vehicle_frame(i)),
        collective_rad=c[0],
        lon_cyclic_rad=c[1],
        lat_cyclic_rad=c[2],
        tail_pitch_rad=c[3],
        throttle_or_rotor_speed=c[4],
        mode=mode,
    )


def servo_array(m: ServoCommand) -> np.ndarray:
    """The five commands (5,) of a ServoCommand."""
    return np.array(
        [m.collective_rad, m.lon_cyclic_rad, m.lat_cyclic_rad, m.tail_pitch_rad, m.throttle_or_rotor_speed]
    )


def cmd_vel_msg(ns: int, vc4: np.ndarray) -> TwistStamped:
    """TwistStamped (frame world): v_c = [vx, vy, vz [m/s, ENU], yaw rate [rad/s]] as linear
    x, y, z and angular z (the embedded bag's layout)."""
    m = TwistStamped(header=header(ns))
    m.twist.linear.x, m.twist.linear.y, m.twist.linear.z, m.twist.angular.z = (float(v) for v in vc4)
    return m


def cmd_vel_array(m: TwistStamped) -> np.ndarray:
    """v_c (4,) [m/s, m/s, m/s, rad/s] of a TwistStamped."""
    t = m.twist
    return np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.z])


def cable_force_msg(ns: int, force_enu: np.ndarray, norm_n: float, filtered_n: float) -> CableForce:
    """CableForce: force of the cable on its vehicle [N, ENU], its norm and filtered norm [N]."""
    m = CableForce(header=header(ns), norm_n=float(norm_n), filtered_norm_n=float(filtered_n))
    m.force_n.x, m.force_n.y, m.force_n.z = (float(v) for v in force_enu)
    return m


def wrench_msg(ns: int, force_enu: np.ndarray) -> WrenchStamped:
    """WrenchStamped (frame world, zero torque) of a cable force [N, ENU], for viewers."""
    m = WrenchStamped(header=header(ns))
    m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = (float(v) for v in force_enu)
    return m


def _rotate_inverse(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, x, y, z = (float(c) for c in q_wxyz)
    r = np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )
    return r.T @ np.asarray(v, dtype=float)


def vehicle_odometry_msg(
    ns: int,
    i: int,
    pos_enu: np.ndarray,
    quat_wxyz_enu_flu: np.ndarray,
    vel_enu: np.ndarray,
    rates_flu: np.ndarray,
) -> Odometry:
    """nav_msgs/Odometry of vehicle ``i`` (frame world, child uav{i}/base_link); the twist in the
    child frame as Odometry requires (linear = R(q)^T vel_enu)."""
    m = Odometry(header=header(ns), child_frame_id=vehicle_frame(i))
    p = m.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in pos_enu)
    p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z = (float(v) for v in quat_wxyz_enu_flu)
    lin = _rotate_inverse(quat_wxyz_enu_flu, vel_enu)
    t = m.twist.twist
    t.linear.x, t.linear.y, t.linear.z = (float(v) for v in lin)
    t.angular.x, t.angular.y, t.angular.z = (float(v) for v in rates_flu)
    return m


def payload_odometry_msg(ns: int, pos_enu: np.ndarray, vel_enu: np.ndarray) -> Odometry:
    """nav_msgs/Odometry of the payload (frame world, child payload, identity attitude): position
    [m] and velocity [m/s], ENU."""
    m = Odometry(header=header(ns), child_frame_id="payload")
    p = m.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in pos_enu)
    p.orientation.w = 1.0
    t = m.twist.twist
    t.linear.x, t.linear.y, t.linear.z = (float(v) for v in vel_enu)
    return m


def odometry_position_velocity(m: Odometry) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) [m] and twist linear velocity (3,) [m/s] of an Odometry (the world velocity
    for the payload, whose child frame is parallel to world)."""
    p = m.pose.pose.position
    v = m.twist.twist.linear
    return np.array([p.x, p.y, p.z]), np.array([v.x, v.y, v.z])


def cloud_msg(
    ns: int,
    i: int,
    points_sensor: np.ndarray,
    range_m: np.ndarray,
    azimuth_rad: np.ndarray,
    elevation_rad: np.ndarray,
) -> PointCloud2:
    """PointCloud2 (frame uav{i}/lidar, unordered, little-endian) of one scan: x, y, z [m] in the
    sensor frame, range [m], azimuth, elevation [rad] as float32, and the last three as float64."""
    count = len(range_m)
    table = np.zeros(count, dtype=_CLOUD_DTYPE)
    points = np.asarray(points_sensor, dtype=float).reshape(count, 3)
    for k, axis in enumerate("xyz"):
        table[axis] = points[:, k]
    for name, values in (("range", range_m), ("azimuth", azimuth_rad), ("elevation", elevation_rad)):
        table[name] = values
        table[f"{name}_f64"] = values
    return PointCloud2(
        header=header(ns, lidar_frame(i)),
        height=1,
        width=count,
        fields=[PointField(name=n, offset=o, datatype=d, count=1) for n, o, d in CLOUD_FIELDS],
        is_bigendian=False,
        point_step=CLOUD_POINT_STEP,
        row_step=CLOUD_POINT_STEP * count,
        data=table.tobytes(),
        is_dense=True,
    )


def cloud_scan(m: PointCloud2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range [m], azimuth [rad], elevation [rad]) float64 arrays (k,) of a cloud from
    ``cloud_msg``; ValueError for another layout."""
    offsets = {f.name: (f.offset, f.datatype) for f in m.fields}
    for name, offset, datatype in CLOUD_FIELDS[6:]:
        if offsets.get(name) != (offset, datatype) or m.point_step != CLOUD_POINT_STEP or m.is_bigendian:
            raise ValueError(
                f"point cloud in {m.header.frame_id} lacks the float64 field {name} of cloud_msg"
            )
    table = np.frombuffer(bytes(m.data), dtype=_CLOUD_DTYPE, count=m.width * m.height)
    return (
        table["range_f64"].astype(float),
        table["azimuth_f64"].astype(float),
        table["elevation_f64"].astype(float),
    )


def status_msg(ns: int, status: LibraryStatus) -> ControllerStatus:
    """/controller/status of one controller update, as the embedded runner records it: vehicle
    numbers from 1, min_distance_m the smallest pair distance [m] (inf for one vehicle)."""
    obstacle = np.flatnonzero(np.any(status.fictitious_force_world != 0.0, axis=1)) + 1
    return ControllerStatus(
        header=header(ns),
        path_error_m=float(status.path_error_m),
        formation_error_m=np.asarray(status.formation_error_m, dtype=np.float64),
        s_m=float(status.s_m),
        nu_m_s=float(status.speed_m_s),
        load_share=np.asarray(status.measured_shares, dtype=np.float64),
        load_share_target=np.asarray(status.load_shares, dtype=np.float64),
        active_pairs=(np.asarray(status.active_pairs, dtype=np.int64).reshape(-1) + 1).astype(np.uint32),
        min_distance_m=float(status.pair_distance_m.min()) if status.pair_distance_m.size else math.inf,
        obstacle_active_vehicles=obstacle.astype(np.uint32),
        min_obstacle_distance_m=math.inf,
    )


def status_metrics_view(m: ControllerStatus, n_vehicles: int) -> SimpleNamespace:
    """What ``RunMetrics.on_controller`` reads, from a status message: the smallest pair distance
    stands for all pairs and a unit fictitious force marks each vehicle with an active obstacle
    task (the metrics use only the minimum and whether a force is non-zero)."""
    force = np.zeros((n_vehicles, 3))
    for vehicle in m.obstacle_active_vehicles:
        force[int(vehicle) - 1, 0] = 1.0
    return SimpleNamespace(
        path_error_m=m.path_error_m,
        formation_error_m=np.asarray(m.formation_error_m, dtype=float),
        measured_shares=np.asarray(m.load_share, dtype=float),
        load_shares=np.asarray(m.load_share_target, dtype=float),
        pair_distance_m=np.array([m.min_distance_m]) if math.isfinite(m.min_distance_m) else np.zeros(0),
        fictitious_force_world=force,
    )
