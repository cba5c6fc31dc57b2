"""Load distribution (7), formation shapes, path speed (8), headings and parameter validation."""

import math

import numpy as np
import pytest

from nsb_transport.control import ControllerParams, Formation, LoadShares, NsbController, objectives
from nsb_transport.paths import LinePath


@pytest.mark.parametrize(
    "shares",
    [[0.5, 0.5, 0.1], [0.5, 0.6, -0.1], [0.0, 0.5, 0.5], [0.3, 0.3, 0.3], [0.5, 0.5], [np.nan, 0.5, 0.5]],
)
def test_bad_load_shares_raise(shares):
    with pytest.raises(ValueError):
        LoadShares(shares, 3)


def test_time_varying_load_shares_are_validated_when_used():
    shares = LoadShares(lambda t: [0.25] * 4 if t < 10.0 else [0.4, 0.2, 0.2, 0.1], 4)
    assert np.allclose(shares.at(5.0), 0.25)
    with pytest.raises(ValueError):
        shares.at(11.0)


def test_equation_7_sends_the_overloaded_vehicle_down():
    relative_z = np.array([0.2, -0.1, 0.0, -0.1])
    force = np.array([15.0, 12.0, 11.0, 11.0])  # vehicle 0 carries more than 1/4 of 49 N
    rho = np.full(4, 0.25)
    desired = objectives.desired_relative_altitudes(relative_z, force, rho, 0.5, 0.1)
    excess = force / rho - force.sum()
    assert np.allclose(desired, relative_z - 0.5 * np.tanh(0.1 * excess))
    assert desired[0] < relative_z[0]
    assert np.all(desired[2:] > relative_z[2:])
    # at its share nothing moves, whatever the share
    rho = np.array([0.4, 0.2, 0.2, 0.2])
    assert np.allclose(
        objectives.desired_relative_altitudes(relative_z, 50.0 * rho, rho, 0.5, 0.1), relative_z
    )


def test_moving_average_is_the_mean_of_the_last_window():
    rng = np.random.default_rng(1)
    samples = rng.normal(size=(200, 3))
    average = objectives.MovingAverage(3, 7)
    for k, sample in enumerate(samples):
        value = average.update(sample)
        assert np.allclose(value, samples[max(0, k - 6) : k + 1].mean(axis=0))


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_regular_polygon_has_the_requested_side(n):
    offsets = Formation.regular_polygon(n, 4.0, 0.3).offsets_m(0.0)
    assert offsets.shape == (n, 2) and np.allclose(offsets.mean(axis=0), 0.0)
    sides = np.linalg.norm(offsets - np.roll(offsets, -1, axis=0), axis=1)
    assert np.allclose(sides, 4.0)


def test_paper_square_is_axis_aligned_and_formations_validate():
    square = Formation.regular_polygon(4, 4.0, math.pi / 4).offsets_m(0.0)
    assert np.allclose(np.abs(square), 2.0)
    with pytest.raises(ValueError):
        Formation(np.array([[1.0, 0.0], [0.0, 0.0]]))  # not centred
    with pytest.raises(ValueError):
        Formation.regular_polygon(4, -1.0)
    with pytest.raises(ValueError):
        NsbController(
            ControllerParams(),
            3,
            LinePath(np.zeros(3), np.ones(3)),
            Formation.regular_polygon(3, 2.0),
            LoadShares.even(3),
        )  # closer than d_min = 2.5 m


def test_time_varying_formation_rates():
    def rotating(t):
        a = 0.2 * t
        return 3.0 * np.array([[math.cos(a), math.sin(a)], [-math.cos(a), -math.sin(a)]])

    formation = Formation(rotating)
    rate = formation.rates_m_s(2.0)
    a = 0.4
    assert np.allclose(
        rate, 0.6 * np.array([[-math.sin(a), math.cos(a)], [math.sin(a), -math.cos(a)]]), atol=1e-6
    )


def test_speed_law_and_path_velocity():
    assert objectives.desired_speed(2.5, 1.0, 0.5, 0.0) == 2.5
    speeds = [
        objectives.desired_speed(2.5, 1.0, 0.5, e) for e in np.linspace(0.0, 50.0, 30)
    ]  # saturates: non-increasing
    assert np.all(np.diff(speeds) <= 0.0) and speeds[-1] == pytest.approx(1.25, rel=1e-6)
    rng = np.random.default_rng(2)
    for tangent in rng.normal(size=(20, 3)):
        tangent /= np.linalg.norm(tangent)
        psi, theta = objectives.path_angles(tangent)
        assert np.allclose(objectives.path_velocity(1.7, psi, theta), 1.7 * tangent)  # v* order fixed


def test_heading_errors_are_wrapped():
    errors = objectives.heading_errors(math.pi - 0.1, np.array([-math.pi + 0.1, 0.0, math.pi - 0.1]))
    assert np.allclose(errors, [-0.2, math.pi - 0.1, 0.0])
    assert objectives.wrap_angles(np.array([math.pi, -math.pi, 3 * math.pi])) == pytest.approx([math.pi] * 3)


@pytest.mark.parametrize(
    "field, value",
    [
        ("speed_max_m_s", 0.0),
        ("distance_min_m", -1.0),
        ("lidar_range_min_m", 30.0),
        ("force_filter_window", 0),
        ("path_gain_m_s", (1.0, 1.0)),
        ("speed_reduction_max", 1.5),
        ("swing_rate_gain", 7.0),
    ],
)
def test_bad_parameters_raise(field, value):
    with pytest.raises(ValueError):
        ControllerParams(**{field: value})


def test_kinematic_load_distribution_converges_to_the_shares():
    """Perfect vehicles; a load model where a higher vehicle carries more (f_i = W/n + c dz_i),
    c = 330 N/m as the Table I cables give on the testbed."""
    n, weight_n, stiffness_n_m, dt = 4, 49.1, 330.0, 1.0 / 60.0
    shares = LoadShares(lambda t: np.full(4, 0.25) if t < 30.0 else np.array([0.4, 0.2, 0.2, 0.2]), n)
    formation = Formation.regular_polygon(n, 4.0, math.pi / 4)
    path = LinePath(np.array([0.0, 0.0, 10.0]), np.array([1000.0, 0.0, 10.0]))
    controller = NsbController(ControllerParams(), n, path, formation, shares)
    pos = np.column_stack((formation.offsets_m(0.0), 16.0 + np.array([0.03, -0.02, 0.01, -0.02])))
    measured = {}
    for k in range(int(70.0 / dt)):
        t = k * dt
        relative_z = pos[:, 2] - pos[:, 2].mean()
        force = weight_n / n + stiffness_n_m * relative_z
        payload = pos.mean(axis=0) - np.array([0.0, 0.0, 6.0])
        v_c, status = controller.update(
            t, pos, np.zeros((n, 3)), np.zeros(n), payload, np.zeros(3), force, None
        )
        pos = pos + dt * v_c[:, :3]
        if abs(t - 29.0) < dt / 2 or abs(t - 69.0) < dt / 2:
            measured[round(t)] = force / force.sum()
    assert np.allclose(measured[29], 0.25, atol=0.005)
    assert np.allclose(measured[69], [0.4, 0.2, 0.2, 0.2], atol=0.005)


def test_end_slowdown_profiles():
    """x (2 - x) leaves nu* at full speed with zero slope where the slowdown begins (no jump in
    the braking), brakes at most 0.77 nu*^2 / D and approaches the end at twice linear's rate."""
    factor = objectives.end_slowdown_factor
    assert factor(50.0, 36.0, True) == factor(36.0, 36.0, True) == 1.0
    assert factor(0.0, 36.0, True) == factor(-1.0, 36.0, True) == 0.0
    assert factor(35.99, 36.0, True) == pytest.approx(1.0, abs=1e-6)
    assert factor(0.01, 36.0, True) == pytest.approx(2.0 * factor(0.01, 36.0, False), rel=1e-3)
    assert factor(6.0, 12.0, False) == 0.5
    # Deceleration nu dnu/ds of the stop at 2 m/s over 36 m: zero at its start, peak 0.77 v^2 / D.
    remaining = np.linspace(0.0, 36.0, 36001)
    speed = 2.0 * np.array([factor(d, 36.0, True) for d in remaining])
    decel = speed * np.gradient(speed, remaining)
    assert decel[-1] == pytest.approx(0.0, abs=1e-3)
    assert decel.max() == pytest.approx(0.7698 * 4.0 / 36.0, rel=2e-3)
    linear = 2.0 * remaining / 36.0
    assert (linear * np.gradient(linear, remaining))[-2] == pytest.approx(4.0 / 36.0, rel=1e-3)
