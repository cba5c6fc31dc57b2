"""Numba kernels of the run metrics: per physics sample, the closest approach of the vehicles to
each other and of each body class (vehicles, cable masses, payload) to each obstacle; at summary
time, the zero-phase band-pass of the cable-force norms.

One ``physics_sample`` call per recorded sample replaces some forty small numpy operations; its
plain form is the same arithmetic on ``World.clearance_per_obstacle`` (tested equal).
``zero_phase_filter``'s plain form is its ``.py_func`` (one pass tested equal to scipy's sosfilt).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nsb_transport.world.world_kernel import box_signed_distance, cylinder_signed_distance

CLASS_VEHICLES, CLASS_CABLES, CLASS_PAYLOAD = 0, 1, 2  # columns of ``physics_sample``'s output


@njit(cache=True)
def _class_clearance(
    points: np.ndarray,
    radius_m: float,
    boxes: np.ndarray,
    cylinders: np.ndarray,
    column: int,
    out: np.ndarray,
) -> None:
    n_boxes = boxes.shape[0]
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        for j in range(n_boxes):
            out[j, column] = min(out[j, column], box_signed_distance(px, py, pz, boxes[j]) - radius_m)
        for j in range(cylinders.shape[0]):
            d = cylinder_signed_distance(px, py, pz, cylinders[j]) - radius_m
            out[n_boxes + j, column] = min(out[n_boxes + j, column], d)


@njit(cache=True)
def physics_sample(
    vehicles: np.ndarray,
    cable_masses: np.ndarray,
    payload: np.ndarray,
    vehicle_radius_m: float,
    payload_half_edge_m: float,
    boxes: np.ndarray,
    cylinders: np.ndarray,
    clearance_out: np.ndarray,
) -> tuple[float, int, float]:
    """Metrics of one sample, ENU [m]: vehicles (n, 3), cable masses (k, 3) (k = 0: none),
    payload (3,) or (0,) (none).

    Writes into ``clearance_out`` (nb + nc, 3) the smallest clearance of each class to each
    obstacle (kernel column order: boxes, then cylinders; columns CLASS_*): vehicles minus
    ``vehicle_radius_m``, cable masses as points, the payload minus ``payload_half_edge_m``;
    inf for a class that is absent. Returns (smallest squared x-y distance [m^2] between two
    vehicles, its pair's index in ``np.triu_indices(n, 1)`` order, smallest squared 3D distance
    [m^2]); (inf, -1, inf) for one vehicle.
    """
    clearance_out[:] = np.inf
    _class_clearance(vehicles, vehicle_radius_m, boxes, cylinders, CLASS_VEHICLES, clearance_out)
    _class_clearance(cable_masses, 0.0, boxes, cylinders, CLASS_CABLES, clearance_out)
    if payload.shape[0] == 3:
        _class_clearance(
            payload.reshape(1, 3), payload_half_edge_m, boxes, cylinders, CLASS_PAYLOAD, clearance_out
        )
    best_xy, best_pair, best_3d = np.inf, -1, np.inf
    pair = 0
    n = vehicles.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            dx = vehicles[i, 0] - vehicles[j, 0]
            dy = vehicles[i, 1] - vehicles[j, 1]
            dz = vehicles[i, 2] - vehicles[j, 2]
            xy = dx * dx + dy * dy
            if xy < best_xy:
                best_xy, best_pair = xy, pair
            best_3d = min(best_3d, xy + dz * dz)
            pair += 1
    return best_xy, best_pair, best_3d


@njit(cache=True)
def _sections_pass(x: np.ndarray, sections: np.ndarray, backward: bool) -> None:
    """Run each column of x (m, c) through the biquad cascade in place (transposed direct form
    II, zero initial state), forward or backward in time."""
    m = x.shape[0]
    for c in range(x.shape[1]):
        for k in range(sections.shape[0]):
            b0, b1, b2 = sections[k, 0], sections[k, 1], sections[k, 2]
            a1, a2 = sections[k, 4], sections[k, 5]
            z1, z2 = 0.0, 0.0
            for step in range(m):
                j = m - 1 - step if backward else step
                value = x[j, c]
                out = b0 * value + z1
                z1 = b1 * value - a1 * out + z2
                z2 = b2 * value - a2 * out
                x[j, c] = out


@njit(cache=True)
def zero_phase_filter(signal: np.ndarray, sections: np.ndarray, pad: int) -> np.ndarray:
    """Each column of ``signal`` (m, c) filtered forward and then backward through the biquad
    cascade ``sections`` (k, 6) rows [b0, b1, b2, 1, a1, a2] (scipy's sos form, a0 = 1): zero
    phase, the magnitude response squared. The columns are taken less their first value (a
    high-pass then starts without a step) and odd-extended by ``pad`` samples at both ends (the
    passes' start-up transients fall in the padding); returns (m, c)."""
    m, n_columns = signal.shape
    pad = min(pad, m - 1)
    x = np.empty((m + 2 * pad, n_columns))
    for c in range(n_columns):
        first, last = signal[0, c], signal[m - 1, c]
        for j in range(m):
            x[pad + j, c] = signal[j, c] - first
        for j in range(pad):
            x[pad - 1 - j, c] = -(signal[j + 1, c] - first)  # 2 x0 - x[j + 1], x0 = 0
            x[pad + m + j, c] = 2.0 * (last - first) - (signal[m - 2 - j, c] - first)
    _sections_pass(x, sections, False)
    _sections_pass(x, sections, True)
    return x[pad : pad + m].copy()
