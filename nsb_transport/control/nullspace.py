"""Null-space-based composition of prioritised tasks (Section V, eqs. 12-15).

Velocities are in q-dot units: [m/s] for positions, [rad/s] for headings.
"""

from __future__ import annotations

import numpy as np

# Singular values below this fraction of the largest are rank deficiency, not small gains.
RANK_TOLERANCE = 1e-12


def pseudo_inverse(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares pseudo-inverse (c, r) of ``jacobian`` (r, c) (12):
    J^T (J J^T + lambda^2 I)^-1, i.e. sigma / (sigma^2 + lambda^2) on each singular value.

    ``damping`` lambda >= 0 (the Jacobian's unit): the gain along any direction is at most
    1 / (2 lambda), so nearly rank-deficient Jacobians (collinear vehicles in task 1) give
    bounded commands, and it is continuous in J (a row scaled toward 0 fades out). 0 gives the
    Moore-Penrose inverse. An empty Jacobian (0 rows) gives an empty (c, 0) pseudo-inverse.
    """
    rows, cols = jacobian.shape
    if rows == 0:
        return np.zeros((cols, 0))
    u, sigma, vt = np.linalg.svd(jacobian, full_matrices=False)
    inverse_sigma = np.zeros_like(sigma)
    kept = sigma > RANK_TOLERANCE * sigma[0]
    inverse_sigma[kept] = sigma[kept] / (sigma[kept] ** 2 + damping**2)
    return (vt.T * inverse_sigma) @ u.T


def null_space_projector(jacobian: np.ndarray, jacobian_pinv: np.ndarray) -> np.ndarray:
    """I - J^+ J (c, c) of (12): the projector onto the null space of J (r, c), exact for the
    Moore-Penrose J^+ (a damped J^+ leaves lambda^2 / (sigma^2 + lambda^2) of each task
    direction). An empty J gives the identity."""
    cols = jacobian.shape[1]
    return np.eye(cols) - jacobian_pinv @ jacobian


def task1_velocity(
    jacobian_pinv: np.ndarray, distance_gain_1_s: float, distance_error_m: np.ndarray
) -> np.ndarray:
    """v_c^(1) = J_1^+ K_d d~ (4n,) of (15); K_d a scalar gain [1/s], d~ (m,) [m] of the active
    pairs (rows of J_1 and d~ weighted alike, ``tasks.task1_activation``)."""
    return jacobian_pinv @ (distance_gain_1_s * np.asarray(distance_error_m, dtype=float))


def task2_velocity(jacobian_pinv: np.ndarray, demand: np.ndarray) -> np.ndarray:
    """v_c^(2) = J_2^+ demand (4n,) of (14); demand (4n+3,) = [relative rates, payload rate,
    heading rates]."""
    return jacobian_pinv @ demand


def compose(
    v_task1: np.ndarray, jacobian1: np.ndarray, jacobian1_pinv: np.ndarray, v_task2: np.ndarray
) -> np.ndarray:
    """v_c = v_c^(1) + (I - J_1^+ J_1) v_c^(2) (4n,) of (13)."""
    return v_task1 + v_task2 - jacobian1_pinv @ (jacobian1 @ v_task2)


def saturate(v_c: np.ndarray, speed_limit_m_s: float, yaw_rate_limit_rad_s: float) -> np.ndarray:
    """v_c (n, 4) bounded: if a vehicle's translational speed exceeds ``speed_limit_m_s`` [m/s]
    the whole fleet's translational commands are scaled by one factor (every direction and the
    tasks' ratios kept); psi-dot clipped to +-``yaw_rate_limit_rad_s`` [rad/s] per vehicle."""
    bounded = np.array(v_c, dtype=float)
    fastest = float(np.max(np.linalg.norm(bounded[:, :3], axis=1)))
    if fastest > speed_limit_m_s:
        bounded[:, :3] *= speed_limit_m_s / fastest
    bounded[:, 3] = np.clip(bounded[:, 3], -yaw_rate_limit_rad_s, yaw_rate_limit_rad_s)
    return bounded
