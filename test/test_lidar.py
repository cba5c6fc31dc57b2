"""3D LiDAR: beam pattern, ranges against analytic distances to box faces, cylinder sides and
caps, spheres and the ground; range and field-of-view limits; yaw (gimbal) rotation; the
kernel's broad phase against a brute-force reference."""

import math

import numpy as np
import pytest

from nsb_transport.frames import wrap_angle
from nsb_transport.sensors import Lidar, LidarParams, lidar_kernel
from nsb_transport.world import Box, Cylinder, World

LIDAR = Lidar()
RANGE = LIDAR.params.range_max_m
POSES = [
    ((0.0, 0.0, 5.0), 0.0),
    ((3.0, -2.0, 8.0), 0.7),
    ((-6.0, 4.0, 1.0), -2.5),
    ((1.0, 1.0, 3.0), math.pi),
]


def world_dirs(yaw: float) -> np.ndarray:
    """Beam directions (m, 3) in ENU for heading yaw [rad]."""
    c, s = math.cos(yaw), math.sin(yaw)
    d = LIDAR.beam_dirs_sensor
    return np.column_stack((c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]))


NO_SPHERES = np.empty((0, 4))
NO_PAYLOAD = np.empty(0)


def cast_all(lidar, pos, yaw, world, spheres=NO_SPHERES, payload_box=NO_PAYLOAD, ground=False):
    ranges = np.empty(lidar.n_beams)
    targets = np.empty(lidar.n_beams, dtype=np.int64)
    lidar_kernel.cast(
        np.asarray(pos, dtype=float),
        yaw,
        lidar.beam_dirs_sensor,
        world.boxes,
        world.cylinders,
        spheres,
        payload_box,
        world.ground_height_m,
        ground,
        lidar.params.range_max_m,
        ranges,
        targets,
    )
    return ranges, targets


def beam_index(azimuth_deg: float, elevation_deg: float) -> int:
    """Index of the beam with these angles [deg] in the default pattern."""
    match = np.isclose(LIDAR.beam_azimuth_rad, math.radians(azimuth_deg)) & np.isclose(
        LIDAR.beam_elevation_rad, math.radians(elevation_deg)
    )
    (index,) = np.flatnonzero(match)
    return int(index)


# Independent references: enumerate faces / caps / side roots instead of the kernel's slabs.
def ref_box(o, d, box, tol=1e-9):
    best = np.full(d.shape[0], np.inf)
    low, high = box[:3], box[3:]
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for plane in (low[axis], high[axis]):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (plane - o[axis]) / d[:, axis]
            p = o + t[:, None] * d
            on_face = np.all(
                (p[:, others] >= low[others] - tol) & (p[:, others] <= high[others] + tol), axis=1
            )
            ok = on_face & (t >= 0.0) & np.isfinite(t)
            best = np.where(ok & (t < best), t, best)
    return best


def ref_cylinder(o, d, cyl, tol=1e-9):
    cx, cy, radius, z_low, z_high = cyl
    best = np.full(d.shape[0], np.inf)
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = (o[0] - cx) * d[:, 0] + (o[1] - cy) * d[:, 1]
    c = (o[0] - cx) ** 2 + (o[1] - cy) ** 2 - radius**2
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        for sign in (-1.0, 1.0):
            t = (-b + sign * np.sqrt(disc)) / a
            z = o[2] + t * d[:, 2]
            ok = (disc >= 0.0) & (t >= 0.0) & (z >= z_low - tol) & (z <= z_high + tol)
            best = np.where(ok & (t < best), t, best)
        for plane in (z_low, z_high):
            t = (plane - o[2]) / d[:, 2]
            p = o + t[:, None] * d
            ok = (t >= 0.0) & np.isfinite(t) & (np.hypot(p[:, 0] - cx, p[:, 1] - cy) <= radius + tol)
            best = np.where(ok & (t < best), t, best)
    return best


def ref_sphere(o, d, sphere):
    rel = o - sphere[:3]
    b = d @ rel
    disc = b * b - (rel @ rel - sphere[3] ** 2)
    best = np.full(d.shape[0], np.inf)
    with np.errstate(invalid="ignore"):
        for sign in (-1.0, 1.0):
            t = -b + sign * np.sqrt(disc)
            best = np.where((disc >= 0.0) & (t >= 0.0) & (t < best), t, best)
    return best


def test_beam_pattern():
    assert LIDAR.n_beams == 180 * 16
    np.testing.assert_allclose(np.linalg.norm(LIDAR.beam_dirs_sensor, axis=1), 1.0, atol=1e-15)
    assert np.all(LIDAR.beam_azimuth_rad > -math.pi) and np.all(LIDAR.beam_azimuth_rad <= math.pi)
    assert np.unique(np.round(np.degrees(LIDAR.beam_azimuth_rad), 9)).size == 180
    np.testing.assert_allclose(np.unique(np.degrees(LIDAR.beam_elevation_rad)), np.linspace(-30, 30, 16))
    # Eq. (9): direction = (cos az cos el, sin az cos el, sin el).
    az, el = LIDAR.beam_azimuth_rad, LIDAR.beam_elevation_rad
    np.testing.assert_allclose(
        LIDAR.beam_dirs_sensor,
        np.column_stack((np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el))),
    )
    assert LIDAR.period_s == pytest.approx(0.1)
    narrow = LidarParams(
        horizontal_fov_deg=90.0,
        horizontal_resolution_deg=0.5,
        vertical_fov_deg=(0, 0),
        vertical_channels=1,
        rate_hz=20,
    )
    narrow = Lidar(narrow)
    np.testing.assert_allclose(np.degrees(narrow.beam_azimuth_rad), np.linspace(-45.0, 45.0, 181))
    assert narrow.period_s == pytest.approx(0.05)


# Half-spaces (thick walls) on each side: the range is (plane - o) / d along the wall's normal.
WALLS = [
    (0, +1, Box((31.0, 0.0, 0.0), (2.0, 400.0, 400.0))),  # face x = 30
    (0, -1, Box((-13.0, 0.0, 0.0), (2.0, 400.0, 400.0))),  # face x = -12
    (1, +1, Box((0.0, 21.0, 0.0), (400.0, 2.0, 400.0))),  # face y = 20
    (1, -1, Box((0.0, -9.0, 0.0), (400.0, 2.0, 400.0))),  # face y = -8
    (2, +1, Box((0.0, 0.0, 16.0), (400.0, 400.0, 2.0))),  # ceiling z = 15
    (2, -1, Box((0.0, 0.0, -3.0), (400.0, 400.0, 2.0))),  # floor box z = -2
]


@pytest.mark.parametrize(("axis", "sign", "wall"), WALLS)
@pytest.mark.parametrize(("pos", "yaw"), POSES)
def test_box_face_ranges_are_analytic(axis, sign, wall, pos, yaw):
    world = World((wall,))
    face = wall.center_m[axis] - sign * 0.5 * wall.size_m[axis]
    d = world_dirs(yaw)[:, axis]
    with np.errstate(divide="ignore"):
        expected = np.where(sign * d > 0.0, (face - pos[axis]) / d, np.inf)
    expected[expected > RANGE] = np.inf
    ranges, targets = cast_all(LIDAR, pos, yaw, world)
    np.testing.assert_allclose(ranges, expected, rtol=1e-12)
    np.testing.assert_array_equal(targets, np.where(np.isfinite(expected), lidar_kernel.TARGET_OBSTACLE, 0))
    assert np.isfinite(expected).any()


@pytest.mark.parametrize(("pos", "yaw"), POSES)
def test_cylinder_side_ranges_are_analytic(pos, yaw):
    """Tall cylinder: range = horizontal distance to the circle / cos(elevation)."""
    center, radius = np.array([12.0, 7.0]), 3.0
    world = World((Cylinder(center, radius, z_min_m=-500.0, height_m=1000.0),))
    heading = LIDAR.beam_azimuth_rad + yaw
    rel = center - np.array(pos[:2])
    along = rel[0] * np.cos(heading) + rel[1] * np.sin(heading)
    across = -rel[0] * np.sin(heading) + rel[1] * np.cos(heading)
    with np.errstate(invalid="ignore"):
        horizontal = along - np.sqrt(radius**2 - across**2)
    expected = np.where(
        (across**2 <= radius**2) & (along > 0.0), horizontal / np.cos(LIDAR.beam_elevation_rad), np.inf
    )
    expected[expected > RANGE] = np.inf
    ranges, _ = cast_all(LIDAR, pos, yaw, world)
    np.testing.assert_allclose(ranges, expected, rtol=1e-10)
    assert np.isfinite(expected).sum() > 16


@pytest.mark.parametrize(("pos", "yaw"), POSES[:2])
def test_cylinder_cap_ranges_are_analytic(pos, yaw):
    """Wide cylinders under / over the sensor: range = height gap / |sin(elevation)| for every
    beam that reaches the cap within range (the caps are wider than the range)."""
    el = LIDAR.beam_elevation_rad
    for gap, z_min, upward in ((4.0, pos[2] - 20.0, False), (6.0, pos[2] + 6.0, True)):
        world = World((Cylinder((2.0, -1.0), 45.0, z_min_m=z_min, height_m=16.0),))
        ranges, targets = cast_all(LIDAR, pos, yaw, world)
        facing = el > 0.0 if upward else el < 0.0
        with np.errstate(divide="ignore"):
            expected = np.where(facing, gap / np.abs(np.sin(el)), np.inf)
        expected[expected > RANGE] = np.inf
        np.testing.assert_allclose(ranges, expected, rtol=1e-12)
        np.testing.assert_array_equal(targets > 0, np.isfinite(expected))
        assert np.isfinite(expected).sum() >= 3 * 180


@pytest.mark.parametrize("seed", range(4))
def test_random_scenes_match_brute_force_reference(seed):
    """Broad phase included: every beam's range and target equal those of a reference that tests
    every target with every beam."""
    rng = np.random.default_rng(seed)
    pos = np.array([0.0, 0.0, rng.uniform(2.0, 10.0)])
    yaw = rng.uniform(-math.pi, math.pi)
    obstacles = []
    for _ in range(5):
        obstacles.append(Box(rng.uniform([-45, -45, -2], [45, 45, 10]), rng.uniform(1.0, 12.0, 3)))
        center, radius = rng.uniform(-45, 45, 2), rng.uniform(0.3, 5.0)
        obstacles.append(Cylinder(center, radius, z_min_m=rng.uniform(-2, 8), height_m=rng.uniform(1, 15)))
    world = World(tuple(obstacles), ground_height_m=rng.uniform(-1.0, 1.0))
    # The sensor may sit inside an obstacle: both the kernel and the reference then see its inner faces.
    spheres = np.column_stack((rng.uniform(-8, 8, (3, 3)) + pos, np.full(3, 0.8)))
    payload_box = np.concatenate((pos + [6.0, -4.0, -2.0] - 0.25, pos + [6.0, -4.0, -2.0] + 0.25))
    d = world_dirs(yaw)
    candidates = [(ref_box(pos, d, b), lidar_kernel.TARGET_OBSTACLE) for b in world.boxes]
    candidates += [(ref_cylinder(pos, d, c), lidar_kernel.TARGET_OBSTACLE) for c in world.cylinders]
    candidates += [(ref_sphere(pos, d, s), lidar_kernel.TARGET_VEHICLE) for s in spheres]
    candidates.append((ref_box(pos, d, payload_box), lidar_kernel.TARGET_PAYLOAD))
    with np.errstate(divide="ignore"):
        ground_t = np.where(d[:, 2] < 0.0, (world.ground_height_m - pos[2]) / d[:, 2], np.inf)
    candidates.append((ground_t, lidar_kernel.TARGET_GROUND))
    all_t = np.array([t for t, _ in candidates])
    codes = np.array([code for _, code in candidates])
    expected = all_t.min(axis=0)
    expected_target = np.where(expected <= RANGE, codes[all_t.argmin(axis=0)], 0)
    expected[expected > RANGE] = np.inf
    ranges, targets = cast_all(LIDAR, pos, yaw, world, spheres, payload_box, ground=True)
    np.testing.assert_allclose(ranges, expected, rtol=1e-9)
    np.testing.assert_array_equal(targets, expected_target)
    assert len(set(targets.tolist())) >= 3


def test_nothing_beyond_range_or_outside_the_field_of_view():
    pos = np.array([0.0, 0.0, 8.0])
    world = World(
        (
            Box((30.0, 0.0, 8.0), (2.0, 60.0, 60.0)),  # partly beyond 40 m
            Box((0.0, 0.0, 11.0), (0.5, 0.5, 1.0)),  # straight overhead: only above +60 deg
            Cylinder((0.0, -25.0), 4.0, height_m=40.0),
            Box((0.0, 41.5, 8.0), (2.0, 2.0, 2.0)),  # nearest point 40.5 m away
        )
    )
    scan = LIDAR.scan(pos, 0.4, world, np.array([[3.0, 3.0, 8.5]]), np.array([10.0, 0.0, 4.0]), 0.5)
    assert scan.range_m.size > 100
    assert np.all(scan.range_m <= RANGE)
    np.testing.assert_allclose(np.linalg.norm(scan.points_sensor, axis=1), scan.range_m, rtol=1e-12)
    assert np.all(np.abs(scan.elevation_rad) <= math.radians(30.0) + 1e-12)
    x, y, z = scan.points_sensor.T
    np.testing.assert_allclose(np.arctan2(z, np.hypot(x, y)), scan.elevation_rad, atol=1e-12)
    np.testing.assert_allclose(np.arctan2(y, x), scan.azimuth_rad, atol=1e-12)
    # Every obstacle return lies on an obstacle surface; the overhead and far boxes give none.
    obstacle_points = scan.points_enu()[scan.target == lidar_kernel.TARGET_OBSTACLE]
    per_obstacle = world.clearance_per_obstacle(obstacle_points)
    np.testing.assert_allclose(per_obstacle.min(axis=1), 0.0, atol=1e-9)
    assert np.all(np.abs(per_obstacle[:, 1]) > 1e-6) and np.all(np.abs(per_obstacle[:, 3]) > 1e-6)


@pytest.mark.parametrize("yaw", [0.0, 0.5, math.pi / 2, -2.0, 3.0])
def test_yaw_rotation_obstacle_due_north(yaw):
    """An obstacle due north appears at azimuth 90 deg - yaw in the sensor frame."""
    pos = np.array([2.0, -1.0, 6.0])
    world = World((Cylinder((2.0, 19.0), 2.0, height_m=12.0),))
    scan = LIDAR.scan(pos, yaw, world)
    assert scan.range_m.size > 0
    expected = wrap_angle(math.pi / 2 - yaw)
    offsets = np.array([wrap_angle(a - expected) for a in scan.azimuth_rad])
    assert np.all(np.abs(offsets) <= math.asin(2.0 / 20.0))
    assert abs(np.mean(offsets)) <= math.radians(LIDAR.params.horizontal_resolution_deg)
    np.testing.assert_allclose(world.clearance(scan.points_enu()), 0.0, atol=1e-9)


@pytest.mark.parametrize("ground_height", [0.0, 2.5])
def test_ground_returns_only_when_enabled(ground_height):
    pos = np.array([4.0, -3.0, 10.5])
    world = World(ground_height_m=ground_height)
    assert LIDAR.scan(pos, 0.3, world).range_m.size == 0
    lidar = Lidar(LidarParams(include_ground=True))
    scan = lidar.scan(pos, 0.3, world)
    h = pos[2] - ground_height
    el = lidar.beam_elevation_rad
    visible = (el < 0.0) & (h / np.sin(-np.minimum(el, -1e-3)) <= RANGE)
    assert scan.range_m.size == visible.sum() > 0
    assert np.all(scan.target == lidar_kernel.TARGET_GROUND)
    np.testing.assert_allclose(scan.range_m, h / np.sin(-scan.elevation_rad), rtol=1e-12)
    np.testing.assert_allclose(scan.points_enu()[:, 2], ground_height, atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, -1.1])
def test_vehicles_and_payload_detected_at_analytic_ranges(yaw):
    pos = np.array([5.0, 5.0, 8.0])
    r = LIDAR.params.vehicle_radius_m
    # A vehicle 10 m along the beam (azimuth 0, elevation +2 deg) and one along (-90 deg, -2 deg).
    beam_a = beam_index(0.0, 2.0)
    beam_b = beam_index(-90.0, -2.0)
    d = world_dirs(yaw)
    vehicles = np.array([pos + 10.0 * d[beam_a], pos + 6.0 * d[beam_b]])
    # Payload cube (edge 0.6 m) whose near face is hit head-on by the beam (az 180, el -30 deg).
    beam_p = beam_index(180.0, -30.0)
    edge = 0.6
    axis_back = -np.array([math.cos(yaw), math.sin(yaw), 0.0])  # sensor -x in the world
    payload = pos + 12.0 * np.cos(math.pi / 6) * axis_back + (edge / 2) * axis_back
    payload[2] = pos[2] - 12.0 * np.sin(math.pi / 6)
    if yaw == -1.1:
        # A rotated cube is not axis-aligned with the sensor: check only that the payload returns.
        payload = pos + 8.0 * d[beam_p]
    scan = LIDAR.scan(pos, yaw, World(), vehicles, payload, edge)
    ranges, targets = cast_all(
        LIDAR,
        pos,
        yaw,
        World(),
        np.column_stack((vehicles, np.full(2, r))),
        np.concatenate((payload - edge / 2, payload + edge / 2)),
    )
    assert ranges[beam_a] == pytest.approx(10.0 - r, rel=1e-12)
    assert ranges[beam_b] == pytest.approx(6.0 - r, rel=1e-12)
    assert targets[beam_a] == targets[beam_b] == lidar_kernel.TARGET_VEHICLE
    assert targets[beam_p] == lidar_kernel.TARGET_PAYLOAD
    if yaw != -1.1:
        # Axis-aligned sensor and cube: the near face is 12 cos(30 deg) m away horizontally.
        assert ranges[beam_p] == pytest.approx(12.0, rel=1e-12)
    # Vehicle returns lie on the vehicle spheres; the scan reports the same hits as the kernel.
    on_vehicle = scan.points_enu()[scan.target == lidar_kernel.TARGET_VEHICLE]
    gaps = np.linalg.norm(on_vehicle[:, None, :] - vehicles[None], axis=2).min(axis=1)
    np.testing.assert_allclose(gaps, r, atol=1e-9)
    np.testing.assert_allclose(np.sort(scan.range_m), np.sort(ranges[np.isfinite(ranges)]))
    hidden = Lidar(LidarParams(detect_payload=False)).scan(pos, yaw, World(), vehicles, payload, edge)
    assert lidar_kernel.TARGET_PAYLOAD not in hidden.target
    assert lidar_kernel.TARGET_PAYLOAD not in LIDAR.scan(pos, yaw, World(), vehicles).target


def test_vehicle_occludes_wall():
    pos = np.array([0.0, 0.0, 8.0])
    world = World((Box((21.0, 0.0, 8.0), (2.0, 40.0, 40.0)),))
    beam = beam_index(0.0, 2.0)
    vehicle = pos + 5.0 * LIDAR.beam_dirs_sensor[beam]
    spheres = np.array([[*vehicle, 0.8]])
    ranges, targets = cast_all(LIDAR, pos, 0.0, world, spheres)
    assert ranges[beam] == pytest.approx(4.2, rel=1e-12) and targets[beam] == lidar_kernel.TARGET_VEHICLE
    alone, _ = cast_all(LIDAR, pos, 0.0, world)
    assert alone[beam] == pytest.approx(20.0 / math.cos(math.radians(2)), rel=1e-12)


def test_python_form_matches_jitted():
    pos = np.array([1.0, 2.0, 6.0])
    world = World((Box((15.0, 0.0, 4.0), (4.0, 6.0, 8.0)), Cylinder((-5.0, 12.0), 2.0, height_m=10.0)))
    spheres = np.array([[4.0, 2.0, 6.0, 0.8], [1.0, -3.0, 6.5, 0.8]])
    payload_box = np.array([4.7, -1.3, 4.5, 5.3, -0.7, 5.1])  # 13.5 deg below the horizon
    args = (
        pos,
        0.8,
        LIDAR.beam_dirs_sensor,
        world.boxes,
        world.cylinders,
        spheres,
        payload_box,
        0.0,
        True,
        RANGE,
    )
    jit_r, jit_t = np.empty(LIDAR.n_beams), np.empty(LIDAR.n_beams, dtype=np.int64)
    py_r, py_t = np.empty(LIDAR.n_beams), np.empty(LIDAR.n_beams, dtype=np.int64)
    lidar_kernel.cast(*args, jit_r, jit_t)
    lidar_kernel.cast.py_func(*args, py_r, py_t)
    np.testing.assert_array_equal(py_t, jit_t)
    np.testing.assert_allclose(py_r, jit_r, rtol=1e-14)
    assert set(jit_t.tolist()) == {0, 1, 2, 3, 4}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"horizontal_fov_deg": 400.0}, "horizontal_fov_deg"),
        ({"horizontal_resolution_deg": 0.7}, "horizontal_resolution_deg"),
        ({"horizontal_resolution_deg": -1.0}, "horizontal_resolution_deg"),
        ({"vertical_fov_deg": (30.0, -30.0)}, "vertical_fov_deg"),
        ({"vertical_channels": 0}, "vertical_channels"),
        ({"vertical_channels": 1}, "vertical_channels"),
        ({"range_max_m": 0.0}, "range_max_m"),
        ({"rate_hz": math.inf}, "rate_hz"),
        ({"vehicle_radius_m": -0.1}, "vehicle_radius_m"),
    ],
)
def test_bad_parameters_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LidarParams(**kwargs)


def test_bad_scan_arguments_raise():
    with pytest.raises(ValueError, match="payload_edge_m"):
        LIDAR.scan(np.zeros(3), 0.0, World(), None, np.ones(3), 0.0)
    with pytest.raises(ValueError, match="sensor_pos_enu"):
        LIDAR.scan(np.zeros(2), 0.0, World())
