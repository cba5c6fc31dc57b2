"""Task variables and their Jacobians (Section III), for n vehicles.

Configuration q = [x_1, y_1, z_1, psi_1, ..., x_n, y_n, z_n, psi_n] (4n,): ENU positions [m] and
headings [rad] from +x counter-clockwise. Task rates are J q-dot with q-dot in [m/s] and [rad/s].
"""

from __future__ import annotations

import numpy as np

# Block Delta of (1): picks [x, y, z] out of a vehicle's [x, y, z, psi].
_DELTA = np.hstack((np.eye(3), np.zeros((3, 1))))


def configuration(vehicle_pos_m: np.ndarray, vehicle_yaw_rad: np.ndarray) -> np.ndarray:
    """q (4n,) from positions (n, 3) [m] and headings (n,) [rad]."""
    pos = np.asarray(vehicle_pos_m, dtype=float)
    return np.column_stack((pos, np.asarray(vehicle_yaw_rad, dtype=float))).ravel()


def split_configuration(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) [m] and headings (n,) [rad] from q (4n,)."""
    blocks = np.asarray(q, dtype=float).reshape(-1, 4)
    return blocks[:, :3], blocks[:, 3]


def relative_positions(q: np.ndarray) -> np.ndarray:
    """xi_r (3n,) [m]: xi_i - mean position, stacked (Section III-A)."""
    pos, _ = split_configuration(q)
    return (pos - pos.mean(axis=0)).ravel()


def relative_position_jacobian(n_vehicles: int) -> np.ndarray:
    """J_r (3n, 4n) of (1)-(2): blocks (n-1)/n Delta on the diagonal, -1/n Delta elsewhere."""
    n = n_vehicles
    return np.kron(np.eye(n) - np.full((n, n), 1.0 / n), _DELTA)


def payload_position(q: np.ndarray, h_m: np.ndarray) -> np.ndarray:
    """xi_l (3,) [m] = mean position - h (Section III-B); h (3,) [m]."""
    pos, _ = split_configuration(q)
    return pos.mean(axis=0) - np.asarray(h_m, dtype=float)


def payload_jacobian(n_vehicles: int) -> np.ndarray:
    """J_l (3, 4n) of (3): (1/n) [Delta ... Delta]."""
    return np.kron(np.full((1, n_vehicles), 1.0 / n_vehicles), _DELTA)


def vehicle_pairs(n_vehicles: int) -> np.ndarray:
    """All pairs (i, j), i < j, in the order of (5): (n(n-1)/2, 2) int."""
    i, j = np.triu_indices(n_vehicles, k=1)
    return np.column_stack((i, j))


def xy_distances(q: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """d_ij = ||xi_i,xy - xi_j,xy|| [m] for the given pairs (m, 2) -> (m,) (Section III-C)."""
    pos, _ = split_configuration(q)
    return np.linalg.norm(pos[pairs[:, 0], :2] - pos[pairs[:, 1], :2], axis=1)


def distance_jacobian(q: np.ndarray, pairs: np.ndarray, coincident_distance_m: float = 1e-9) -> np.ndarray:
    """J_d (m, 4n) of (4)-(5) for the given pairs (m, 2); only the x-y columns of i and j are
    non-zero (the 0_{2x...} padding of (4) is for the 4-column layout, see paper-notes).

    Where d_ij < ``coincident_distance_m`` [m] the gradient is undefined; the row then uses the
    unit x direction (a one-sided derivative), which keeps task 1 able to separate the pair.
    """
    pos, _ = split_configuration(q)
    n = pos.shape[0]
    jac = np.zeros((len(pairs), 4 * n))
    delta = pos[pairs[:, 0], :2] - pos[pairs[:, 1], :2]
    dist = np.linalg.norm(delta, axis=1)
    coincident = dist < coincident_distance_m
    unit = np.where(
        coincident[:, None], np.array([1.0, 0.0]), delta / np.where(coincident, 1.0, dist)[:, None]
    )
    rows = np.arange(len(pairs))
    for axis in range(2):
        jac[rows, 4 * pairs[:, 0] + axis] = unit[:, axis]
        jac[rows, 4 * pairs[:, 1] + axis] = -unit[:, axis]
    return jac


def task1_activation(distance_m: np.ndarray, distance_min_m: float, band_m: float) -> np.ndarray:
    """Weights (m,) of task 1's rows (15) for pair distances (m,) [m]: 1 at and below d_min, 0
    from d_min + band [m], the C1 smooth step u^2 (3 - 2u) between (u the depth into the band), so
    a pair's row fades in continuously instead of switching on at d_min."""
    u = np.clip((distance_min_m + band_m - np.asarray(distance_m, dtype=float)) / band_m, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def headings(q: np.ndarray) -> np.ndarray:
    """psi (n,) [rad] (Section III-D)."""
    return split_configuration(q)[1].copy()


def heading_jacobian(n_vehicles: int) -> np.ndarray:
    """J_psi (n, 4n) of (6): a 1 in the psi column of each vehicle."""
    return np.kron(np.eye(n_vehicles), np.array([[0.0, 0.0, 0.0, 1.0]]))


def task2_jacobian(n_vehicles: int) -> np.ndarray:
    """J_2 = [J_r; J_l; J_psi] ((4n+3), 4n) of (14); constant, full column rank 4n."""
    return np.vstack(
        (
            relative_position_jacobian(n_vehicles),
            payload_jacobian(n_vehicles),
            heading_jacobian(n_vehicles),
        )
    )
