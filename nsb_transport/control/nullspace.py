"""Null-space-based composition of prioritised tasks (Section V, eqs. 12-15).

Velocities are in q-dot units: [m/s] for positions, [rad/s] for headings.
"""

from __future__ import annotations

import numpy as np


def pseudo_inverse(jacobian: np.ndarray, singular_value_min: float) -> np.ndarray:
    """Moore-Penrose pseudo-inverse (c, r) of ``jacobian`` (r, c), robust to rank deficiency.

    Singular values below ``singular_value_min`` (absolute, same unit as the Jacobian) are treated
    as zero, so a nearly rank-deficient Jacobian (e.g. collinear vehicles in task 1) never gives
    commands larger than 1/``singular_value_min`` times the demand. An empty Jacobian (0 rows)
    gives an empty (c, 0) pseudo-inverse.
    """
    rows, cols = jacobian.shape
    if rows == 0:
        return np.zeros((cols, 0))
    u, sigma, vt = np.linalg.svd(jacobian, full_matrices=False)
    inverse_sigma = np.zeros_like(sigma)
    kept = sigma >= singular_value_min
    inverse_sigma[kept] = 1.0 / sigma[kept]
    return (vt.T * inverse_sigma) @ u.T


def null_space_projector(jacobian: np.ndarray, jacobian_pinv: np.ndarray) -> np.ndarray:
    """I - J^+ J (c, c) of (12): orthogonal projector onto the null space of J (r, c).
    An empty J gives the identity."""
    cols = jacobian.shape[1]
    return np.eye(cols) - jacobian_pinv @ jacobian


def task1_velocity(
    jacobian_pinv: np.ndarray, distance_gain_1_s: float, distance_error_m: np.ndarray
) -> np.ndarray:
    """v_c^(1) = J_1^+ K_d d~ (4n,) of (15); K_d a scalar gain [1/s], d~ (m,) [m] of the active
    pairs."""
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
