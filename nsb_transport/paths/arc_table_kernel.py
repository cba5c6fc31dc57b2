"""Numba kernel of the arc-length table of ``ReparameterisedPath``: cubic Hermite interpolation
of positions and unit tangents sampled on a uniform arc-length grid (spacing h [m])."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def evaluate(
    grid_pos: np.ndarray,
    grid_tan: np.ndarray,
    h_m: float,
    s_m: np.ndarray,
    pos_out: np.ndarray,
    tan_out: np.ndarray,
) -> None:
    """Positions (k, 3) [m] and unit tangents (k, 3) at arc lengths s (k,) [m] within the grid."""
    last = grid_pos.shape[0] - 2
    for j in range(s_m.shape[0]):
        x = s_m[j] / h_m
        k = min(max(int(x), 0), last)
        u = x - k
        u2 = u * u
        u3 = u2 * u
        h00 = 2.0 * u3 - 3.0 * u2 + 1.0
        h10 = (u3 - 2.0 * u2 + u) * h_m
        h01 = 3.0 * u2 - 2.0 * u3
        h11 = (u3 - u2) * h_m
        d00 = (6.0 * u2 - 6.0 * u) / h_m
        d10 = 3.0 * u2 - 4.0 * u + 1.0
        d01 = -d00
        d11 = 3.0 * u2 - 2.0 * u
        norm = 0.0
        for a in range(3):
            p0, p1 = grid_pos[k, a], grid_pos[k + 1, a]
            m0, m1 = grid_tan[k, a], grid_tan[k + 1, a]
            pos_out[j, a] = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
            rate = d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1
            tan_out[j, a] = rate
            norm += rate * rate
        norm = math.sqrt(norm)
        for a in range(3):
            tan_out[j, a] /= norm
