"""The testbed's world: a horizontal ground plane and static obstacles (axis-aligned boxes and
vertical cylinders), all in the ENU world frame [m], with clearance and collision queries for
vehicles, cable masses and the payload.

The paper leaves the obstacles' shapes open (Section VII: "two obstacles"); boxes and vertical
cylinders cover buildings, walls, towers and trees.
"""

from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass, field

import numpy as np

from nsb_transport.world import world_kernel


def _vector(value: object, length: int, name: str) -> tuple[float, ...]:
    """Finite float vector of the given length as a tuple, or a ValueError naming ``name``."""
    array = np.asarray(value, dtype=float)
    if array.shape != (length,):
        raise ValueError(f"{name} must have shape ({length},), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return tuple(float(v) for v in array)


def _positive(value: float, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


@dataclass(frozen=True)
class Box:
    """Axis-aligned box obstacle.

    center_m: box centre (3,) [m], world ENU.
    size_m: full edge lengths along x, y, z (3,) [m], each > 0.
    """

    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", _vector(self.center_m, 3, "Box.center_m"))
        size = _vector(self.size_m, 3, "Box.size_m")
        if min(size) <= 0.0:
            raise ValueError(f"Box.size_m must be > 0 on every axis, got {list(size)}")
        object.__setattr__(self, "size_m", size)

    def packed(self) -> np.ndarray:
        """Kernel row (6,) ``[x_min, y_min, z_min, x_max, y_max, z_max]`` [m]."""
        center = np.array(self.center_m)
        half = 0.5 * np.array(self.size_m)
        return np.concatenate((center - half, center + half))


@dataclass(frozen=True)
class Cylinder:
    """Vertical cylinder obstacle with flat caps.

    center_xy_m: axis position (2,) [m], world ENU.
    radius_m: radius [m], > 0.
    height_m: height [m], > 0 (keyword-only, as is z_min_m, so the two cannot be swapped).
    z_min_m: height of the bottom cap [m]; default 0.0 stands on the default ground.
    """

    center_xy_m: tuple[float, float]
    radius_m: float
    _: KW_ONLY
    height_m: float
    z_min_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_xy_m", _vector(self.center_xy_m, 2, "Cylinder.center_xy_m"))
        object.__setattr__(self, "radius_m", _positive(self.radius_m, "Cylinder.radius_m"))
        object.__setattr__(self, "height_m", _positive(self.height_m, "Cylinder.height_m"))
        z_min = float(self.z_min_m)
        if not math.isfinite(z_min):
            raise ValueError(f"Cylinder.z_min_m must be finite, got {z_min}")
        object.__setattr__(self, "z_min_m", z_min)

    def packed(self) -> np.ndarray:
        """Kernel row (5,) ``[center_x, center_y, radius, z_min, z_max]`` [m]."""
        x, y = self.center_xy_m
        return np.array([x, y, self.radius_m, self.z_min_m, self.z_min_m + self.height_m])


@dataclass(frozen=True)
class World:
    """Ground plane plus obstacles, with the packed arrays the numba kernels take.

    obstacles: Box and Cylinder instances, in any order; per-obstacle results use this order.
    ground_height_m: height of the horizontal ground plane [m] (world z); default 0.0.

    Derived (read-only): ``boxes`` (nb, 6) and ``cylinders`` (nc, 5) in the kernel layouts of
    ``world_kernel``; ``obstacle_columns`` (nb + nc,) maps obstacle order to kernel column order.
    """

    obstacles: tuple[Box | Cylinder, ...] = ()
    ground_height_m: float = 0.0
    boxes: np.ndarray = field(init=False, repr=False, compare=False)
    cylinders: np.ndarray = field(init=False, repr=False, compare=False)
    obstacle_columns: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        obstacles = tuple(self.obstacles)
        for i, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, Box | Cylinder):
                raise ValueError(f"World.obstacles[{i}] must be a Box or a Cylinder, got {obstacle!r}")
        ground = float(self.ground_height_m)
        if not math.isfinite(ground):
            raise ValueError(f"World.ground_height_m must be finite, got {ground}")
        box_list = [o for o in obstacles if isinstance(o, Box)]
        cylinder_list = [o for o in obstacles if isinstance(o, Cylinder)]
        boxes = np.array([b.packed() for b in box_list]).reshape(len(box_list), 6)
        cylinders = np.array([c.packed() for c in cylinder_list]).reshape(len(cylinder_list), 5)
        # Kernel columns hold boxes first, then cylinders; map back to the user's order.
        columns = np.empty(len(obstacles), dtype=np.int64)
        i_box, i_cyl = 0, len(box_list)
        for i, obstacle in enumerate(obstacles):
            if isinstance(obstacle, Box):
                columns[i], i_box = i_box, i_box + 1
            else:
                columns[i], i_cyl = i_cyl, i_cyl + 1
        for array in (boxes, cylinders, columns):
            array.setflags(write=False)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "ground_height_m", ground)
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "cylinders", cylinders)
        object.__setattr__(self, "obstacle_columns", columns)

    @staticmethod
    def _points(points_enu: np.ndarray) -> np.ndarray:
        points = np.ascontiguousarray(points_enu, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points_enu must have shape (k, 3), got {points.shape}")
        return points

    def clearance(self, points_enu: np.ndarray) -> np.ndarray:
        """Signed distance (k,) [m] from each point (k, 3) [m, ENU] to the nearest obstacle
        surface: negative inside an obstacle, inf without obstacles. The ground is excluded
        (see ``height_above_ground``)."""
        points = self._points(points_enu)
        out = np.empty(points.shape[0])
        world_kernel.clearance(points, self.boxes, self.cylinders, out)
        return out

    def clearance_per_obstacle(self, points_enu: np.ndarray) -> np.ndarray:
        """Signed distance (k, n_obstacles) [m] from each point (k, 3) [m, ENU] to each obstacle,
        columns in the order of ``obstacles``."""
        points = self._points(points_enu)
        out = np.empty((points.shape[0], len(self.obstacles)))
        world_kernel.clearance_per_obstacle(points, self.boxes, self.cylinders, out)
        return out[:, self.obstacle_columns]

    def height_above_ground(self, points_enu: np.ndarray) -> np.ndarray:
        """Height (k,) [m] of each point (k, 3) [m, ENU] above the ground plane."""
        return self._points(points_enu)[:, 2] - self.ground_height_m

    def collisions(self, points_enu: np.ndarray, radii_m: np.ndarray) -> np.ndarray:
        """Boolean (k,): the sphere of radius ``radii_m[i]`` [m] (>= 0) centred at
        ``points_enu[i]`` [m, ENU] touches or penetrates an obstacle or the ground."""
        points = self._points(points_enu)
        radii = np.ascontiguousarray(np.broadcast_to(np.asarray(radii_m, dtype=float), points.shape[:1]))
        if np.any(~np.isfinite(radii)) or np.any(radii < 0.0):
            raise ValueError("radii_m must be finite and >= 0")
        out = np.empty(points.shape[0], dtype=np.bool_)
        world_kernel.collisions(points, radii, self.boxes, self.cylinders, self.ground_height_m, out)
        return out

    def inside_obstacle(self, points_enu: np.ndarray) -> np.ndarray:
        """Boolean (k,): the point (k, 3) [m, ENU] lies inside or on the surface of an obstacle.

        Use it to validate a scenario (start positions, path samples) before running it.
        """
        return self.clearance(points_enu) <= 0.0
