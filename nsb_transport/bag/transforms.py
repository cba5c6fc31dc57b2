"""The run's coordinate frames and their transforms (``tf2_msgs/TFMessage``), ROS-free.

Frame tree (world ENU, bodies FLU as REP 103; vehicles numbered from 1)::

    world ─┬─ uav{i}/base_link ─┬─ uav{i}/gimbal ── uav{i}/lidar
           │                    └─ uav{i}/cable_joint
           └─ payload

- world -> ``uav{i}/base_link``: the vehicle's c.g. and attitude (FLU body -> ENU); /tf.
- ``uav{i}/base_link`` -> ``uav{i}/gimbal``: the LiDAR's gimbal (``sensors/lidar.py``) keeps the
  sensor level with x along the heading, so it turns against the body's roll and pitch: the
  rotation ``conj(q_body) * q_z(yaw)`` at the c.g.; /tf, as it changes with the attitude.
- ``uav{i}/gimbal`` -> ``uav{i}/lidar``: the sensor on the gimbal; the identity, as the model's
  LiDAR origin is the c.g. (``LIDAR_ON_GIMBAL_M``); /tf_static.
- ``uav{i}/base_link`` -> ``uav{i}/cable_joint``: the spherical joint the cable hangs from (the
  offset each vehicle kind's model uses, measured from the testbed); /tf_static.
- world -> ``payload``: the payload's centre, parallel to world (a point mass); /tf.

The messages are packed into per-fleet templates (``FixedLayout``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from rosbags.typesys.store import Typestore

from nsb_transport.bag.types import TF_MESSAGE, FixedLayout, default_message, default_typestore

WORLD_FRAME = "world"
PAYLOAD_FRAME = "payload"
# The LiDAR's origin on its gimbal [m, gimbal axes]: the model casts its beams from the c.g.
LIDAR_ON_GIMBAL_M = (0.0, 0.0, 0.0)
_NS_PER_S = 1_000_000_000


def vehicle_frame(i: int) -> str:
    """Body frame id of vehicle ``i`` (from 1): ``uav{i}/base_link``."""
    return f"uav{i}/base_link"


def gimbal_frame(i: int) -> str:
    """Gimbal frame id of vehicle ``i`` (from 1): ``uav{i}/gimbal`` (level, x along the heading)."""
    return f"uav{i}/gimbal"


def lidar_frame(i: int) -> str:
    """LiDAR frame id of vehicle ``i`` (from 1): ``uav{i}/lidar``, the frame of its clouds."""
    return f"uav{i}/lidar"


def cable_joint_frame(i: int) -> str:
    """Cable joint frame id of vehicle ``i`` (from 1): ``uav{i}/cable_joint``."""
    return f"uav{i}/cable_joint"


def gimbal_rotation(quat_wxyz: Sequence[float], yaw_rad: float) -> tuple[float, float, float, float]:
    """The rotation (w, x, y, z) base_link -> gimbal, conj(q_body) * q_z(yaw), for a body attitude
    ``quat_wxyz`` (FLU -> ENU) and heading ``yaw_rad`` [rad, ENU]."""
    w, x, y, z = quat_wxyz
    c, s = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    # (w, -x, -y, -z) * (c, 0, 0, s)
    return (w * c + z * s, -x * c - y * s, x * s - y * c, w * s - z * c)


def rotate_inverse(quat_wxyz: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """R(q)^T v row by row: world vectors (n, 3) in the body frames of ``quat_wxyz`` (n, 4)."""
    q = np.asarray(quat_wxyz, dtype=float).reshape(-1, 4)
    v = np.asarray(vectors, dtype=float).reshape(-1, 3)
    u = -q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + q[:, :1] * t + np.cross(u, t)


class TransformLayout:
    """A TFMessage of fixed ``(parent, child)`` frame pairs; ``pack`` fills in one stamp for all,
    the translations (k, 3) [m] and rotations (k, 4) (w, x, y, z)."""

    def __init__(self, pairs: Sequence[tuple[str, str]], store: Typestore | None = None) -> None:
        self.store = store or default_typestore()
        self.pairs = tuple(pairs)
        message = default_message(self.store, TF_MESSAGE)
        paths: list[str] = []
        message.transforms = []
        for k, (parent, child) in enumerate(self.pairs):
            transform = default_message(self.store, "geometry_msgs/msg/TransformStamped")
            transform.header.frame_id = parent
            transform.child_frame_id = child
            transform.transform.rotation.w = 1.0
            message.transforms.append(transform)
            prefix = f"transforms[{k}]"
            paths += [f"{prefix}.header.stamp.sec", f"{prefix}.header.stamp.nanosec"]
            paths += [f"{prefix}.transform.translation.{a}" for a in "xyz"]
            paths += [f"{prefix}.transform.rotation.{a}" for a in "xyzw"]
        self.layout = FixedLayout(self.store, TF_MESSAGE, message, paths)

    def pack(self, time_ns: int, translations_m: np.ndarray, rotations_wxyz: np.ndarray) -> bytes:
        """The serialised TFMessage stamped ``time_ns`` [ns]."""
        sec, nanosec = divmod(int(time_ns), _NS_PER_S)
        t = np.asarray(translations_m, dtype=float).reshape(len(self.pairs), 3).tolist()
        r = np.asarray(rotations_wxyz, dtype=float).reshape(len(self.pairs), 4).tolist()
        values: list = []
        for (x, y, z), (qw, qx, qy, qz) in zip(t, r, strict=True):
            values += (sec, nanosec, x, y, z, qx, qy, qz, qw)
        return bytes(self.layout.pack(values))


class FleetTransforms:
    """/tf and /tf_static of a fleet of ``n_vehicles``: ``joint_offsets_flu`` (n, 3) [m] the cable
    joints in their body frames; ``payload``: whether the payload frame exists."""

    def __init__(
        self,
        n_vehicles: int,
        joint_offsets_flu: np.ndarray,
        payload: bool,
        store: Typestore | None = None,
    ) -> None:
        self.n = int(n_vehicles)
        offsets = np.asarray(joint_offsets_flu, dtype=float)
        if offsets.shape != (self.n, 3) or not np.all(np.isfinite(offsets)):
            raise ValueError(
                f"joint_offsets_flu must be finite with shape ({self.n}, 3), got {offsets.shape}"
            )
        self.payload = bool(payload)
        vehicles = range(1, self.n + 1)
        static_pairs = [(gimbal_frame(i), lidar_frame(i)) for i in vehicles]
        static_pairs += [(vehicle_frame(i), cable_joint_frame(i)) for i in vehicles]
        self._static = TransformLayout(static_pairs, store)
        self._static_translations = np.vstack((np.tile(LIDAR_ON_GIMBAL_M, (self.n, 1)), offsets))
        self._static_rotations = np.tile((1.0, 0.0, 0.0, 0.0), (2 * self.n, 1))
        pairs = [(WORLD_FRAME, vehicle_frame(i)) for i in vehicles]
        pairs += [(vehicle_frame(i), gimbal_frame(i)) for i in vehicles]
        if self.payload:
            pairs.append((WORLD_FRAME, PAYLOAD_FRAME))
        self._dynamic = TransformLayout(pairs, store)

    @property
    def static_pairs(self) -> tuple[tuple[str, str], ...]:
        """The (parent, child) frames of /tf_static."""
        return self._static.pairs

    @property
    def dynamic_pairs(self) -> tuple[tuple[str, str], ...]:
        """The (parent, child) frames of /tf."""
        return self._dynamic.pairs

    def static_bytes(self, time_ns: int) -> bytes:
        """/tf_static stamped ``time_ns`` [ns], serialised."""
        return self._static.pack(time_ns, self._static_translations, self._static_rotations)

    def dynamic_bytes(
        self,
        time_ns: int,
        position_enu: np.ndarray,
        quat_wxyz: np.ndarray,
        yaw_rad: np.ndarray,
        payload_enu: np.ndarray | None,
    ) -> bytes:
        """/tf stamped ``time_ns`` [ns], serialised: vehicle positions (n, 3) [m, ENU], attitudes
        (n, 4) (w, x, y, z, FLU -> ENU), headings (n,) [rad, ENU], the payload position (3,) [m].
        Plain floats, no numpy on the way: a handful of numbers a vehicle."""
        sec, nanosec = divmod(int(time_ns), _NS_PER_S)
        positions = np.asarray(position_enu, dtype=float).reshape(self.n, 3).tolist()
        attitudes = np.asarray(quat_wxyz, dtype=float).reshape(self.n, 4).tolist()
        yaws = np.asarray(yaw_rad, dtype=float).reshape(self.n).tolist()
        values: list = []
        for (x, y, z), (qw, qx, qy, qz) in zip(positions, attitudes, strict=True):
            values += (sec, nanosec, x, y, z, qx, qy, qz, qw)
        for q, yaw in zip(attitudes, yaws, strict=True):
            gw, gx, gy, gz = gimbal_rotation(q, yaw)
            values += (sec, nanosec, 0.0, 0.0, 0.0, gx, gy, gz, gw)
        if self.payload:
            values += (
                sec,
                nanosec,
                *np.asarray(payload_enu, dtype=float).reshape(3).tolist(),
                0.0,
                0.0,
                0.0,
                1.0,
            )
        return bytes(self._dynamic.layout.pack(values))
