"""Arc-length paths and the local closest-point tracker (Section IV-C)."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from nsb_transport.paths import (
    ClosestPointTracker,
    HelixPath,
    LinePath,
    circle_path,
    figure_eight_path,
    waypoint_path,
)

R = 60.0


def _figure_eight(t: float) -> np.ndarray:
    return np.array([R * math.cos(t), R * math.sin(2 * t), R * t / (2 * math.pi) + 8.0])


def _figure_eight_speed(t: float) -> float:
    return math.sqrt((R * math.sin(t)) ** 2 + (2 * R * math.cos(2 * t)) ** 2 + (R / (2 * math.pi)) ** 2)


def _all_paths():
    return [
        figure_eight_path(),
        LinePath(np.array([1.0, 2.0, 3.0]), np.array([-4.0, 7.0, 9.0])),
        circle_path(np.array([1.0, -2.0, 10.0]), 7.0, 0.3),
        HelixPath(np.array([0.0, 0.0, 5.0]), 10.0, 4.0, 2.5),
        waypoint_path(np.array([[0.0, 0.0, 5.0], [20.0, 5.0, 8.0], [30.0, 25.0, 12.0], [10.0, 40.0, 10.0]])),
    ]


@pytest.mark.parametrize("path", _all_paths(), ids=lambda p: type(p).__name__)
def test_arc_length_parameterisation_has_unit_speed_and_consistent_tangent(path):
    s = np.linspace(0.01, path.length_m - 0.01, 400)
    h = 1e-4
    derivative = (path.position(s + h) - path.position(s - h)) / (2 * h)
    assert np.allclose(np.linalg.norm(derivative, axis=1), 1.0, atol=1e-6)
    assert np.allclose(derivative, path.tangent(s), atol=1e-6)
    position, tangent = path.position_and_tangent(s)
    assert np.allclose(position, path.position(s)) and np.allclose(tangent, path.tangent(s))
    assert path.position(1.0).shape == (3,) and path.position(s).shape == (400, 3)


def test_figure_eight_matches_the_paper_curve():
    path = figure_eight_path()
    length, _ = quad(_figure_eight_speed, 0.0, 2 * math.pi, limit=200)
    assert path.length_m == pytest.approx(length, abs=1e-6)
    assert 568.0 < path.length_m < 571.0  # paper-notes: about 569 m
    for t in (0.0, 0.4, math.pi / 2, 2.0, 3 * math.pi / 2, 5.5, 2 * math.pi):
        arc, _ = quad(_figure_eight_speed, 0.0, t, limit=200)
        assert np.allclose(path.position(arc), _figure_eight(t), atol=1e-6)


def test_closed_form_paths():
    line = LinePath(np.zeros(3), np.array([3.0, 4.0, 0.0]))
    assert line.length_m == pytest.approx(5.0)
    assert np.allclose(line.position(2.5), [1.5, 2.0, 0.0])
    assert np.allclose(line.position(9.0), [3.0, 4.0, 0.0])  # open paths clip at the end
    helix = HelixPath(np.zeros(3), 2.0, 3.0, 2.0)
    assert helix.length_m == pytest.approx(2 * math.hypot(4 * math.pi, 3.0))
    assert np.allclose(helix.position(helix.length_m), [2.0, 0.0, 6.0])
    circle = circle_path(np.array([0.0, 0.0, 4.0]), 5.0)
    assert circle.closed and circle.length_m == pytest.approx(10 * math.pi)
    assert np.allclose(circle.position(1.0 + circle.length_m), circle.position(1.0))
    assert np.allclose(circle.position(circle.length_m / 4), [0.0, 5.0, 4.0])
    assert circle.wrap_delta(circle.length_m - 1.0) == pytest.approx(-1.0)


def test_waypoint_curve_passes_through_its_waypoints():
    waypoints = np.array([[0.0, 0.0, 5.0], [20.0, 5.0, 8.0], [30.0, 25.0, 12.0], [10.0, 40.0, 10.0]])
    path = waypoint_path(waypoints)
    dense = path.position(np.linspace(0.0, path.length_m, 20001))
    spacing = path.length_m / 20000
    for w in waypoints:
        assert np.min(np.linalg.norm(dense - w, axis=1)) < spacing
    assert np.allclose(path.position(0.0), waypoints[0]) and np.allclose(
        path.position(path.length_m), waypoints[-1]
    )


def test_bad_paths_raise():
    with pytest.raises(ValueError):
        LinePath(np.ones(3), np.ones(3))
    with pytest.raises(ValueError):
        HelixPath(np.zeros(3), -1.0)
    with pytest.raises(ValueError):
        waypoint_path(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    with pytest.raises(ValueError):
        ClosestPointTracker(figure_eight_path(), window_m=1.0, step_m=2.0)


def test_tracker_stays_continuous_along_the_whole_figure_eight():
    path = figure_eight_path()
    rng = np.random.default_rng(3)
    tracker = ClosestPointTracker(path, window_m=5.0, step_m=0.25)
    speed, dt = 2.5, 1.0 / 60.0
    true_s = np.arange(0.0, path.length_m, speed * dt)
    previous = None
    errors = []
    for s in true_s:
        point, tangent = path.position_and_tangent(s)
        normal = np.cross(tangent, [0.0, 0.0, 1.0])
        normal /= np.linalg.norm(normal)
        # Lateral offset of up to 1 m plus noise, perpendicular to the path: closest point stays s.
        offset = math.sin(0.05 * s) * normal + rng.normal(scale=0.02, size=3)
        tracked = tracker.update(point + offset)
        if previous is not None:
            assert abs(tracked - previous) < 0.2
        previous = tracked
        errors.append(tracked - s)
    # Noise along the tangent shifts the closest point by its own size (~0.02 m).
    assert np.max(np.abs(errors)) < 0.1
    assert previous == pytest.approx(true_s[-1], abs=0.1)


def test_tracker_keeps_its_branch_where_a_global_argmin_jumps():
    path = figure_eight_path()
    samples = np.linspace(0.0, path.length_m, 20001)
    dense = path.position(samples)
    s_cross_low, _ = quad(_figure_eight_speed, 0.0, math.pi / 2)  # lower branch over the origin, z = 23 m
    tracker = ClosestPointTracker(path, initial_s_m=s_cross_low - 30.0)
    jumped = False
    for s in np.arange(s_cross_low - 30.0, s_cross_low + 30.0, 0.05):
        # The payload climbs 16 m above its path near the crossing (e.g. avoiding an obstacle):
        # there the upper branch (z = 53 m) becomes the globally closest.
        climb = 16.0 * math.exp(-(((s - s_cross_low) / 10.0) ** 2))
        point = path.position(s) + np.array([0.0, 0.0, climb])
        global_s = samples[np.argmin(np.linalg.norm(dense - point, axis=1))]
        jumped |= abs(global_s - s) > 100.0
        tracked = tracker.update(point)
        assert abs(tracked - s) < 5.0
    assert jumped
