"""Null-space composition (12)-(15) and the controller built on it."""

import dataclasses
import math

import numpy as np
import pytest

from nsb_transport.control import ControllerParams, Formation, LoadShares, NsbController, nullspace, tasks
from nsb_transport.paths import LinePath, figure_eight_path

PARAMS = ControllerParams()


def _controller(n: int, path=None, params: ControllerParams = PARAMS) -> NsbController:
    path = path or LinePath(np.array([0.0, 0.0, 10.0]), np.array([200.0, 50.0, 30.0]))
    return NsbController(params, n, path, Formation.regular_polygon(n, 4.0), LoadShares.even(n))


def _random_active_jacobian(rng, n):
    q = tasks.configuration(rng.uniform(-3.0, 3.0, size=(n, 3)), rng.uniform(-3.0, 3.0, size=n))
    pairs = tasks.vehicle_pairs(n)
    active = pairs[rng.random(len(pairs)) < 0.6]
    return tasks.distance_jacobian(q, active)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_task1_jacobian_annihilates_its_exact_null_space_projector(n):
    rng = np.random.default_rng(n)
    for _ in range(10):
        j1 = _random_active_jacobian(rng, n)
        pinv = nullspace.pseudo_inverse(j1, 0.0)
        projector = nullspace.null_space_projector(j1, pinv)
        assert np.allclose(projector @ projector, projector, atol=1e-10)
        assert np.allclose(j1 @ projector, 0.0, atol=1e-10)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_damped_pseudo_inverse_is_bounded_and_close_where_well_conditioned(n):
    rng = np.random.default_rng(100 + n)
    damping = PARAMS.pinv_damping
    for _ in range(10):
        j1 = _random_active_jacobian(rng, n)
        if j1.shape[0] == 0:
            continue
        damped = nullspace.pseudo_inverse(j1, damping)
        assert np.linalg.norm(damped, 2) <= 1.0 / (2.0 * damping) + 1e-12
        sigma = np.linalg.svd(j1, compute_uv=False)
        if sigma.min() >= 1.0:
            # lambda^2 / (sigma^2 + lambda^2) <= 4 % of the task lost (ControllerParams.pinv_damping)
            residual = np.linalg.norm(j1 @ damped - np.eye(j1.shape[0]), 2)
            assert residual <= damping**2 / (sigma.min() ** 2 + damping**2) + 1e-12


def test_empty_task1_leaves_task2_untouched():
    empty = np.zeros((0, 16))
    pinv = nullspace.pseudo_inverse(empty, 0.05)
    assert pinv.shape == (16, 0)
    assert np.array_equal(nullspace.null_space_projector(empty, pinv), np.eye(16))
    v2 = np.arange(16.0)
    v1 = nullspace.task1_velocity(pinv, 1.0, np.zeros(0))
    assert np.array_equal(nullspace.compose(v1, empty, pinv, v2), v2)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_task2_demand_is_reproduced_when_relative_rates_sum_to_zero(n):
    rng = np.random.default_rng(10 + n)
    relative = rng.normal(size=(n, 3))
    relative -= relative.mean(axis=0)
    demand = np.concatenate((relative.ravel(), rng.normal(size=3), rng.normal(size=n)))
    j2 = tasks.task2_jacobian(n)
    v2 = nullspace.task2_velocity(np.linalg.pinv(j2), demand)
    assert np.allclose(j2 @ v2, demand)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_active_distance_rates_equal_k_d_times_error_whatever_task2_asks(n):
    rng = np.random.default_rng(20 + n)
    checked = 0
    for _ in range(10):
        j1 = _random_active_jacobian(rng, n)
        if j1.shape[0] == 0 or np.linalg.svd(j1, compute_uv=False).min() < 0.05:
            continue  # infeasible (dependent rows): least squares, tested for finiteness below
        pinv = nullspace.pseudo_inverse(j1, 0.0)
        d_tilde = rng.uniform(0.0, 2.0, size=j1.shape[0])
        v1 = nullspace.task1_velocity(pinv, 1.7, d_tilde)
        for _ in range(3):
            v2 = rng.normal(scale=5.0, size=4 * n)
            v = nullspace.compose(v1, j1, pinv, v2)
            assert np.allclose(j1 @ v, 1.7 * d_tilde, atol=1e-9)
        checked += 1
    assert checked >= 3


def _squares_state(n, offsets, payload_offset=(0.0, 0.0, 0.0)):
    path_start = np.array([0.0, 0.0, 10.0])
    pos = np.column_stack((offsets, np.full(n, 16.0)))
    payload = pos.mean(axis=0) - np.array([0.0, 0.0, 6.0]) + np.asarray(payload_offset)
    return pos, payload, path_start


@pytest.mark.parametrize("n", [2, 4, 6])
def test_controller_without_active_pairs_meets_each_task2_demand(n):
    controller = _controller(n)
    rng = np.random.default_rng(n)
    offsets = Formation.regular_polygon(n, 4.0).offsets_m(0.0) * 1.2 + rng.normal(scale=0.2, size=(n, 2))
    pos, payload, _ = _squares_state(n, offsets - offsets.mean(axis=0), (1.0, -2.0, 0.5))
    yaw = rng.uniform(-3.0, 3.0, size=n)
    payload_vel = np.array([0.3, -0.2, 0.1])
    force = np.full(n, 12.0)
    v_c, status = controller.update(0.0, pos, np.zeros((n, 3)), yaw, payload, payload_vel, force, None)
    assert len(status.active_pairs) == 0 and np.all(status.distance_error_m == 0.0)
    q_dot = v_c.ravel()
    p = PARAMS
    # payload: v* along the path + bounded correction toward the reference + sign * h-dot
    tangent = np.array([200.0, 50.0, 20.0]) / np.linalg.norm([200.0, 50.0, 20.0])
    expected_payload = (
        status.speed_m_s * tangent
        + np.asarray(p.path_gain_m_s)
        * np.tanh(np.asarray(p.path_gain_2_1_m) * (status.path_reference_m - payload))
        + p.swing_rate_gain * (np.zeros(3) - payload_vel)
    )
    assert np.allclose(tasks.payload_jacobian(n) @ q_dot, expected_payload)
    # relative positions: K_r1 tanh(K_r2 error), minus its mean (J_2^+ is a least-squares fit)
    relative = pos - pos.mean(axis=0)
    desired = np.column_stack((Formation.regular_polygon(n, 4.0).offsets_m(0.0), relative[:, 2]))
    rel_demand = p.formation_gain_m_s * np.tanh(p.formation_gain_2_1_m * (desired - relative))
    rel_demand -= rel_demand.mean(axis=0)
    assert np.allclose(tasks.relative_position_jacobian(n) @ q_dot, rel_demand.ravel())
    heading_error = (status.heading_reference_rad - yaw + np.pi) % (2 * np.pi) - np.pi
    assert np.allclose(v_c[:, 3], p.heading_gain_rad_s * np.tanh(p.heading_gain_2_1_rad * heading_error))


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_controller_with_close_pairs_achieves_the_distance_rates(n):
    exact = dataclasses.replace(PARAMS, pinv_damping=0.0, speed_limit_m_s=1e3, yaw_rate_limit_rad_s=1e3)
    controller = _controller(n, params=exact)
    rng = np.random.default_rng(40 + n)
    checked = 0
    for _ in range(8):
        offsets = rng.uniform(-0.6 * n, 0.6 * n, size=(n, 2))
        pos, payload, _ = _squares_state(n, offsets - offsets.mean(axis=0), rng.normal(scale=3.0, size=3))
        v_c, status = controller.update(
            0.0,
            pos,
            rng.normal(size=(n, 3)),
            rng.uniform(-3, 3, n),
            payload,
            rng.normal(size=3),
            np.full(n, 12.0),
            None,
        )
        active = status.active_pairs
        assert len(active) > 0
        q = tasks.configuration(pos, np.zeros(n))
        j1 = tasks.distance_jacobian(q, active)
        if np.linalg.svd(j1, compute_uv=False).min() < 0.05:
            continue
        pairs = tasks.vehicle_pairs(n)
        lookup = {tuple(pair): k for k, pair in enumerate(pairs)}
        d_tilde = np.array([status.distance_error_m[lookup[tuple(pair)]] for pair in active])
        assert np.all(d_tilde > 0.0)  # desired minus actual: the pair is pushed apart
        assert np.allclose(j1 @ v_c.ravel(), PARAMS.distance_gain_1_s * d_tilde, atol=1e-9)
        checked += 1
    assert checked >= 2


@pytest.mark.parametrize(
    "xy",
    [
        np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]),  # collinear
        np.array([[0.0, 0.0], [1.0, 1e-7], [2.0, -1e-7], [3.0, 0.0]]),  # nearly collinear
        np.array([[0.0, 0.0], [0.0, 0.0], [3.0, 0.0], [0.0, 3.0]]),  # coincident x-y
        np.zeros((4, 2)),  # all coincident
    ],
)
def test_rank_deficient_task1_gives_finite_moderate_commands(xy):
    controller = _controller(4)
    pos = np.column_stack((xy - xy.mean(axis=0), 16.0 + np.arange(4.0)))
    v_c, status = controller.update(
        0.0,
        pos,
        np.zeros((4, 3)),
        np.zeros(4),
        pos.mean(axis=0) - [0, 0, 6],
        np.zeros(3),
        np.full(4, 12.0),
        None,
    )
    assert np.all(np.isfinite(v_c))
    assert len(status.active_pairs) > 0
    assert np.max(np.linalg.norm(v_c[:, :3], axis=1)) <= PARAMS.speed_limit_m_s + 1e-9


def test_kinematic_closed_loop_on_the_figure_eight():
    """Perfect vehicles (q' = v_c) and a payload rigidly 6 m below the mean position; (8) and
    (14) as the paper has them, without the turn limit and the path integral (which the 3.6 m
    start error winds up: 0.13 m of overshoot at 20 s, gone by 50 s)."""
    n, cable_m, dt = 4, 6.0, 1.0 / 60.0
    path = figure_eight_path()
    formation = Formation.regular_polygon(n, 4.0, math.pi / 4)
    params = dataclasses.replace(PARAMS, turn_acceleration_max_m_s2=0.0, path_integral_gain_1_s2=0.0)
    controller = NsbController(params, n, path, formation, LoadShares.even(n))
    rng = np.random.default_rng(7)
    start = path.position(0.0)
    pos = np.column_stack((formation.offsets_m(0.0) * 1.2 + rng.normal(scale=0.3, size=(n, 2)), np.zeros(n)))
    pos += start + np.array([3.0, -2.0, cable_m + 1.5])
    pos[:, 2] += rng.normal(scale=0.3, size=n)
    yaw = rng.uniform(-math.pi, math.pi, size=n)
    history = []
    for k in range(int(50.0 / dt)):
        payload = pos.mean(axis=0) - np.array([0.0, 0.0, cable_m])
        v_c, status = controller.update(
            k * dt, pos, np.zeros((n, 3)), yaw, payload, np.zeros(3), np.full(n, 12.3), None
        )
        assert np.max(np.abs(v_c[:, :3])) < 5.0
        pos = pos + dt * v_c[:, :3]
        yaw = yaw + dt * v_c[:, 3]
        assert np.min(status.pair_distance_m) > PARAMS.distance_min_m
        history.append(
            (status.s_m, status.path_error_m, status.formation_error_m.max(), status.heading_error_rad)
        )
    s, path_error, formation_error, heading_error = (np.array(x) for x in zip(*history, strict=True))
    assert path_error[0] > 3.0 and formation_error[0] > 0.3
    settled = slice(int(20.0 / dt), None)
    assert np.max(path_error[settled]) < 0.05
    assert np.max(formation_error[settled]) < 1e-3
    assert np.max(np.abs(heading_error[settled])) < 1e-2
    assert np.all(np.diff(s) > -1e-9)
    speed = (s[-1] - s[int(30.0 / dt)]) / 20.0
    assert speed == pytest.approx(PARAMS.speed_max_m_s, rel=0.02)
