"""Fictitious forces (9), path modification (10) and formation flex (11)."""

import math

import numpy as np
import pytest

from nsb_transport.control import ControllerParams, Formation, LoadShares, NsbController, avoidance
from nsb_transport.paths import LinePath

D_MIN, D_MAX = 7.0, 20.0
K_LON, K_LAT, K_VER = -0.01, -0.02, -0.03


def _wall_scan(distance_m: float, bearing_rad: float):
    """Hits on a vertical wall whose normal is at ``bearing_rad`` (sensor frame), ``distance_m``
    away, seen over +-20 deg about the normal and +-15 deg in elevation."""
    az_rel, el = np.meshgrid(np.radians(np.arange(-20, 21, 2.0)), np.radians(np.arange(-15, 16, 3.0)))
    rng_m = distance_m / (np.cos(az_rel) * np.cos(el))
    return rng_m.ravel(), (bearing_rad + az_rel).ravel(), el.ravel()


def _force_by_hand(ranges, azimuths, elevations):
    a = D_MAX / (D_MAX - D_MIN)  # a - b D_max = 0, a - b D_min = 1
    b = 1.0 / (D_MAX - D_MIN)
    lon = lat = ver = 0.0
    for d, theta, phi in zip(ranges, azimuths, elevations, strict=True):
        if D_MIN <= d <= D_MAX:
            magnitude = a - b * d
            lon += magnitude * math.cos(theta) * math.cos(phi)
            lat += magnitude * math.sin(theta) * math.cos(phi)
            ver += magnitude * math.sin(phi)
    return np.array([K_LON * lon, K_LAT * lat, K_VER * ver])


@pytest.mark.parametrize("distance_m, bearing_rad", [(8.0, 0.0), (12.0, 0.7), (15.0, -2.0), (10.0, math.pi)])
def test_wall_force_equals_equation_9_by_hand(distance_m, bearing_rad):
    scan = _wall_scan(distance_m, bearing_rad)
    force = avoidance.fictitious_force(*scan, D_MIN, D_MAX, K_LON, K_LAT, K_VER)
    assert np.allclose(force, _force_by_hand(*scan), rtol=1e-12)
    # repulsive gains: the horizontal force points away from the wall, symmetric in elevation
    direction = np.array([math.cos(bearing_rad), math.sin(bearing_rad)])
    assert force[:2] @ (direction * [1 / K_LON, 1 / K_LAT]) > 0.0  # sum of D cos(...) > 0
    assert force[0] * math.cos(bearing_rad) <= 1e-12 and force[1] * math.sin(bearing_rad) <= 1e-12
    assert abs(force[2]) < 1e-12


def test_single_beam_values():
    # beam at D_min has magnitude 1, at D_max 0
    f = avoidance.fictitious_force(
        np.array([D_MIN]), np.array([0.3]), np.array([0.2]), D_MIN, D_MAX, 1.0, 1.0, 1.0
    )
    assert np.allclose(f, [math.cos(0.3) * math.cos(0.2), math.sin(0.3) * math.cos(0.2), math.sin(0.2)])
    f = avoidance.fictitious_force(
        np.array([D_MAX]), np.array([0.3]), np.array([0.2]), D_MIN, D_MAX, 1.0, 1.0, 1.0
    )
    assert np.allclose(f, 0.0)


def test_readings_outside_the_range_window_contribute_nothing():
    ranges, az, el = _wall_scan(12.0, 0.4)
    base = avoidance.fictitious_force(ranges, az, el, D_MIN, D_MAX, K_LON, K_LAT, K_VER)
    rng = np.random.default_rng(0)
    extra = np.concatenate((rng.uniform(0.1, D_MIN - 1e-9, 50), rng.uniform(D_MAX + 1e-9, 40.0, 50)))
    extra_az, extra_el = rng.uniform(-math.pi, math.pi, 100), rng.uniform(-0.5, 0.5, 100)
    combined = avoidance.fictitious_force(
        np.concatenate((ranges, extra)),
        np.concatenate((az, extra_az)),
        np.concatenate((el, extra_el)),
        D_MIN,
        D_MAX,
        K_LON,
        K_LAT,
        K_VER,
    )
    assert np.allclose(combined, base, rtol=1e-13, atol=1e-15)
    only_outside = avoidance.fictitious_force(extra, extra_az, extra_el, D_MIN, D_MAX, K_LON, K_LAT, K_VER)
    assert np.array_equal(only_outside, np.zeros(3))


def test_rotation_by_heading_and_frontal_component_discarded():
    # a wall on the vehicle's left (sensor +y) pushes it right: -y in the sensor frame
    force = avoidance.fictitious_force(*_wall_scan(10.0, math.pi / 2), D_MIN, D_MAX, K_LON, K_LAT, K_VER)
    assert force[1] < 0.0
    yaw = math.pi / 2  # heading north: the vehicle's left is -x (west), so the push is +x
    world = avoidance.rotate_by_heading(force, yaw)
    assert world[0] > 0.0 and world[1] == pytest.approx(-force[0]) and world[2] == force[2]
    # (10) uses only F_lat, F_ver: a wall straight ahead does not move the path reference
    ahead = avoidance.fictitious_force(*_wall_scan(10.0, 0.0), D_MIN, D_MAX, K_LON, K_LAT, K_VER)
    assert ahead[0] < 0.0
    offset = avoidance.path_offset_m(
        np.array([ahead, ahead]), np.array([0.3, 2.0]), (3.0, 3.0, 5.0), (1.0,) * 3
    )
    assert np.allclose(offset, 0.0, atol=1e-12)
    # the same lateral force on vehicles with different headings averages in world axes
    lateral = np.array([0.0, -0.4, 0.1])
    offset = avoidance.path_offset_m(
        np.array([lateral, lateral]), np.array([0.0, math.pi]), (3.0, 3.0, 5.0), (1.0,) * 3
    )
    assert np.allclose(offset, [0.0, 0.0, 5.0 * math.tanh(0.1)])
    offset = avoidance.path_offset_m(
        np.array([lateral]), np.array([math.pi / 2]), (3.0, 2.0, 5.0), (1.0, 2.0, 0.5)
    )
    assert np.allclose(offset, [3.0 * math.tanh(0.4), 0.0, 5.0 * math.tanh(0.05)])


def test_formation_flex_only_toward_the_centroid():
    offsets = np.array([[2.0, 0.0], [-2.0, 0.0]])
    relative = np.array([[2.1, 0.0], [-2.1, 0.0]])
    forces = np.array([[-1.0, 0.5, 0.0], [-1.0, 0.0, 0.3]])  # vehicle 0 pushed inward, 1 outward
    flexed, mask = avoidance.formation_flex(offsets, forces, relative, 0.2)
    assert mask.tolist() == [True, False]
    assert np.allclose(flexed, [[2.0 - 0.2, 0.1], [-2.0, 0.0]])


def test_speed_reduction_from_frontal_force():
    assert avoidance.speed_reduction_factor(0.0, 0.5, 1.0) == 1.0
    assert avoidance.speed_reduction_factor(+3.0, 0.5, 1.0) == 1.0  # pulled forward: no change
    assert avoidance.speed_reduction_factor(-2.0, 0.5, 1.0) == pytest.approx(1.0 - 0.5 * math.tanh(2.0))


def test_controller_shifts_path_up_for_an_obstacle_below_and_holds_the_scan():
    n = 4
    params = ControllerParams()
    path = LinePath(np.array([0.0, 0.0, 20.0]), np.array([300.0, 0.0, 20.0]))
    controller = NsbController(
        params, n, path, Formation.regular_polygon(n, 4.0, math.pi / 4), LoadShares.even(n)
    )
    pos = np.column_stack((Formation.regular_polygon(n, 4.0, math.pi / 4).offsets_m(0.0), np.full(n, 26.0)))
    payload = pos.mean(axis=0) - [0.0, 0.0, 6.0]
    # hits 10 m away ahead-below (azimuth -30..30 deg, elevation -30..-10 deg)
    az, el = np.meshgrid(np.radians(np.arange(-30, 31, 5.0)), np.radians(np.arange(-30, -9, 5.0)))
    scan = (np.full(az.size, 10.0), az.ravel(), el.ravel())
    args = (pos, np.zeros((n, 3)), np.zeros(n), payload, np.zeros(3), np.full(n, 12.3))
    _, status = controller.update(0.0, *args, [scan] * n)
    assert status.path_offset_m[2] > 0.1 and abs(status.path_offset_m[1]) < 1e-9
    assert status.path_reference_m[2] == pytest.approx(status.path_point_m[2] + status.path_offset_m[2])
    _, held = controller.update(1 / 60, *args, None)
    assert np.allclose(held.path_offset_m, status.path_offset_m)
    empty = (np.zeros(0), np.zeros(0), np.zeros(0))
    _, cleared = controller.update(2 / 60, *args, [empty] * n)
    assert np.allclose(cleared.path_offset_m, 0.0)
