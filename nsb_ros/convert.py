"""Library values <-> messages of the node graph (ENU world frame, FLU body axes, SI units).

The fixed-size messages of the high-rate topics (VehicleState, ActuatorCommand, CableForce,
TwistStamped, Odometry, WrenchStamped, Clock) are built as CDR bytes (``nsb_ros.wire``,
``*_bytes``) and read from the raw bytes of their subscriptions (``wire.Codec.unpack`` gives
the values, the functions here turn them into library values); the variable-size ones
(PointCloud2, ControllerStatus, LockstepTick) stay rclpy messages.

Every field the embedded loop computes in float64 crosses the graph in float64, so a node gets
the very numbers of the embedded loop: positions, velocities, body rates, the Euler angles of
``vehicles.adaptation.VehicleState`` (``VehicleState.roll_rad`` ...), cable forces, actuator
commands, v_c, and the
LiDAR ranges and angles (the PointCloud2 of ``nsb_transport.bag.clouds``, byte for byte the
embedded bag's: x, y, z float32 for viewers, range, azimuth, elevation float64). Stamps are
integer nanoseconds of sim time (``stamp_ns``). The project's messages carry the run id
(``run_id``), the vehicle ones the vehicle's kind (``wire``: the codecs check both).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from nsb_transport_msgs.msg import ActuatorCommand, CableForce, ControllerStatus, LockstepTick, VehicleState
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from nsb_ros import wire
from nsb_transport.bag.clouds import CLOUD_DTYPE, CLOUD_FIELDS, CLOUD_POINT_STEP, ScanClouds
from nsb_transport.bag.types import default_typestore
from nsb_transport.bag.writer import _rotate_inverse as rotate_inverse  # the bag's, to the bit
from nsb_transport.bag.writer import stamp_ns
from nsb_transport.control.controller import ControllerStatus as LibraryStatus
from nsb_transport.vehicles.adaptation import VehicleState as AdaptationInput

WORLD_FRAME = "world"
NS_PER_S = 1_000_000_000
# The message classes, for subscriptions and publishers (the bytes go to them).
__all__ = [
    "ActuatorCommand",
    "CableForce",
    "Clock",
    "ControllerStatus",
    "LockstepTick",
    "Odometry",
    "PointCloud2",
    "TwistStamped",
    "VehicleState",
    "WrenchStamped",
    "stamp_ns",
]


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


def clock_bytes(ns: int) -> bytes:
    """rosgraph_msgs/Clock at ``ns`` [ns], serialised."""
    return wire.clock().pack(wire.stamp_values(ns))


def tick_msg(
    ns: int, tick: int, controller_due: bool, scan_ns: int | None, final: bool = False, run_id: str = ""
) -> LockstepTick:
    """The lockstep marker of period ``tick`` starting at ``ns`` of run ``run_id``; ``scan_ns``
    the stamp of the newest scans or None (``nsb_ros.lockstep``)."""
    return LockstepTick(
        header=header(ns),
        run_id=run_id,
        tick=tick,
        controller_due=controller_due,
        has_scans=scan_ns is not None,
        scan_stamp=to_time(scan_ns or 0),
        final=final,
    )


# VehicleState values after the stamp (``wire.vehicle_state``): where each field starts.
S_POS, S_VEL, S_QUAT_XYZW, S_RATES, S_ROTOR, S_A1, S_B1, S_ROLL, S_PITCH, S_YAW = (
    2, 5, 8, 12, 15, 16, 17, 18, 19, 20
)  # fmt: skip


def vehicle_state_bytes(
    codec: wire.Codec,
    ns: int,
    pos_enu: Sequence[float],
    vel_enu: Sequence[float],
    quat_wxyz_enu_flu: Sequence[float],
    rates_flu: Sequence[float],
    rotor_speed_rad_s: float,
    flap_a1_rad: float,
    flap_b1_rad: float,
    euler_flu_enu_rad: Sequence[float],
) -> bytes:
    """VehicleState of ``codec`` (``wire.vehicle_state``: kind, run id), serialised: position
    [m], velocity [m/s] (ENU), attitude (scalar-first, FLU -> ENU), body rates [rad/s, FLU],
    rotor speed [rad/s], flaps a1, b1 [rad], and the (roll, pitch, yaw) [rad] the adaptation
    stage reads."""
    w, x, y, z = quat_wxyz_enu_flu
    return codec.pack(
        (*wire.stamp_values(ns), *pos_enu, *vel_enu, x, y, z, w, *rates_flu,
         rotor_speed_rad_s, flap_a1_rad, flap_b1_rad, *euler_flu_enu_rad)
    )  # fmt: skip


def adaptation_input(values: Sequence) -> AdaptationInput:
    """The adaptation stage's ``vehicles.adaptation.VehicleState`` of unpacked VehicleState
    values."""
    return AdaptationInput(
        position_m=values[S_POS : S_POS + 3],
        velocity_m_s=values[S_VEL : S_VEL + 3],
        roll_rad=values[S_ROLL],
        pitch_rad=values[S_PITCH],
        yaw_rad=values[S_YAW],
        body_rates_rad_s=values[S_RATES : S_RATES + 3],
        rotor_speed_rad_s=values[S_ROTOR],
    )


def actuator_bytes(codec: wire.Codec, ns: int, command: Sequence[float]) -> bytes:
    """ActuatorCommand of ``codec`` (``wire.actuator_command``: vehicle, kind, run id),
    serialised: the kind's commands in its order (ActuatorCommand.msg)."""
    return codec.pack((*wire.stamp_values(ns), *command))


def actuator_array(values: Sequence) -> np.ndarray:
    """The commands (the kind's command_size,) of unpacked ActuatorCommand values."""
    return np.array(values[2:])


def cmd_vel_bytes(ns: int, vc4: Sequence[float]) -> bytes:
    """TwistStamped (frame world), serialised: v_c = [vx, vy, vz [m/s, ENU], yaw rate [rad/s]]
    as linear x, y, z and angular z (the embedded bag's layout)."""
    vx, vy, vz, yaw_rate = vc4
    return wire.twist_stamped().pack((*wire.stamp_values(ns), vx, vy, vz, 0.0, 0.0, yaw_rate))


def cmd_vel_array(values: Sequence) -> np.ndarray:
    """v_c (4,) [m/s, m/s, m/s, rad/s] of unpacked TwistStamped values."""
    return np.array((values[2], values[3], values[4], values[7]))


def cable_force_bytes(
    ns: int, force_enu: Sequence[float], norm_n: float, filtered_n: float, run_id: str = ""
) -> bytes:
    """CableForce of run ``run_id``, serialised: force of the cable on its vehicle [N, ENU], its
    norm and filtered norm [N]."""
    return wire.cable_force(run_id).pack((*wire.stamp_values(ns), *force_enu, norm_n, filtered_n))


def wrench_bytes(ns: int, force_enu: Sequence[float]) -> bytes:
    """WrenchStamped (frame world, zero torque) of a cable force [N, ENU], serialised."""
    return wire.wrench_stamped().pack((*wire.stamp_values(ns), *force_enu, 0.0, 0.0, 0.0))


def vehicle_odometry_bytes(
    ns: int,
    i: int,
    pos_enu: Sequence[float],
    quat_wxyz_enu_flu: Sequence[float],
    vel_enu: Sequence[float],
    rates_flu: Sequence[float],
) -> bytes:
    """nav_msgs/Odometry of vehicle ``i`` (frame world, child uav{i}/base_link), serialised; the
    twist in the child frame as Odometry requires (linear = R(q)^T vel_enu)."""
    w, x, y, z = quat_wxyz_enu_flu
    lin = rotate_inverse(quat_wxyz_enu_flu, vel_enu)
    return wire.vehicle_odometry(i).pack((*wire.stamp_values(ns), *pos_enu, x, y, z, w, *lin, *rates_flu))


def payload_odometry_bytes(ns: int, pos_enu: Sequence[float], vel_enu: Sequence[float]) -> bytes:
    """nav_msgs/Odometry of the payload (frame world, child payload, identity attitude),
    serialised: position [m] and velocity [m/s], ENU."""
    return wire.payload_odometry().pack(
        (*wire.stamp_values(ns), *pos_enu, 0.0, 0.0, 0.0, 1.0, *vel_enu, 0.0, 0.0, 0.0)
    )


def payload_position_velocity(values: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) [m] and velocity (3,) [m/s] of unpacked payload Odometry values (its child
    frame is parallel to world)."""
    return np.array(values[2:5]), np.array(values[9:12])


def cloud_bytes(
    ns: int,
    i: int,
    points_sensor: np.ndarray,
    range_m: np.ndarray,
    azimuth_rad: np.ndarray,
    elevation_rad: np.ndarray,
) -> bytes:
    """PointCloud2 (frame uav{i}/lidar, unordered, little-endian) of one scan, serialised as the
    embedded bag writes it (``nsb_transport.bag.clouds``: x, y, z [m] float32 in the sensor
    frame, range [m], azimuth, elevation [rad] float64; ~15 us, rclpy takes ~1 ms)."""
    return _clouds().pack(ns, i, points_sensor, range_m, azimuth_rad, elevation_rad)


@functools.cache
def _clouds() -> ScanClouds:
    return ScanClouds(default_typestore())


def cloud_scan(m: PointCloud2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range [m], azimuth [rad], elevation [rad]) float64 arrays (k,) of a cloud of
    ``cloud_bytes``; ValueError for another layout."""
    offsets = {f.name: (f.offset, f.datatype) for f in m.fields}
    for name, offset, datatype in CLOUD_FIELDS[3:]:
        if offsets.get(name) != (offset, datatype) or m.point_step != CLOUD_POINT_STEP or m.is_bigendian:
            raise ValueError(f"point cloud in {m.header.frame_id} lacks the float64 {name} of cloud_bytes")
    table = np.frombuffer(bytes(m.data), dtype=CLOUD_DTYPE, count=m.width * m.height)
    return (
        table["range"].astype(float),
        table["azimuth"].astype(float),
        table["elevation"].astype(float),
    )


def status_msg(ns: int, status: LibraryStatus, run_id: str = "") -> ControllerStatus:
    """/controller/status of one controller update of run ``run_id``, as the embedded runner
    records it: vehicle numbers from 1, min_distance_m the smallest pair distance [m] (inf for
    one vehicle)."""
    obstacle = np.flatnonzero(np.any(status.fictitious_force_world != 0.0, axis=1)) + 1
    return ControllerStatus(
        header=header(ns),
        run_id=run_id,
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
    task (the metrics use only the minimum and whether a force is non-zero); the path offset (10)
    is zero, as it is non-zero only with some force."""
    force = np.zeros((n_vehicles, 3))
    for vehicle in m.obstacle_active_vehicles:
        force[int(vehicle) - 1, 0] = 1.0
    return SimpleNamespace(
        path_error_m=m.path_error_m,
        formation_error_m=np.asarray(m.formation_error_m, dtype=float),
        measured_shares=np.asarray(m.load_share, dtype=float),
        load_shares=np.asarray(m.load_share_target, dtype=float),
        pair_distance_m=np.array([m.min_distance_m]) if math.isfinite(m.min_distance_m) else np.zeros(0),
        path_offset_m=np.zeros(3),
        fictitious_force_world=force,
    )
