"""Frame conversions between the ENU world / FLU body frames and the NED / FRD frames of the
X-Cell model.

Quaternions are scalar-first ``[w, x, y, z]`` arrays and rotate body vectors into the navigation
frame: ``v_nav = R(q) v_body``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Rotation from NED to ENU (and back: the matrix is its own inverse).
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@njit(cache=True)
def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """Vector (3,) in NED -> the same vector in ENU (any unit)."""
    return np.array([v[1], v[0], -v[2]])


@njit(cache=True)
def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """Vector (3,) in ENU -> the same vector in NED (any unit)."""
    return np.array([v[1], v[0], -v[2]])


@njit(cache=True)
def yaw_ned_to_enu(psi_ned_rad: float) -> float:
    """Heading from north, clockwise [rad] -> heading from east, counter-clockwise [rad],
    wrapped to (-pi, pi]."""
    return wrap_angle(0.5 * math.pi - psi_ned_rad)


@njit(cache=True)
def yaw_enu_to_ned(psi_enu_rad: float) -> float:
    """Heading from east, counter-clockwise [rad] -> heading from north, clockwise [rad]."""
    return wrap_angle(0.5 * math.pi - psi_enu_rad)


@njit(cache=True)
def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi] [rad]."""
    return angle_rad - 2.0 * math.pi * math.ceil((angle_rad - math.pi) / (2.0 * math.pi))


@njit(cache=True)
def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternion (4,) -> rotation matrix (3, 3), body to navigation frame."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


@njit(cache=True)
def euler_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Z-Y-X Euler angles [rad] -> scalar-first quaternion (4,)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


@njit(cache=True)
def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Scalar-first quaternion (4,) -> Z-Y-X Euler angles [roll, pitch, yaw] [rad]."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    s = min(1.0, max(-1.0, s))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


@njit(cache=True)
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of scalar-first quaternions (4,)."""
    return np.array(
        [
            a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
        ]
    )


def euler_flu_enu(euler_ned_frd: np.ndarray, yaw_enu_rad: np.ndarray | float) -> np.ndarray:
    """Z-Y-X Euler angles (..., 3) [rad] of the FRD body in NED -> those of the FLU body in ENU,
    the one place the project turns them: roll the same, pitch with its sign turned (about the
    left-pointing body y axis), yaw the ENU heading ``yaw_enu_rad`` (...,) [rad] the caller has
    from the same attitude (the model's own, to the bit; ``yaw_ned_to_enu`` of the NED yaw)."""
    out = np.array(euler_ned_frd, dtype=float)
    out[..., 1] = -out[..., 1]
    out[..., 2] = yaw_enu_rad
    return out


# NED -> ENU is a half turn about (1, 1, 0)/sqrt(2); FLU -> FRD a half turn about x.
_Q_ENU_FROM_NED = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
_Q_FRD_FROM_FLU = np.array([0.0, 1.0, 0.0, 0.0])


@njit(cache=True)
def quat_ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude as FRD body -> NED (4,) -> the same attitude as FLU body -> ENU (4,), with a
    non-negative scalar part."""
    q = quat_multiply(quat_multiply(_Q_ENU_FROM_NED, q_ned_frd), _Q_FRD_FROM_FLU)
    if q[0] < 0.0:
        q = -q
    return q
