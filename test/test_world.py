"""World: obstacle validation, packed layouts, clearance and collision queries against
hand-computed and closed-form distances."""

import math

import numpy as np
import pytest

from nsb_transport.world import Box, Cylinder, World, world_kernel

# Box centred at the origin with half sizes (1, 2, 3); cylinder on (10, 0), R = 2, 0 <= z <= 4.
BOX = Box((0.0, 0.0, 0.0), (2.0, 4.0, 6.0))
CYLINDER = Cylinder((10.0, 0.0), 2.0, height_m=4.0)


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((3.0, 0.0, 0.0), 2.0),  # facing the +x face
        ((0.0, -2.5, 0.0), 0.5),  # facing the -y face
        ((3.0, 5.0, 0.0), math.sqrt(13.0)),  # edge region
        ((3.0, 5.0, 7.0), math.sqrt(29.0)),  # corner region
        ((-3.0, -5.0, -7.0), math.sqrt(29.0)),  # opposite corner
        ((1.0, 0.0, 0.0), 0.0),  # on the surface
        ((0.5, 0.0, 0.0), -0.5),  # inside, nearest face x = 1
        ((0.0, 1.5, 2.9), -0.1),  # inside, nearest face z = 3
        ((0.0, 0.0, 0.0), -1.0),  # centre
    ],
)
def test_box_clearance_hand_computed(point, expected):
    world = World((BOX,))
    assert world.clearance(np.array([point]))[0] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((15.0, 0.0, 2.0), 3.0),  # side
        ((10.0, -4.0, 2.0), 2.0),  # side, along -y
        ((10.0, 0.0, 7.0), 3.0),  # above the top cap
        ((11.0, 0.0, -1.0), 1.0),  # below the bottom cap
        ((13.0, 0.0, 8.0), math.sqrt(17.0)),  # rim region: 1 m out, 4 m up
        ((10.0, 2.0, 4.0), 0.0),  # on the rim
        ((10.5, 0.0, 1.0), -1.0),  # inside, nearest the bottom cap
        ((10.0, 1.9, 2.0), -0.1),  # inside, nearest the side
    ],
)
def test_cylinder_clearance_hand_computed(point, expected):
    world = World((CYLINDER,))
    assert world.clearance(np.array([point]))[0] == pytest.approx(expected, abs=1e-12)


def test_clearance_matches_closest_point_formulas():
    """Outside points: distance to the clamped closest point; inside: minus the nearest face."""
    rng = np.random.default_rng(3)
    box = Box((1.0, -2.0, 3.0), (3.0, 1.5, 4.0))
    cylinder = Cylinder((-4.0, 5.0), 1.5, z_min_m=2.0, height_m=3.0)
    points = rng.uniform(-10.0, 10.0, size=(400, 3))
    world = World((box, cylinder))
    per_obstacle = world.clearance_per_obstacle(points)

    low, high = box.packed()[:3], box.packed()[3:]
    outside = np.linalg.norm(points - np.clip(points, low, high), axis=1)
    inside = -np.min(np.minimum(points - low, high - points), axis=1)
    expected_box = np.where(np.all((points > low) & (points < high), axis=1), inside, outside)
    np.testing.assert_allclose(per_obstacle[:, 0], expected_box, atol=1e-12)

    center = np.array(cylinder.center_xy_m)
    radial = points[:, :2] - center
    r = np.linalg.norm(radial, axis=1)
    closest_xy = center + radial * (np.minimum(r, cylinder.radius_m) / r)[:, None]
    closest_z = np.clip(points[:, 2], 2.0, 5.0)
    outside = np.hypot(np.linalg.norm(points[:, :2] - closest_xy, axis=1), points[:, 2] - closest_z)
    inside = -np.minimum(cylinder.radius_m - r, np.minimum(points[:, 2] - 2.0, 5.0 - points[:, 2]))
    is_inside = (r < cylinder.radius_m) & (points[:, 2] > 2.0) & (points[:, 2] < 5.0)
    np.testing.assert_allclose(per_obstacle[:, 1], np.where(is_inside, inside, outside), atol=1e-12)

    np.testing.assert_allclose(world.clearance(points), per_obstacle.min(axis=1), atol=0.0)


def test_clearance_per_obstacle_follows_obstacle_order():
    other_box = Box((0.0, 30.0, 0.0), (2.0, 2.0, 2.0))
    world = World((CYLINDER, BOX, other_box))
    point = np.array([[0.0, 10.0, 0.5]])
    expected = [math.hypot(10.0, 10.0) - 2.0, 8.0, 19.0]
    np.testing.assert_allclose(world.clearance_per_obstacle(point)[0], expected, atol=1e-12)


def test_collisions_touch_penetrate_and_ground():
    world = World((BOX, CYLINDER), ground_height_m=-10.0)
    points = np.array([[3.0, 0.0, 0.0]] * 3 + [[10.0, 0.0, 6.0], [30.0, 0.0, -9.0], [30.0, 0.0, -9.0]])
    radii = np.array([1.9, 2.0, 2.1, 1.5, 0.5, 1.0])
    # Box clearance 2.0 (miss, touch, penetrate); cylinder top 2 m below; ground 1 m below.
    expected = [False, True, True, False, False, True]
    np.testing.assert_array_equal(world.collisions(points, radii), expected)
    np.testing.assert_allclose(world.height_above_ground(points), points[:, 2] + 10.0)


def test_inside_obstacle_and_empty_world():
    world = World((BOX, CYLINDER))
    points = np.array([[0.0, 0.0, 0.0], [10.0, 1.0, 3.0], [5.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(world.inside_obstacle(points), [True, True, False, True])
    empty = World(ground_height_m=1.0)
    assert np.all(np.isinf(empty.clearance(points)))
    assert empty.clearance_per_obstacle(points).shape == (4, 0)
    np.testing.assert_array_equal(empty.collisions(points, 1.0), [True, False, True, False])


def test_packed_layouts():
    world = World((CYLINDER, BOX, Cylinder((1.0, 2.0), 0.5, z_min_m=-1.0, height_m=2.0)))
    np.testing.assert_array_equal(world.boxes, [[-1.0, -2.0, -3.0, 1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(world.cylinders, [[10.0, 0.0, 2.0, 0.0, 4.0], [1.0, 2.0, 0.5, -1.0, 1.0]])
    assert not world.boxes.flags.writeable


def test_kernel_python_form_matches_jitted():
    rng = np.random.default_rng(5)
    world = World((BOX, CYLINDER))
    points = rng.uniform(-5.0, 15.0, size=(50, 3))
    jitted, plain = np.empty(50), np.empty(50)
    world_kernel.clearance(points, world.boxes, world.cylinders, jitted)
    world_kernel.clearance.py_func(points, world.boxes, world.cylinders, plain)
    np.testing.assert_allclose(plain, jitted, atol=1e-14)
    hit_jit, hit_plain = np.empty(50, np.bool_), np.empty(50, np.bool_)
    radii = np.full(50, 1.0)
    world_kernel.collisions(points, radii, world.boxes, world.cylinders, 0.0, hit_jit)
    world_kernel.collisions.py_func(points, radii, world.boxes, world.cylinders, 0.0, hit_plain)
    np.testing.assert_array_equal(hit_plain, hit_jit)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Box((0.0, 0.0, 0.0), (1.0, 0.0, 1.0)), "size_m"),
        (lambda: Box((0.0, 0.0), (1.0, 1.0, 1.0)), "center_m"),
        (lambda: Box((0.0, math.nan, 0.0), (1.0, 1.0, 1.0)), "center_m"),
        (lambda: Cylinder((0.0, 0.0), -1.0, height_m=2.0), "radius_m"),
        (lambda: Cylinder((0.0, 0.0), 1.0, height_m=0.0), "height_m"),
        (lambda: Cylinder((0.0, 0.0), 1.0, height_m=1.0, z_min_m=math.inf), "z_min_m"),
        (lambda: World(("box",)), "obstacles"),
        (lambda: World(ground_height_m=math.nan), "ground_height_m"),
        (lambda: World((BOX,)).collisions(np.zeros((2, 3)), -1.0), "radii_m"),
        (lambda: World((BOX,)).clearance(np.zeros(3)), "points_enu"),
    ],
)
def test_bad_parameters_raise(make, message):
    with pytest.raises(ValueError, match=message):
        make()
