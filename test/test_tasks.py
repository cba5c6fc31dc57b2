"""Task variables and Jacobians of Section III against finite differences."""

import numpy as np
import pytest

from nsb_transport.control import tasks

STEP = 1e-6


def _random_configuration(rng: np.random.Generator, n: int) -> np.ndarray:
    pos = rng.uniform(-5.0, 5.0, size=(n, 3))
    yaw = rng.uniform(-np.pi, np.pi, size=n)
    return tasks.configuration(pos, yaw)


def _finite_difference(function, q: np.ndarray) -> np.ndarray:
    columns = []
    for k in range(q.size):
        dq = np.zeros_like(q)
        dq[k] = STEP
        columns.append((function(q + dq) - function(q - dq)) / (2.0 * STEP))
    return np.column_stack(columns)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_jacobians_match_finite_differences(n):
    rng = np.random.default_rng(100 + n)
    h = rng.normal(size=3)
    pairs = tasks.vehicle_pairs(n)
    for _ in range(5):
        q = _random_configuration(rng, n)
        assert np.allclose(
            tasks.relative_position_jacobian(n), _finite_difference(tasks.relative_positions, q), atol=1e-7
        )
        assert np.allclose(
            tasks.payload_jacobian(n),
            _finite_difference(lambda x: tasks.payload_position(x, h), q),
            atol=1e-7,
        )
        assert np.allclose(
            tasks.distance_jacobian(q, pairs),
            _finite_difference(lambda x: tasks.xy_distances(x, pairs), q),
            atol=1e-6,
        )
        assert np.allclose(tasks.heading_jacobian(n), _finite_difference(tasks.headings, q), atol=1e-7)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_task_variables_are_what_they_say(n):
    rng = np.random.default_rng(n)
    q = _random_configuration(rng, n)
    pos, yaw = tasks.split_configuration(q)
    assert np.allclose(tasks.configuration(pos, yaw), q)
    relative = tasks.relative_positions(q).reshape(n, 3)
    assert np.allclose(relative.sum(axis=0), 0.0)
    assert np.allclose(relative + pos.mean(axis=0), pos)
    pairs = tasks.vehicle_pairs(n)
    assert len(pairs) == n * (n - 1) // 2 and np.all(pairs[:, 0] < pairs[:, 1])
    d = tasks.xy_distances(q, pairs)
    for (i, j), dij in zip(pairs, d, strict=True):
        assert dij == pytest.approx(np.hypot(*(pos[i, :2] - pos[j, :2])))


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_task2_jacobian_has_full_column_rank(n):
    j2 = tasks.task2_jacobian(n)
    assert j2.shape == (4 * n + 3, 4 * n)
    assert np.linalg.matrix_rank(j2) == 4 * n
    assert np.allclose(np.linalg.pinv(j2) @ j2, np.eye(4 * n))
    # paper-notes: J_r alone has rank 3(n-1) (relative positions sum to zero).
    assert np.linalg.matrix_rank(tasks.relative_position_jacobian(n)) == 3 * (n - 1)


def test_distance_jacobian_of_coincident_pair_is_finite_unit_row():
    pos = np.array([[1.0, 2.0, 0.0], [1.0, 2.0, 3.0], [5.0, 2.0, 0.0]])
    q = tasks.configuration(pos, np.zeros(3))
    pairs = tasks.vehicle_pairs(3)
    jac = tasks.distance_jacobian(q, pairs)
    assert np.all(np.isfinite(jac))
    assert np.allclose(np.linalg.norm(jac, axis=1), np.sqrt(2.0))
    # only x-y columns of the pair's two vehicles are non-zero
    for row, (i, j) in zip(jac, pairs, strict=True):
        mask = np.zeros(12, dtype=bool)
        mask[[4 * i, 4 * i + 1, 4 * j, 4 * j + 1]] = True
        assert np.all(row[~mask] == 0.0)
