"""Gimbaled 3D LiDAR on each vehicle (Section IV-E, Fig. 1): 360 deg horizontal and +-30 deg
vertical field of view, 40 m range.

Sensor frame: level (gimbal), origin at the vehicle position, x along the vehicle heading
``yaw_enu`` (FLU: x forward, y left, z up). A beam has azimuth vartheta (from sensor x,
counter-clockwise, in (-pi, pi]) and elevation varphi (positive up); its direction is
(cos(vartheta) cos(varphi), sin(vartheta) cos(varphi), sin(varphi)) as in eq. (9).

A scan is a snapshot of the world at its stamp (the sweep over one period is not modelled).
Returns come from obstacles, other vehicles (spheres), the payload (a cube) and, when enabled,
the ground. Cables are not detected: at 4 mm they are far thinner than the beam spacing (2 deg
is 0.35 m at 10 m) and the controller's D_min is meant to drop the formation's own returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nsb_transport.sensors import lidar_kernel
from nsb_transport.world.obstacles import World


class LidarKernelParams(NamedTuple):
    """Floats for the cast kernel (booleans as 0.0/1.0)."""

    range_max_m: float
    include_ground: float
    vehicle_radius_m: float
    detect_payload: float


@dataclass(frozen=True)
class LidarParams:
    """LiDAR geometry and timing. The paper gives the field of view and range (Fig. 1); the
    resolution, rate and target models are open choices.

    horizontal_fov_deg: horizontal field of view [deg], in (0, 360]; 360 (Fig. 1). Below 360
        the beams span -fov/2 .. +fov/2 about the heading.
    vertical_fov_deg: (lowest, highest) elevation [deg], within [-90, 90]; (-30, 30) (Fig. 1).
    range_max_m: maximum range [m]; 40 (Fig. 1). This is the paper's D_max upper bound.
    horizontal_resolution_deg: azimuth step [deg]; 2.0 (must divide the FOV).
    vertical_channels: number of elevation rows spread evenly over vertical_fov_deg, both ends
        included; 16 (4 deg spacing over +-30 deg, a typical 16-channel unit). 1 channel needs
        equal lower and upper elevations.
    rate_hz: scan rate [Hz]; 10 (typical spinning LiDAR).
    include_ground: whether the ground returns; default False because eq. (9) sums every return
        into the fictitious force: flying at 8 m, every beam below -11.5 deg would hit the ground
        and push the formation up permanently. Ground clearance is the world's job
        (``World.height_above_ground``).
    vehicle_radius_m: radius [m] of the sphere that stands for another vehicle as a target;
        0.8, the X-Cell main-rotor radius 0.775 m rounded up.
    detect_payload: whether the payload cube returns; True (the paper counts it among the
        internal obstacles, Section IV-E).
    """

    horizontal_fov_deg: float = 360.0
    vertical_fov_deg: tuple[float, float] = (-30.0, 30.0)
    range_max_m: float = 40.0
    horizontal_resolution_deg: float = 2.0
    vertical_channels: int = 16
    rate_hz: float = 10.0
    include_ground: bool = False
    vehicle_radius_m: float = 0.8
    detect_payload: bool = True

    def __post_init__(self) -> None:
        fov = float(self.horizontal_fov_deg)
        if not (0.0 < fov <= 360.0):
            raise ValueError(f"horizontal_fov_deg must be in (0, 360], got {fov}")
        resolution = float(self.horizontal_resolution_deg)
        if not (math.isfinite(resolution) and 0.0 < resolution <= fov):
            raise ValueError(
                f"horizontal_resolution_deg must be in (0, horizontal_fov_deg], got {resolution}"
            )
        steps = fov / resolution
        if abs(steps - round(steps)) > 1e-9 * steps:
            raise ValueError(
                f"horizontal_resolution_deg ({resolution}) must divide horizontal_fov_deg ({fov})"
            )
        vertical = tuple(float(v) for v in self.vertical_fov_deg)
        if len(vertical) != 2 or not (-90.0 <= vertical[0] <= vertical[1] <= 90.0):
            raise ValueError(
                f"vertical_fov_deg must be (low, high) with -90 <= low <= high <= 90, got {vertical}"
            )
        object.__setattr__(self, "vertical_fov_deg", vertical)
        channels = self.vertical_channels
        if not isinstance(channels, int | np.integer) or channels < 1:
            raise ValueError(f"vertical_channels must be an integer >= 1, got {channels!r}")
        if (channels == 1) != (vertical[0] == vertical[1]):
            raise ValueError(
                f"vertical_channels must be 1 exactly when vertical_fov_deg has equal ends, got "
                f"{channels} channels over {vertical}"
            )
        for name in ("range_max_m", "rate_hz", "vehicle_radius_m"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")

    def kernel(self) -> LidarKernelParams:
        """The scalars ``Lidar.scan`` passes to ``lidar_kernel.cast``."""
        return LidarKernelParams(
            range_max_m=float(self.range_max_m),
            include_ground=1.0 if self.include_ground else 0.0,
            vehicle_radius_m=float(self.vehicle_radius_m),
            detect_payload=1.0 if self.detect_payload else 0.0,
        )


@dataclass(frozen=True, eq=False)
class LidarScan:
    """The hits of one scan (beams without a return are left out).

    points_sensor (h, 3) [m]: hit points in the sensor frame (level, x along the heading).
    azimuth_rad (h,) [rad] in (-pi, pi], elevation_rad (h,) [rad]: the beams' angles.
    range_m (h,) [m]: distance from the sensor to the hit.
    target (h,) int: lidar_kernel.TARGET_* code (1 obstacle, 2 vehicle, 3 payload, 4 ground).
    sensor_pos_enu (3,) [m], yaw_enu_rad [rad]: the sensor pose the scan was taken from.
    stamp_s [s]: time stamp, set by the caller.
    """

    points_sensor: np.ndarray
    azimuth_rad: np.ndarray
    elevation_rad: np.ndarray
    range_m: np.ndarray
    target: np.ndarray
    sensor_pos_enu: np.ndarray
    yaw_enu_rad: float
    stamp_s: float = 0.0

    def points_enu(self) -> np.ndarray:
        """Hit points (h, 3) [m] in the world ENU frame."""
        c, s = math.cos(self.yaw_enu_rad), math.sin(self.yaw_enu_rad)
        x, y, z = self.points_sensor.T
        return np.column_stack((c * x - s * y, s * x + c * y, z)) + self.sensor_pos_enu


def _beam_angles(params: LidarParams) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation (m,) [rad] of every beam, grouped by azimuth column."""
    fov = params.horizontal_fov_deg
    resolution = params.horizontal_resolution_deg
    n_azimuth = round(fov / resolution)
    if fov == 360.0:
        # Full circle: no duplicate beam at +-180 deg; wrap to (-180, 180].
        azimuth_deg = np.arange(n_azimuth) * resolution
        azimuth_deg = np.where(azimuth_deg > 180.0, azimuth_deg - 360.0, azimuth_deg)
        azimuth_deg = np.sort(azimuth_deg)
    else:
        azimuth_deg = -0.5 * fov + np.arange(n_azimuth + 1) * resolution
    low, high = params.vertical_fov_deg
    elevation_deg = np.linspace(low, high, params.vertical_channels)
    azimuth, elevation = np.meshgrid(np.radians(azimuth_deg), np.radians(elevation_deg), indexing="ij")
    return azimuth.ravel(), elevation.ravel()


class Lidar:
    """One vehicle's LiDAR: the beam pattern of ``params`` and the scan of a world."""

    def __init__(self, params: LidarParams | None = None) -> None:
        self.params = LidarParams() if params is None else params
        azimuth, elevation = _beam_angles(self.params)
        directions = np.column_stack(
            (np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), np.sin(elevation))
        )
        for array in (azimuth, elevation, directions):
            array.setflags(write=False)
        self.beam_azimuth_rad = azimuth
        self.beam_elevation_rad = elevation
        self.beam_dirs_sensor = directions
        self._kernel = self.params.kernel()
        self._ranges = np.empty(azimuth.size)
        self._targets = np.empty(azimuth.size, dtype=np.int64)

    @property
    def n_beams(self) -> int:
        """Beams per scan."""
        return self.beam_azimuth_rad.size

    @property
    def period_s(self) -> float:
        """Time between scans [s]."""
        return 1.0 / self.params.rate_hz

    def scan(
        self,
        sensor_pos_enu: np.ndarray,
        yaw_enu_rad: float,
        world: World,
        other_vehicle_pos: np.ndarray | None = None,
        payload_pos: np.ndarray | None = None,
        payload_edge_m: float = 0.0,
        stamp_s: float = 0.0,
    ) -> LidarScan:
        """Scan ``world`` from ``sensor_pos_enu`` (3,) [m, ENU] with heading ``yaw_enu_rad``
        [rad]. ``other_vehicle_pos`` (k, 3) [m, ENU]: the other vehicles (not this one), each a
        sphere of ``vehicle_radius_m``. ``payload_pos`` (3,) [m, ENU] or None: centre of the
        payload, an axis-aligned cube of edge ``payload_edge_m`` [m] (> 0 when a payload is given).
        """
        k = self._kernel
        origin = np.asarray(sensor_pos_enu, dtype=float)
        if origin.shape != (3,):
            raise ValueError(f"sensor_pos_enu must have shape (3,), got {origin.shape}")
        if other_vehicle_pos is None:
            spheres = np.empty((0, 4))
        else:
            vehicles = np.asarray(other_vehicle_pos, dtype=float).reshape(-1, 3)
            spheres = np.empty((vehicles.shape[0], 4))
            spheres[:, :3] = vehicles
            spheres[:, 3] = k.vehicle_radius_m
        if payload_pos is None or k.detect_payload == 0.0:
            payload_box = np.empty(0)
        else:
            if not payload_edge_m > 0.0:
                raise ValueError(
                    f"payload_edge_m must be > 0 when payload_pos is given, got {payload_edge_m}"
                )
            center = np.asarray(payload_pos, dtype=float)
            if center.shape != (3,):
                raise ValueError(f"payload_pos must have shape (3,), got {center.shape}")
            half = 0.5 * float(payload_edge_m)
            payload_box = np.concatenate((center - half, center + half))
        yaw = float(yaw_enu_rad)
        lidar_kernel.cast(
            origin,
            yaw,
            self.beam_dirs_sensor,
            world.boxes,
            world.cylinders,
            spheres,
            payload_box,
            world.ground_height_m,
            k.include_ground != 0.0,
            k.range_max_m,
            self._ranges,
            self._targets,
        )
        hits = np.flatnonzero(self._targets)
        ranges = self._ranges[hits]
        return LidarScan(
            points_sensor=self.beam_dirs_sensor[hits] * ranges[:, None],
            azimuth_rad=self.beam_azimuth_rad[hits],
            elevation_rad=self.beam_elevation_rad[hits],
            range_m=ranges,
            target=self._targets[hits],
            sensor_pos_enu=origin.copy(),
            yaw_enu_rad=yaw,
            stamp_s=float(stamp_s),
        )
