"""Numba ray-casting kernel of the gimbaled 3D LiDAR (Section IV-E, Fig. 1).

Geometry (world ENU, metres): obstacle boxes (nb, 6) and vertical cylinders (nc, 5) in the
``nsb_transport.world.world_kernel`` layouts, other vehicles as spheres (k, 4)
``[x, y, z, radius]``, the payload as an axis-aligned box (6,) (or an empty array when it is
not detected), and optionally the horizontal ground plane.

A beam's range is the distance along it to the first surface it crosses (for a sensor inside a
target, the target's inner surface). Beams are unit vectors in the sensor frame, which is level
(gimbal) with x along the vehicle heading, so only the yaw rotates them into the world.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.world.world_kernel import box_signed_distance, cylinder_signed_distance

TARGET_NONE = 0
TARGET_OBSTACLE = 1
TARGET_VEHICLE = 2
TARGET_PAYLOAD = 3
TARGET_GROUND = 4

# Candidate kinds of the broad phase.
_KIND_BOX = 0
_KIND_CYLINDER = 1
_KIND_SPHERE = 2
_KIND_PAYLOAD = 3

# A direction component below this is treated as parallel to the slab (avoids 1/0).
_PARALLEL_EPS = 1e-12


@njit(cache=True)
def _slab(
    origin: float, direction: float, low: float, high: float, t_enter: float, t_exit: float
) -> tuple[float, float]:
    """Clip the ray-parameter interval [t_enter, t_exit] to the slab low <= x <= high.
    An empty result (t_enter > t_exit) means a miss."""
    if abs(direction) < _PARALLEL_EPS:
        if origin < low or origin > high:
            return 1.0, -1.0
        return t_enter, t_exit
    t_low = (low - origin) / direction
    t_high = (high - origin) / direction
    if t_low > t_high:
        t_low, t_high = t_high, t_low
    return max(t_enter, t_low), min(t_exit, t_high)


@njit(cache=True)
def _first_crossing(t_enter: float, t_exit: float) -> float:
    """First surface crossing at t >= 0 of a ray that is inside a convex target for
    t in [t_enter, t_exit] [m]; inf when there is none."""
    if t_enter > t_exit or t_exit < 0.0:
        return np.inf
    if t_enter >= 0.0:
        return t_enter
    return t_exit


@njit(cache=True)
def ray_box(ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, box: np.ndarray) -> float:
    """Distance [m] along the unit ray o + t d to the first crossing of box row (6,), or inf."""
    t_enter, t_exit = _slab(ox, dx, box[0], box[3], -np.inf, np.inf)
    t_enter, t_exit = _slab(oy, dy, box[1], box[4], t_enter, t_exit)
    t_enter, t_exit = _slab(oz, dz, box[2], box[5], t_enter, t_exit)
    return _first_crossing(t_enter, t_exit)


@njit(cache=True)
def ray_cylinder(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, cylinder: np.ndarray
) -> float:
    """Distance [m] along the unit ray o + t d to the first crossing of a vertical cylinder row
    (5,) (side or caps), or inf."""
    rx = ox - cylinder[0]
    ry = oy - cylinder[1]
    a = dx * dx + dy * dy
    c = rx * rx + ry * ry - cylinder[2] * cylinder[2]
    if a < _PARALLEL_EPS * _PARALLEL_EPS:
        # Vertical ray: inside the infinite cylinder for all t or never.
        if c > 0.0:
            return np.inf
        t_enter, t_exit = -np.inf, np.inf
    else:
        half_b = rx * dx + ry * dy
        discriminant = half_b * half_b - a * c
        if discriminant < 0.0:
            return np.inf
        root = math.sqrt(discriminant)
        t_enter, t_exit = (-half_b - root) / a, (-half_b + root) / a
    t_enter, t_exit = _slab(oz, dz, cylinder[3], cylinder[4], t_enter, t_exit)
    return _first_crossing(t_enter, t_exit)


@njit(cache=True)
def ray_sphere(ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, sphere: np.ndarray) -> float:
    """Distance [m] along the unit ray o + t d to the first crossing of sphere (4,)
    ``[x, y, z, r]``, or inf."""
    rx = ox - sphere[0]
    ry = oy - sphere[1]
    rz = oz - sphere[2]
    half_b = rx * dx + ry * dy + rz * dz
    c = rx * rx + ry * ry + rz * rz - sphere[3] * sphere[3]
    discriminant = half_b * half_b - c
    if discriminant < 0.0:
        return np.inf
    root = math.sqrt(discriminant)
    return _first_crossing(-half_b - root, -half_b + root)


@njit(cache=True)
def _add_candidate(
    candidates: np.ndarray,
    n: int,
    kind: int,
    index: int,
    ox: float,
    oy: float,
    oz: float,
    cx: float,
    cy: float,
    cz: float,
    bound_radius: float,
    gap: float,
    range_max: float,
) -> int:
    """Append a target to the broad-phase table when its surface gap [m] from the sensor is
    within range. Row: kind, index, unit direction to the bounding-sphere centre, cosine of the
    sphere's angular radius (-2 when the sensor is inside it: every beam must be tested)."""
    if gap > range_max:
        return n
    vx, vy, vz = cx - ox, cy - oy, cz - oz
    distance = math.sqrt(vx * vx + vy * vy + vz * vz)
    candidates[n, 0] = kind
    candidates[n, 1] = index
    if distance <= bound_radius:
        candidates[n, 2:5] = 0.0
        candidates[n, 5] = -2.0
    else:
        candidates[n, 2] = vx / distance
        candidates[n, 3] = vy / distance
        candidates[n, 4] = vz / distance
        sin_half = bound_radius / distance
        # Slack keeps grazing beams that rounding would push just outside the cone.
        candidates[n, 5] = math.sqrt(1.0 - sin_half * sin_half) - 1e-9
    return n + 1


@njit(cache=True)
def cast(
    sensor_pos: np.ndarray,
    yaw_rad: float,
    beam_dirs_sensor: np.ndarray,
    boxes: np.ndarray,
    cylinders: np.ndarray,
    spheres: np.ndarray,
    payload_box: np.ndarray,
    ground_height: float,
    include_ground: bool,
    range_max: float,
    ranges_out: np.ndarray,
    target_out: np.ndarray,
) -> None:
    """Cast every beam of one scan.

    sensor_pos (3,) [m, ENU]; yaw_rad: vehicle heading [rad] (ENU, from +x counter-clockwise);
    beam_dirs_sensor (m, 3): unit beam directions in the level sensor frame; boxes (nb, 6),
    cylinders (nc, 5), spheres (k, 4), payload_box (6,) or (0,) [m, ENU]; ground_height [m];
    include_ground: whether the ground returns; range_max [m].
    Writes ranges_out (m,) [m] (inf when nothing within range_max) and target_out (m,) with the
    TARGET_* code of the first hit.
    """
    ox, oy, oz = sensor_pos[0], sensor_pos[1], sensor_pos[2]
    # Broad phase: keep the targets whose surface lies within range, with a bounding cone each.
    n_total = boxes.shape[0] + cylinders.shape[0] + spheres.shape[0] + 1
    candidates = np.empty((n_total, 6))
    n = 0
    for j in range(boxes.shape[0]):
        b = boxes[j]
        hx, hy, hz = 0.5 * (b[3] - b[0]), 0.5 * (b[4] - b[1]), 0.5 * (b[5] - b[2])
        cx, cy, cz = b[0] + hx, b[1] + hy, b[2] + hz
        bound = math.sqrt(hx * hx + hy * hy + hz * hz)
        gap = box_signed_distance(ox, oy, oz, b)
        n = _add_candidate(candidates, n, _KIND_BOX, j, ox, oy, oz, cx, cy, cz, bound, gap, range_max)
    for j in range(cylinders.shape[0]):
        cyl = cylinders[j]
        hz = 0.5 * (cyl[4] - cyl[3])
        cx, cy, cz = cyl[0], cyl[1], cyl[3] + hz
        bound = math.sqrt(cyl[2] * cyl[2] + hz * hz)
        gap = cylinder_signed_distance(ox, oy, oz, cyl)
        n = _add_candidate(candidates, n, _KIND_CYLINDER, j, ox, oy, oz, cx, cy, cz, bound, gap, range_max)
    for j in range(spheres.shape[0]):
        cx, cy, cz, bound = spheres[j, 0], spheres[j, 1], spheres[j, 2], spheres[j, 3]
        gap = math.sqrt((cx - ox) ** 2 + (cy - oy) ** 2 + (cz - oz) ** 2) - bound
        n = _add_candidate(candidates, n, _KIND_SPHERE, j, ox, oy, oz, cx, cy, cz, bound, gap, range_max)
    if payload_box.shape[0] == 6:
        p = payload_box
        hx, hy, hz = 0.5 * (p[3] - p[0]), 0.5 * (p[4] - p[1]), 0.5 * (p[5] - p[2])
        cx, cy, cz = p[0] + hx, p[1] + hy, p[2] + hz
        bound = math.sqrt(hx * hx + hy * hy + hz * hz)
        gap = box_signed_distance(ox, oy, oz, p)
        n = _add_candidate(candidates, n, _KIND_PAYLOAD, 0, ox, oy, oz, cx, cy, cz, bound, gap, range_max)

    cos_yaw = math.cos(yaw_rad)
    sin_yaw = math.sin(yaw_rad)
    for i in range(beam_dirs_sensor.shape[0]):
        # Gimbal (Section IV-E): the sensor frame is level, so only the yaw rotates the beam.
        bx, by, dz = beam_dirs_sensor[i, 0], beam_dirs_sensor[i, 1], beam_dirs_sensor[i, 2]
        dx = cos_yaw * bx - sin_yaw * by
        dy = sin_yaw * bx + cos_yaw * by
        best = np.inf
        target = TARGET_NONE
        if include_ground and dz < 0.0:
            t = (ground_height - oz) / dz
            if t >= 0.0:
                best = t
                target = TARGET_GROUND
        for c in range(n):
            row = candidates[c]
            if dx * row[2] + dy * row[3] + dz * row[4] < row[5]:
                continue  # beam outside the target's bounding cone
            kind = int(row[0])
            index = int(row[1])
            if kind == _KIND_BOX:
                t = ray_box(ox, oy, oz, dx, dy, dz, boxes[index])
                code = TARGET_OBSTACLE
            elif kind == _KIND_CYLINDER:
                t = ray_cylinder(ox, oy, oz, dx, dy, dz, cylinders[index])
                code = TARGET_OBSTACLE
            elif kind == _KIND_SPHERE:
                t = ray_sphere(ox, oy, oz, dx, dy, dz, spheres[index])
                code = TARGET_VEHICLE
            else:
                t = ray_box(ox, oy, oz, dx, dy, dz, payload_box)
                code = TARGET_PAYLOAD
            if t < best:
                best = t
                target = code
        if best > range_max:
            ranges_out[i] = np.inf
            target_out[i] = TARGET_NONE
        else:
            ranges_out[i] = best
            target_out[i] = target
