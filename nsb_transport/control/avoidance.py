"""External obstacle avoidance by fictitious forces (Section IV-E, eqs. 9-11).

LiDAR hits are given in the gimbaled sensor frame of a vehicle: level, x along the vehicle
heading, azimuth counter-clockwise from x (toward the vehicle's left) [rad], elevation up from
the horizontal plane [rad], range [m]. The force FF_i = [F_lon, F_lat, F_ver] of (9) is expressed
in that frame and rotated by the heading psi_i about the world z axis (gimbal: no roll/pitch).

Sign: (9) sums beam directions, which point toward the obstacle; the paper leaves the sign to
the constants k_lon, k_lat, k_ver. The defaults in ControllerParams are negative so that the
fictitious force pushes away from the readings, and the design matrices of (10), (11) positive.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike


def beam_magnitudes(
    range_m: np.ndarray, range_min_m: float, range_max_m: float, near_weight: float = 0.0
) -> np.ndarray:
    """D_k = a - b d_k of (9) with a - b D_max = 0, a - b D_min = 1 (k,) [-]; readings beyond
    D_max give 0, below D_min ``near_weight`` (the paper's 0: the formation itself, footnote 1;
    ``ControllerParams.near_return_weight``)."""
    d = np.asarray(range_m, dtype=float)
    with np.errstate(invalid="ignore"):
        linear = np.where(d <= range_max_m, (range_max_m - d) / (range_max_m - range_min_m), 0.0)
        return np.where(d < range_min_m, near_weight, linear)


def fictitious_force(
    range_m: np.ndarray,
    azimuth_rad: np.ndarray,
    elevation_rad: np.ndarray,
    range_min_m: float,
    range_max_m: float,
    gain_lon: float,
    gain_lat: float,
    gain_ver: float,
    near_weight: float = 0.0,
) -> np.ndarray:
    """FF_i = [F_lon, F_lat, F_ver] (3,) of (9) in the gimbaled sensor frame, from one scan of k
    hits (range [m], azimuth [rad], elevation [rad], each (k,)); gains k_lon, k_lat, k_ver
    normalise the force (unit: force per beam of magnitude 1); ``near_weight`` is D_k below
    D_min (``beam_magnitudes``)."""
    weight = beam_magnitudes(range_m, range_min_m, range_max_m, near_weight)
    azimuth = np.asarray(azimuth_rad, dtype=float)
    elevation = np.asarray(elevation_rad, dtype=float)
    cos_elevation = np.cos(elevation)
    return np.array(
        [
            gain_lon * np.sum(weight * np.cos(azimuth) * cos_elevation),
            gain_lat * np.sum(weight * np.sin(azimuth) * cos_elevation),
            gain_ver * np.sum(weight * np.sin(elevation)),
        ]
    )


def teammate_returns(
    range_m: np.ndarray,
    azimuth_rad: np.ndarray,
    elevation_rad: np.ndarray,
    vehicle: int,
    vehicle_pos_m: np.ndarray,
    yaw_rad: float,
    payload_pos_m: np.ndarray,
    radius_m: float,
) -> np.ndarray:
    """(k,) bool: the returns of ``vehicle``'s scan (sensor frame at its position, x along its
    heading ``yaw_rad``) that lie within ``radius_m`` [m] of another vehicle (``vehicle_pos_m``
    (n, 3) [m]) or of the payload (3,) [m]: the fleet itself, not an obstacle. A formation wider
    than D_min sees its own vehicles in [D_min, D_max], which (9) would push away from; 0 keeps
    every return."""
    range_m = np.asarray(range_m, dtype=float)
    if radius_m <= 0.0:
        return np.zeros(range_m.shape, dtype=bool)
    fleet = np.asarray(vehicle_pos_m, dtype=float)
    others = np.vstack((np.delete(fleet, vehicle, axis=0), np.asarray(payload_pos_m, dtype=float)[None]))
    pos = fleet[vehicle]
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    with np.errstate(invalid="ignore"):  # returns without a hit (inf range) are never near
        horizontal = range_m * np.cos(elevation_rad)
        local_x, local_y = horizontal * np.cos(azimuth_rad), horizontal * np.sin(azimuth_rad)
        hits = np.column_stack(
            (
                pos[0] + c * local_x - s * local_y,
                pos[1] + s * local_x + c * local_y,
                pos[2] + range_m * np.sin(elevation_rad),
            )
        )
        near = np.linalg.norm(hits[:, None, :] - others[None, :, :], axis=2) < radius_m
    return near.any(axis=1)


def rotate_by_heading(force_sensor: np.ndarray, yaw_rad: float) -> np.ndarray:
    """varsigma_i = R(psi_i) FF_i (3,): sensor-frame force to ENU world axes (rotation about z)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    f = force_sensor
    return np.array([c * f[0] - s * f[1], s * f[0] + c * f[1], f[2]])


def lateral_vertical_world(forces_sensor: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """varsigma_i without its frontal component (n, 3), ENU axes: F_lon is discarded before the
    rotation by psi_i, as (10) uses only F_lat and F_ver (Section IV-E). ``forces_sensor`` (n, 3)
    FF_i, ``yaw_rad`` (n,) headings of the scans [rad]."""
    lateral_vertical = np.asarray(forces_sensor, dtype=float).copy()
    lateral_vertical[:, 0] = 0.0
    return np.array([rotate_by_heading(f, float(y)) for f, y in zip(lateral_vertical, yaw_rad, strict=True)])


def path_offset_from_world(
    lateral_vertical_world_forces: np.ndarray, offset_gain_m: ArrayLike, force_gain: ArrayLike
) -> np.ndarray:
    """K_xi,1 tanh(K_xi,2 varsigma-bar) (3,) [m] of (10) from the per-vehicle forces (n, 3) in ENU
    axes, frontal components already discarded (``lateral_vertical_world``)."""
    mean = np.asarray(lateral_vertical_world_forces, dtype=float).mean(axis=0)
    return np.asarray(offset_gain_m) * np.tanh(np.asarray(force_gain) * mean)


def offset_across_path(offset_m: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """The offset (3,) [m] of (10) less its component along the path's unit ``tangent`` (3,)
    (``ControllerParams.path_offset_across_path``)."""
    offset = np.asarray(offset_m, dtype=float)
    direction = np.asarray(tangent, dtype=float)
    return offset - (offset @ direction) * direction


def path_offset_m(
    forces_sensor: np.ndarray, yaw_rad: np.ndarray, offset_gain_m: np.ndarray, force_gain: np.ndarray
) -> np.ndarray:
    """K_xi,1 tanh(K_xi,2 varsigma-bar) (3,) [m] of (10), added to xi*(s(t)).

    ``forces_sensor`` (n, 3): FF_i of each vehicle; their frontal components F_lon are discarded
    before the rotation (Section IV-E). ``offset_gain_m`` (3,) [m] and ``force_gain`` (3,) are the
    diagonals of K_xi,1 and K_xi,2.
    """
    return path_offset_from_world(lateral_vertical_world(forces_sensor, yaw_rad), offset_gain_m, force_gain)


class ForceHold:
    """Peak hold with linear release of the fictitious forces between scans (open choice of
    Section IV-E: the paper does not say how long a LiDAR observation acts).

    Each of the (n, k) components keeps the value of the scan that set it and releases it linearly
    to exactly 0 over ``hold_s`` [s]; a new scan replaces a component whose magnitude is at least
    the released one. Why: readings closer than D_min are dropped (footnote 1), so a vehicle right
    over or beside an obstacle sees less of it than on the approach; without the hold the path
    reference of (10) falls back onto the obstacle. ``hold_s`` = 0: every scan replaces the held
    values, which then last until the vehicle's next scan.
    """

    def __init__(self, n_vehicles: int, n_components: int, hold_s: float) -> None:
        if hold_s < 0.0:
            raise ValueError(f"ForceHold: hold_s must be >= 0, got {hold_s}")
        self.hold_s = hold_s
        self._peak = np.zeros((n_vehicles, n_components))
        self._stamp_s = np.zeros((n_vehicles, n_components))

    def value(self, t_s: float) -> np.ndarray:
        """Held forces (n, k) at time t [s] (unit of the inputs)."""
        if self.hold_s == 0.0:
            return self._peak.copy()
        return self._peak * np.clip(1.0 - (t_s - self._stamp_s) / self.hold_s, 0.0, 1.0)

    def update(self, t_s: float, vehicle: int, force: np.ndarray) -> None:
        """Offer vehicle ``vehicle``'s force (k,) of a scan taken at t [s]."""
        force = np.asarray(force, dtype=float)
        take = np.abs(force) >= np.abs(self.value(t_s)[vehicle]) if self.hold_s > 0.0 else slice(None)
        self._peak[vehicle, take] = force[take]
        self._stamp_s[vehicle, take] = t_s


def formation_flex(
    desired_offsets_m: np.ndarray, forces_world: np.ndarray, relative_xy_m: np.ndarray, flex_gain_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Flexed xi*_r,i,xy (n, 2) [m] of (11) and the mask (n,) of vehicles it was applied to.

    xi*_r,i,xy,new = xi*_r,i,xy + K_xi_r varsigma_i,xy, with K_xi_r = ``flex_gain_m`` I_2 [m per
    unit force], only where varsigma_i,xy^T xi_r,i,xy < 0: the force pulls the vehicle toward the
    centroid. ``forces_world`` (n, 3) varsigma_i; ``relative_xy_m`` (n, 2) actual xi_r,i,xy [m].
    """
    force_xy = np.asarray(forces_world, dtype=float)[:, :2]
    # Paper-notes (11): printed condition xi_i,xy^T xi_r,i,xy < 0; its explanation means
    # varsigma_i,xy^T xi_r,i,xy < 0.
    inward = np.sum(force_xy * relative_xy_m, axis=1) < 0.0
    return desired_offsets_m + flex_gain_m * force_xy * inward[:, None], inward


def speed_reduction_factor(mean_frontal_force: float, reduction_max: float, force_scale: float) -> float:
    """Factor in [1 - reduction_max, 1] applied to nu* from the mean frontal force F_lon-bar
    (Section IV-E, optional use of F_lon): 1 - reduction_max tanh(force_scale max(0, -F_lon-bar)).
    With repulsive (negative) k_lon an obstacle ahead gives F_lon < 0."""
    return 1.0 - reduction_max * math.tanh(force_scale * max(0.0, -mean_frontal_force))
