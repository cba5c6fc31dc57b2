"""Numba kernels for the world queries: signed distances to boxes and vertical cylinders.

Packed layouts (world ENU, metres):
- box row (6,): ``[x_min, y_min, z_min, x_max, y_max, z_max]``
- cylinder row (5,): ``[center_x, center_y, radius, z_min, z_max]`` (vertical axis, flat caps)

All distances are exact Euclidean signed distances [m]: positive outside, zero on the surface,
negative inside (minus the distance to the nearest surface point).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def box_signed_distance(px: float, py: float, pz: float, box: np.ndarray) -> float:
    """Signed distance [m] from the point (px, py, pz) [m] to an axis-aligned box row (6,)."""
    qx = abs(px - 0.5 * (box[0] + box[3])) - 0.5 * (box[3] - box[0])
    qy = abs(py - 0.5 * (box[1] + box[4])) - 0.5 * (box[4] - box[1])
    qz = abs(pz - 0.5 * (box[2] + box[5])) - 0.5 * (box[5] - box[2])
    ox = max(qx, 0.0)
    oy = max(qy, 0.0)
    oz = max(qz, 0.0)
    # Outside: distance to the nearest face, edge or corner; inside: the nearest face (negative).
    return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)


@njit(cache=True)
def cylinder_signed_distance(px: float, py: float, pz: float, cylinder: np.ndarray) -> float:
    """Signed distance [m] from the point (px, py, pz) [m] to a vertical cylinder row (5,)."""
    q_radial = math.hypot(px - cylinder[0], py - cylinder[1]) - cylinder[2]
    q_axial = abs(pz - 0.5 * (cylinder[3] + cylinder[4])) - 0.5 * (cylinder[4] - cylinder[3])
    o_radial = max(q_radial, 0.0)
    o_axial = max(q_axial, 0.0)
    # Outside: side, cap or rim (corner of the half-plane profile); inside: nearest of side and caps.
    return math.sqrt(o_radial * o_radial + o_axial * o_axial) + min(max(q_radial, q_axial), 0.0)


@njit(cache=True)
def clearance(points: np.ndarray, boxes: np.ndarray, cylinders: np.ndarray, out: np.ndarray) -> None:
    """Signed distance [m] of each point (k, 3) [m] to the nearest obstacle into ``out`` (k,).

    ``out`` is inf for a world without obstacles. The ground is not an obstacle here.
    """
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best = np.inf
        for j in range(boxes.shape[0]):
            best = min(best, box_signed_distance(px, py, pz, boxes[j]))
        for j in range(cylinders.shape[0]):
            best = min(best, cylinder_signed_distance(px, py, pz, cylinders[j]))
        out[i] = best


@njit(cache=True)
def clearance_per_obstacle(
    points: np.ndarray, boxes: np.ndarray, cylinders: np.ndarray, out: np.ndarray
) -> None:
    """Signed distance [m] of each point (k, 3) [m] to every obstacle into ``out`` (k, nb + nc).

    Columns: the boxes in row order, then the cylinders in row order.
    """
    n_boxes = boxes.shape[0]
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        for j in range(n_boxes):
            out[i, j] = box_signed_distance(px, py, pz, boxes[j])
        for j in range(cylinders.shape[0]):
            out[i, n_boxes + j] = cylinder_signed_distance(px, py, pz, cylinders[j])


@njit(cache=True)
def collisions(
    points: np.ndarray,
    radii_m: np.ndarray,
    boxes: np.ndarray,
    cylinders: np.ndarray,
    ground_height_m: float,
    out: np.ndarray,
) -> None:
    """Whether the sphere of radius ``radii_m[i]`` [m] at ``points[i]`` [m] touches or penetrates
    an obstacle or the ground (z <= ground_height_m) into the boolean ``out`` (k,)."""
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        radius = radii_m[i]
        hit = pz - ground_height_m <= radius
        j = 0
        while not hit and j < boxes.shape[0]:
            hit = box_signed_distance(px, py, pz, boxes[j]) <= radius
            j += 1
        j = 0
        while not hit and j < cylinders.shape[0]:
            hit = cylinder_signed_distance(px, py, pz, cylinders[j]) <= radius
            j += 1
        out[i] = hit
