"""Load distribution (7), formation shapes, path speed (8), headings and parameter validation."""

import math

import numpy as np
import pytest

from nsb_transport.cables.cable import TABLE_I_CABLE, straight_cable_payload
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


def _tilted_forces(offsets_m: np.ndarray, slope: np.ndarray) -> tuple[np.ndarray, float]:
    """Cable tensions (n,) [N] of the Table I payload hanging in equilibrium from anchors at
    ``offsets_m`` (n, 2) [m], 20 m up and raised by r_i . ``slope``, and its depth below their mean
    [m] (straight cables of the chains' axial stiffness)."""
    anchors = np.column_stack((offsets_m, 20.0 + offsets_m @ slope))
    payload = straight_cable_payload(anchors)
    stretch_m = np.linalg.norm(anchors - payload, axis=1) - TABLE_I_CABLE.length_m
    axial_n_m = TABLE_I_CABLE.spring_rate_n_m / (TABLE_I_CABLE.n_masses + 1)
    return axial_n_m * np.maximum(stretch_m, 0.0), float(anchors[:, 2].mean() - payload[2])


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_the_tilt_slope_reads_back_how_far_the_formation_is_tilted(n):
    """Tilting a formation moves load to its raised side; ``tilt_slope`` inverts that to the tilt
    (on a line, the part along it) within the straight-cable model's error (measured 6-13 %),
    and the tilt term's rates lower the raised side."""
    offsets = Formation.regular_polygon(n, 4.0, 0.3).offsets_m(0.0)
    shares = np.full(n, 1.0 / n)
    level, _ = _tilted_forces(offsets, np.zeros(2))
    assert np.allclose(level / level.sum(), shares, atol=1e-6)
    for slope in (np.array([0.04, -0.02]), np.array([-0.1, 0.05])):
        force, depth_m = _tilted_forces(offsets, slope)
        read = objectives.tilt_slope(force, shares, offsets, depth_m)
        expected = slope
        if n == 2:
            along = (offsets[0] - offsets[1]) / np.linalg.norm(offsets[0] - offsets[1])
            expected = (slope @ along) * along
        assert np.linalg.norm(read - expected) < 0.15 * np.linalg.norm(expected)
        rates = objectives.tilt_altitude_rates(offsets, read, 3.0, 1.0)
        raised = offsets @ slope
        assert np.all(np.sign(rates[np.abs(raised) > 1e-9]) == -np.sign(raised[np.abs(raised) > 1e-9]))
        assert np.abs(rates).max() < 1.0  # bounded by K_r,1
    assert np.array_equal(objectives.tilt_slope(np.zeros(n), shares, offsets, 5.0), np.zeros(2))


def test_the_tilt_term_tops_up_the_load_laws_own_gain_on_the_tilt():
    """(7)'s own term acts on a tilt through the tilt's static stiffness: measured on the cable
    model (vehicle i raised by r_i . s, the payload balanced again), K_r1 K_r2 k_w1 k_w2,i
    d f_i / d z_i / rho_i is the gain that ``tilt_gain_top_up`` subtracts, and the rest of b is the
    tilt term's."""
    n = 4
    offsets = Formation.regular_polygon(n, 4.0, math.pi / 4).offsets_m(0.0)
    shares = np.full(n, 0.25)
    slope = np.array([0.01, 0.0])
    level, _ = _tilted_forces(offsets, np.zeros(2))
    tilted, depth_m = _tilted_forces(offsets, slope)
    raised_m = offsets @ slope
    stiffness_n_m = (tilted - level)[np.abs(raised_m) > 1e-9] / raised_m[np.abs(raised_m) > 1e-9]
    force_gains = np.full(n, 0.06)  # (7) as printed on the paper's testbed
    measured_own = 1.0 * 0.2 * 0.06 * float(np.mean(stiffness_n_m)) / 0.25

    def top_up(gain_1_s: float) -> float:
        total_n = level.sum()
        return objectives.tilt_gain_top_up(gain_1_s, force_gains, shares, offsets, total_n, depth_m, 1.0, 0.2)

    assert 0.3 < measured_own < 3.0  # the Table I payload's tilt is not negligible for (7)
    assert 3.0 - top_up(3.0) == pytest.approx(measured_own, rel=0.15)
    assert top_up(0.5 * measured_own) == 0.0


def test_kinematic_load_distribution_converges_to_the_shares():
    """Perfect vehicles; a load model where a higher vehicle carries more (f_i = W/n + c dz_i),
    c = 330 N/m as the Table I cables give on the testbed. That model has no payload to move, so
    a tilt is as stiff as the rest: (7)'s tilt term, sized for the soft tilt of a hanging payload
    (``share_tilt_gain_1_s``), is off."""
    n, weight_n, stiffness_n_m, dt = 4, 49.1, 330.0, 1.0 / 60.0
    shares = LoadShares(lambda t: np.full(4, 0.25) if t < 30.0 else np.array([0.4, 0.2, 0.2, 0.2]), n)
    formation = Formation.regular_polygon(n, 4.0, math.pi / 4)
    path = LinePath(np.array([0.0, 0.0, 10.0]), np.array([1000.0, 0.0, 10.0]))
    controller = NsbController(ControllerParams(share_tilt_gain_1_s=0.0), n, path, formation, shares)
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
