"""The controller kernel (``controller_kernel``) against the plain numpy form of NsbController."""

import dataclasses
import math

import numpy as np
import pytest

from nsb_transport.control import ControllerParams, Formation, LoadShares, NsbController
from nsb_transport.control import controller_kernel as ck
from nsb_transport.paths import LinePath, circle_path, figure_eight_path, waypoint_path
from nsb_transport.paths.paths import HelixPath, Path

TOL = 1e-9
DT_S = 1.0 / 60.0
HANG_M = np.array([0.0, 0.0, 5.5])  # payload below the vehicles' mean


class _OffsetPath(Path):
    """A path kind without array form (Python fallback of the kernel): a shifted line."""

    def __init__(self) -> None:
        self._line = LinePath([0.0, 0.0, 10.0], [40.0, 10.0, 14.0])
        self.length_m, self.closed = self._line.length_m, False

    def _position(self, s):
        return self._line._position(s) + np.array([0.0, 1.0, 0.0])

    def _tangent(self, s):
        return self._line._tangent(s)


def _scan(rng: np.random.Generator, beams: int = 300):
    """Beams with returns inside and outside [D_min, D_max] and no returns (inf)."""
    range_m = rng.uniform(3.0, 25.0, beams)
    range_m[rng.random(beams) < 0.2] = np.inf
    return range_m, rng.uniform(-math.pi, math.pi, beams), rng.uniform(-0.5, 0.5, beams)


def _run_both(path, formation, rho, params, start_s_m, steps=240, seed=0, squeeze=False):
    """Drive the plain controller (vehicles follow v_c exactly, payload hanging with noise) and
    feed the kernel controller the same inputs; yields both outputs per update."""
    rng = np.random.default_rng(seed)
    n = formation.n_vehicles
    plain = NsbController(params, n, path, formation, rho, kernel=False)
    kernel = NsbController(params, n, path, formation, rho, kernel=True)
    centre = path.position(start_s_m) + HANG_M
    offsets = formation.offsets_m(0.0)
    if squeeze:  # vehicles 0 and 1 start 1 m apart: task 1 active
        offsets = offsets.copy()
        offsets[1] = offsets[0] + np.array([1.0, 0.0])
    pos = np.column_stack((centre[:2] + offsets, np.full(n, centre[2]))) + rng.normal(0.0, 0.05, (n, 3))
    yaw = rng.uniform(-math.pi, math.pi, n)
    vel = np.zeros((n, 3))
    for step in range(steps):
        t = step * DT_S
        if squeeze and step == 5:
            pos[2, :2] = pos[3, :2]  # coincident pair: the x-direction fallback of J_d (4)
        payload = pos.mean(axis=0) - HANG_M + rng.normal(0.0, 0.2, 3)
        payload_vel = vel.mean(axis=0) + rng.normal(0.0, 0.1, 3)
        cable_force = 12.0 + rng.normal(0.0, 1.0, n) if step > 2 else np.zeros(n)
        scans = None
        if step % 6 == 0:
            scans = [_scan(rng) if rng.random() < 0.8 else None for _ in range(n)]
        args = (t, pos.copy(), vel.copy(), yaw.copy(), payload, payload_vel, cable_force, scans)
        v_plain, status_plain = plain.update(*args)
        v_kernel, status_kernel = kernel.update(*args)
        yield v_plain, status_plain, v_kernel, status_kernel
        vel = v_plain[:, :3]
        pos = pos + DT_S * vel
        yaw = yaw + DT_S * v_plain[:, 3]


def _assert_same(v_plain, status_plain, v_kernel, status_kernel):
    assert v_kernel.shape == v_plain.shape
    assert np.max(np.abs(v_kernel - v_plain)) < TOL
    for field in dataclasses.fields(status_plain):
        a, b = getattr(status_plain, field.name), getattr(status_kernel, field.name)
        if isinstance(a, np.ndarray):
            assert b.shape == a.shape and b.dtype.kind == a.dtype.kind, field.name
            assert np.all(np.abs(b.astype(float) - a.astype(float)) <= TOL), field.name
        else:
            assert abs(b - a) <= TOL, field.name


def _square() -> Formation:
    return Formation.regular_polygon(4, 4.0, math.pi / 4.0)


CASES = {
    "figure_eight": (figure_eight_path(), 50.0),
    "line_near_its_end": (LinePath([0.0, 0.0, 10.0], [60.0, 20.0, 16.0]), 55.0),
    "closed_circle_across_s0": (circle_path([0.0, 0.0, 12.0], 30.0), 2.0 * math.pi * 30.0 - 1.0),
    "helix": (HelixPath([0.0, 0.0, 10.0], 25.0, 6.0, 2.0), 20.0),
    "waypoints": (waypoint_path([[0, 0, 10], [20, 5, 12], [35, 25, 12], [30, 50, 15]]), 30.0),
    "no_array_form": (_OffsetPath(), 10.0),
}


@pytest.mark.parametrize("case", CASES)
def test_kernel_equals_plain_form_with_obstacles_and_close_pairs(case):
    path, start = CASES[case]
    active_seen = flexed_seen = forced_seen = 0
    for outputs in _run_both(path, _square(), LoadShares.even(4), ControllerParams(), start, squeeze=True):
        _assert_same(*outputs)
        status = outputs[1]
        active_seen += len(status.active_pairs) > 0
        flexed_seen += bool(np.any(status.flexed))
        forced_seen += bool(np.any(status.fictitious_force_world != 0.0))
    # The run went through what it is meant to cover.
    assert active_seen > 0 and flexed_seen > 0 and forced_seen > 0


def test_kernel_equals_plain_form_open_path_reaching_its_end():
    path = LinePath([0.0, 0.0, 10.0], [30.0, 0.0, 10.0])
    # 15 s: the random scans hold the fleet back (readings inside D_min count, near_return_weight).
    statuses = []
    # The smooth end slowdown over 12 m (the default 36 m would take longer than 15 s).
    params = ControllerParams(end_slowdown_distance_m=12.0)
    for outputs in _run_both(path, _square(), LoadShares.even(4), params, 26.0, steps=900):
        _assert_same(*outputs)
        statuses.append(outputs[1])
    assert statuses[-1].s_m > path.length_m - 0.5
    assert statuses[-1].speed_m_s < 0.2 * statuses[0].speed_m_s  # the end slowdown acted


def test_kernel_equals_plain_form_with_changing_formation_and_load_shares():
    square = _square().offsets_m(0.0)

    def offsets(t_s):
        c, s = math.cos(0.2 * t_s), math.sin(0.2 * t_s)
        return (1.0 + 0.1 * t_s) * square @ np.array([[c, s], [-s, c]])

    def shares(t_s):
        rho = np.array([0.25 + 0.05 * math.sin(t_s), 0.25 - 0.05 * math.sin(t_s), 0.3, 0.2])
        return rho / rho.sum()

    params = ControllerParams(force_hold_s=0.0)  # held values replaced by every scan
    for outputs in _run_both(figure_eight_path(), Formation(offsets), LoadShares(shares, 4), params, 100.0):
        _assert_same(*outputs)


def test_kernel_tracker_falls_back_to_the_windowed_search_like_the_plain_tracker():
    # Payload near the centre of a small circle: the projection does not settle in its
    # iterations, so both trackers take the sampled search of the window.
    path = circle_path([0.0, 0.0, 10.0], 3.0)
    plain = NsbController(ControllerParams(), 4, path, _square(), LoadShares.even(4), kernel=False)
    kernel = NsbController(ControllerParams(), 4, path, _square(), LoadShares.even(4), kernel=True)
    rng = np.random.default_rng(3)
    pos = np.column_stack((_square().offsets_m(0.0), np.full(4, 15.5)))
    settled_every_time = True
    for step in range(60):
        payload = np.array([3.0, 0.0, 10.0]) * (0.1 if step > 0 else 1.0) + rng.normal(0.0, 0.3, 3)
        before = plain._tracker.s_m
        args = (step * DT_S, pos, np.zeros((4, 3)), np.zeros(4), payload, np.zeros(3), np.full(4, 12.0), None)
        _assert_same(*plain.update(*args), *kernel.update(*args))
        if before is not None:
            low, high = plain._tracker._bounds(before - 5.0, before + 5.0)
            settled_every_time &= plain._tracker._projected(payload, before, low, high)[1]
    assert not settled_every_time


@pytest.mark.parametrize("case", [c for c in CASES if c != "no_array_form"])
def test_path_arrays_evaluate_like_the_path(case):
    path = CASES[case][0]
    s = np.linspace(-3.0, path.length_m + 3.0, 997)  # beyond both ends: wrapped or clipped
    kind, values, grid_pos, grid_tan = path.arrays()
    pos, tan = np.empty((s.size, 3)), np.empty((s.size, 3))
    ck.path_points(kind, values, grid_pos, grid_tan, s, pos, tan)
    expected_pos, expected_tan = path.position_and_tangent(s)
    assert np.max(np.abs(pos - expected_pos)) < TOL
    assert np.max(np.abs(tan - expected_tan)) < TOL
