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


def test_force_hold_peak_and_linear_release():
    hold = avoidance.ForceHold(2, 2, 4.0)
    hold.update(0.0, 0, np.array([1.0, -2.0]))
    assert np.allclose(hold.value(1.0), [[0.75, -1.5], [0.0, 0.0]])
    # a weaker reading does not replace the released peak, a stronger one (either sign) does
    hold.update(1.0, 0, np.array([0.5, 1.6]))
    assert np.allclose(hold.value(1.0)[0], [0.75, 1.6])
    assert np.allclose(hold.value(3.0)[0], [0.25, 1.6 * 0.5])
    # exactly zero once released, and no leak to the other vehicle
    assert np.array_equal(hold.value(5.0 + 1e-9), np.zeros((2, 2)))
    plain = avoidance.ForceHold(1, 1, 0.0)
    plain.update(0.0, 0, np.array([2.0]))
    plain.update(0.1, 0, np.array([0.5]))
    assert plain.value(10.0)[0, 0] == 0.5  # hold 0: the latest scan, until the next one
    with pytest.raises(ValueError, match="hold_s"):
        avoidance.ForceHold(1, 1, -1.0)


def _below_scan():
    """Hits 10 m away ahead-below (azimuth -30..30 deg, elevation -30..-10 deg)."""
    az, el = np.meshgrid(np.radians(np.arange(-30, 31, 5.0)), np.radians(np.arange(-30, -9, 5.0)))
    return np.full(az.size, 10.0), az.ravel(), el.ravel()


@pytest.mark.parametrize("hold_s", [0.0, 5.0])
def test_controller_shifts_path_up_for_an_obstacle_below_and_holds_the_force(hold_s):
    n = 4
    params = ControllerParams(force_hold_s=hold_s)
    path = LinePath(np.array([0.0, 0.0, 20.0]), np.array([300.0, 0.0, 20.0]))
    formation = Formation.regular_polygon(n, 4.0, math.pi / 4)
    controller = NsbController(params, n, path, formation, LoadShares.even(n))
    pos = np.column_stack((formation.offsets_m(0.0), np.full(n, 26.0)))
    payload = pos.mean(axis=0) - [0.0, 0.0, 6.0]
    args = (pos, np.zeros((n, 3)), np.zeros(n), payload, np.zeros(3), np.full(n, 12.3))
    _, status = controller.update(0.0, *args, [_below_scan()] * n)
    assert status.path_offset_m[2] > 0.1 and abs(status.path_offset_m[1]) < 1e-9
    assert status.path_reference_m[2] == pytest.approx(status.path_point_m[2] + status.path_offset_m[2])
    # the frontal force of the obstacle ahead slows the payload down (IV-E)
    p = params
    frontal = avoidance.fictitious_force(
        *_below_scan(), p.lidar_range_min_m, p.lidar_range_max_m, p.force_gain_lon, 1.0, 1.0
    )[0]
    assert frontal < 0.0
    reduction = params.speed_reduction_max * math.tanh(params.speed_reduction_force_scale * -frontal)
    assert status.speed_m_s == pytest.approx(params.speed_max_m_s * (1.0 - reduction))
    empty = (np.zeros(0), np.zeros(0), np.zeros(0))
    _, later = controller.update(1.0, *args, [empty] * n)
    if hold_s == 0.0:
        assert np.allclose(later.path_offset_m, 0.0) and np.array_equal(later.fictitious_force_world, 0 * pos)
    else:
        # released linearly: the forces are 4/5 of the scan's; the offset follows (10)
        assert np.allclose(later.fictitious_force_world, 0.8 * status.fictitious_force_world)
        mean_z = later.fictitious_force_world[:, 2].mean()
        expected_z = params.path_offset_gain_m[2] * math.tanh(params.path_offset_force_gain[2] * mean_z)
        assert later.path_offset_m[2] == pytest.approx(expected_z)
        _, released = controller.update(hold_s + 0.01, *args, None)
        assert np.array_equal(released.path_offset_m, np.zeros(3))
        assert np.array_equal(released.fictitious_force_world, np.zeros((n, 3)))
