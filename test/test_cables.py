"""Validation of the cables and payload model (paper Section VI-B, Table I)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nsb_transport.cables import (
    AirGroundParams,
    CableParams,
    CableState,
    CableSystem,
    CableSystemParams,
    PayloadParams,
    hanging_equilibrium,
)
from nsb_transport.cables import cable_kernel as ck

TABLE_I = CableSystemParams()
SQUARE_ANCHORS = np.array([[2.0, 2.0, 10.0], [-2.0, 2.0, 10.0], [-2.0, -2.0, 10.0], [2.0, -2.0, 10.0]])
CONSERVATIVE = AirGroundParams(air_friction_n_s_m=0.0, drag_enabled=False)
UNDAMPED_CABLE = CableParams(spring_damping_n_s_m=0.0)


def total_weight_n(params: CableSystemParams, n_cables: int) -> float:
    return (params.payload.mass_kg + n_cables * params.cable.mass_kg) * params.env.gravity_m_s2


def run(system: CableSystem, duration_s: float, dt_s: float, wind=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Step with fixed anchors; returns the mean F_i (n, 3) [N] over the run."""
    anchors = system.anchor_pos_enu.copy()
    wind = np.asarray(wind, dtype=float)
    n_steps = round(duration_s / dt_s)
    force_sum = np.zeros((system.n_cables, 3))
    for _ in range(n_steps):
        force_sum += system.step(anchors, anchors, wind, dt_s)
    return force_sum / n_steps


def rotated_about_anchor(system: CableSystem, angle_rad: float) -> None:
    """Rotate the whole cable and payload rigidly about the (single) anchor, around +y."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    anchor = system.anchor_pos_enu[0]
    system.mass_pos_enu[:] = (system.mass_pos_enu - anchor) @ rot.T + anchor
    system.payload_pos_enu[:] = (system.payload_pos_enu - anchor) @ rot.T + anchor


def test_table_i_parameters_and_stable_substeps():
    kp = TABLE_I.kernel()
    assert kp.rest_length_m == pytest.approx(0.15)
    assert TABLE_I.cable.mass_kg == pytest.approx(0.1287)
    assert kp.payload_ground_scale == pytest.approx(4.5 / 0.0033)
    # Highest chain mode 2 sqrt(k/m) = 3482 rad/s: Verlet needs h < 2/omega = 0.57 ms.
    assert TABLE_I.max_frequency_rad_s() == pytest.approx(2.0 * math.sqrt(10000 / 0.0033), rel=2e-3)
    n_sub = TABLE_I.stable_substeps(1e-3)
    assert 1e-3 / n_sub * TABLE_I.max_frequency_rad_s() <= 1.25
    assert n_sub == 3
    with pytest.raises(ValueError, match="n_masses"):
        CableParams(n_masses=0)
    with pytest.raises(ValueError, match="spring_rate_n_m"):
        CableParams(spring_rate_n_m=-1.0)
    with pytest.raises(ValueError, match="payload mass_kg"):
        PayloadParams(mass_kg=0.0)
    with pytest.raises(ValueError, match="max_omega_h"):
        TABLE_I.stable_substeps(1e-3, max_omega_h=2.5)


@pytest.mark.parametrize("n_cables", [1, 4])
def test_energy_conserved_without_damping_and_drag(n_cables):
    """60 s at 1 ms without any dissipation: energy stays within 0.5 % of the energy of the
    motion (the energy above the static equilibrium, a far stricter scale than the total)."""
    anchors = SQUARE_ANCHORS[:n_cables] if n_cables > 1 else np.array([[0.0, 0.0, 10.0]])
    system = CableSystem.hanging(anchors, cable=UNDAMPED_CABLE, env=CONSERVATIVE)
    energy_eq = system.energy_j()
    if n_cables == 1:
        rotated_about_anchor(system, math.radians(10.0))  # pendulum swing, ~4 J
    else:
        system.payload_vel_enu[:] = [0.3, 0.2, 0.1]  # elastic bounce, ~0.3 J
    energy_0 = system.energy_j()
    motion_j = energy_0 - energy_eq
    assert motion_j > 0.2
    deviation = 0.0
    for _ in range(600):
        run(system, 0.1, 1e-3)  # the coupled testbed's 1 ms step, default sub-steps
        deviation = max(deviation, abs(system.energy_j() - energy_0))
    assert deviation < 0.005 * motion_j


def test_static_stretch_is_tension_over_stiffness():
    """A vertical cable settled from unstretched: link j carries the weight below it."""
    cable, payload = CableParams(), PayloadParams()
    env = AirGroundParams(air_friction_n_s_m=2.0)  # strong air friction to settle quickly
    m_count, l0, g = cable.n_masses, cable.rest_length_m, env.gravity_m_s2
    anchor = np.array([[0.0, 0.0, 10.0]])
    heights = 10.0 - l0 * np.arange(1, m_count + 2)
    mass_pos = np.zeros((1, m_count, 3))
    mass_pos[0, :, 2] = heights[:-1]
    state = CableState(mass_pos, np.zeros_like(mass_pos), np.array([0.0, 0.0, heights[-1]]), np.zeros(3))
    system = CableSystem(state, anchor, env=env)
    run(system, 20.0, 0.01)
    below_kg = payload.mass_kg + cable.link_mass_kg * (m_count - np.arange(m_count + 1))
    expected_stretch = below_kg * g / cable.spring_rate_n_m
    np.testing.assert_allclose(system.link_lengths_m()[0] - l0, expected_stretch, rtol=1e-4)
    # The Newton equilibrium gives the same shape.
    eq = hanging_equilibrium(anchor, cable, payload, AirGroundParams())
    assert np.max(np.abs(eq.mass_pos_enu - system.mass_pos_enu)) < 1e-6
    assert eq.payload_pos_enu[2] == pytest.approx(system.payload_pos_enu[2], abs=1e-6)


def test_pendulum_period_of_effective_length():
    """One joint, Table I: small swings have the period 2 pi sqrt(L_eff / g), with L_eff the
    compound-pendulum length I / (m d) of the hanging cable and payload."""
    anchor = np.array([[0.0, 0.0, 10.0]])
    system = CableSystem.hanging(anchor)
    cable, payload, g = TABLE_I.cable, TABLE_I.payload, TABLE_I.env.gravity_m_s2
    depth = np.append(10.0 - system.mass_pos_enu[0, :, 2], 10.0 - system.payload_pos_enu[2])
    masses = np.append(np.full(cable.n_masses, cable.link_mass_kg), payload.mass_kg)
    effective_length_m = np.sum(masses * depth**2) / np.sum(masses * depth)
    rotated_about_anchor(system, math.radians(4.0))
    dt, times, xs = 0.01, [], []
    for k in range(1600):
        run(system, dt, dt)
        times.append((k + 1) * dt)
        xs.append(system.payload_pos_enu[0])
    xs, times = np.array(xs), np.array(times)
    down = np.nonzero((xs[:-1] > 0.0) & (xs[1:] <= 0.0))[0]
    crossings = times[down] + dt * xs[down] / (xs[down] - xs[down + 1])
    assert len(crossings) >= 3
    period_s = np.mean(np.diff(crossings))
    assert period_s == pytest.approx(2.0 * math.pi * math.sqrt(effective_length_m / g), rel=0.03)


def test_payload_on_ground_stays_at_rest():
    """Payload on the ground under a vertical cable: it settles to the static penetration of
    its load and then neither sinks nor slides."""
    cable, payload, env = TABLE_I.cable, TABLE_I.payload, TABLE_I.env
    kp = TABLE_I.kernel()
    m_count, l0, g = cable.n_masses, cable.rest_length_m, env.gravity_m_s2
    # Cable hanging from the anchor with a slack-free, zero-tension last link above the
    # payload, which just touches the ground.
    payload_pos = np.array([1.0, -2.0, env.ground_height_m + 0.5 * payload.edge_m])
    tension_n = cable.link_mass_kg * g * (m_count - np.arange(m_count + 1))
    gaps = l0 + tension_n / cable.spring_rate_n_m
    mass_z = payload_pos[2] + np.cumsum(gaps[::-1])[:m_count][::-1]
    mass_pos = np.zeros((1, m_count, 3))
    mass_pos[0, :, :2] = payload_pos[:2]
    mass_pos[0, :, 2] = mass_z
    anchor = np.array([[payload_pos[0], payload_pos[1], payload_pos[2] + np.sum(gaps)]])
    state = CableState(mass_pos, np.zeros_like(mass_pos), payload_pos.copy(), np.zeros(3))
    system = CableSystem(state, anchor)
    run(system, 10.0, 1e-3)
    z_10 = system.payload_pos_enu[2]
    run(system, 10.0, 1e-3)
    assert abs(system.payload_pos_enu[2] - z_10) < 1e-6  # no sinking
    np.testing.assert_allclose(system.payload_pos_enu[:2], payload_pos[:2], atol=1e-6)
    assert np.linalg.norm(system.payload_vel_enu) < 1e-5
    # Ground force balances weight and the last link: penetration = load / (k_g * scale).
    last_link = system.payload_pos_enu - system.mass_pos_enu[0, -1]
    stretch = np.linalg.norm(last_link) - l0
    cable_pull_up_n = cable.spring_rate_n_m * stretch * (-last_link[2] / np.linalg.norm(last_link))
    penetration = env.ground_height_m - (system.payload_pos_enu[2] - 0.5 * payload.edge_m)
    load_n = payload.mass_kg * g - cable_pull_up_n
    assert penetration == pytest.approx(
        load_n / (env.ground_repulsion_n_m * kp.payload_ground_scale), rel=1e-3
    )
    assert 0.0 < penetration < 1e-3


def test_four_helicopters_share_the_weight():
    """Four joints at the corners of a 4 m square: each carries a quarter of the total weight
    vertically, and the four F_i sum to the weight."""
    system = CableSystem.hanging(SQUARE_ANCHORS)
    payload_0 = system.payload_pos_enu.copy()
    run(system, 1.0, 1e-3)
    forces = run(system, 1.0, 1e-3)
    weight_n = total_weight_n(TABLE_I, 4)
    np.testing.assert_allclose(forces[:, 2], -weight_n / 4.0, rtol=0.01)
    total = forces.sum(axis=0)
    assert total[2] == pytest.approx(-weight_n, rel=0.01)
    assert np.linalg.norm(total[:2]) < 0.01 * weight_n
    norms = np.linalg.norm(forces, axis=1)
    np.testing.assert_allclose(norms, norms[0], rtol=1e-6)  # symmetric
    assert np.linalg.norm(system.payload_pos_enu - payload_0) < 1e-3  # no start-up transient


def test_hanging_in_wind_is_at_rest_and_anchors_carry_all_loads():
    """Equilibrium in an 8.5 m/s wind: no start-up transient, and the F_i sum to the weight
    plus every wind load: drag (18) of 160 links and the payload (air friction acts on the
    velocity over the ground by default, so it is zero at rest)."""
    wind = 8.5 * np.array([-1.0, -1.0, 0.0]) / math.sqrt(2.0)
    system = CableSystem.hanging(SQUARE_ANCHORS, wind_enu=wind)
    payload_0 = system.payload_pos_enu.copy()
    forces = run(system, 1.0, 1e-3, wind)
    assert np.linalg.norm(system.payload_pos_enu - payload_0) < 1e-3
    kp = TABLE_I.kernel()
    drag_n = (160 * kp.link_drag_n_s2_m2 + kp.payload_drag_n_s2_m2) * 8.5**2
    friction_n = 157 * kp.air_friction_n_s_m * 8.5 * kp.air_friction_relative_to_air
    expected = (drag_n + friction_n) * wind / 8.5 - np.array([0.0, 0.0, total_weight_n(TABLE_I, 4)])
    np.testing.assert_allclose(forces.sum(axis=0), expected, rtol=1e-3, atol=1e-3)


def test_payload_drag_matches_equation_18():
    """Payload in an 8.5 m/s wind: drag 0.5 rho v^2 cd A with A the cube face; each link gets
    0.5 rho v^2 cd d l0, half of the first one on the anchor."""
    anchors = np.array([[0.0, 0.0, 10.0]])
    state = hanging_equilibrium(anchors)
    wind = 8.5 * np.array([-1.0, -1.0, 0.0]) / math.sqrt(2.0)
    rho, cd, edge = TABLE_I.env.air_density_kg_m3, TABLE_I.payload.drag_coefficient, TABLE_I.payload.edge_m
    expected_payload_n = 0.5 * rho * 8.5**2 * cd * edge**2
    link_n = 0.5 * rho * 8.5**2 * TABLE_I.cable.drag_coefficient * TABLE_I.cable.diameter_m * 0.15

    def forces(drag: bool, mass_vel: np.ndarray):
        kp = CableSystemParams(env=AirGroundParams(drag_enabled=drag)).kernel()
        mass_f, payload_f, anchor_f = np.zeros_like(mass_vel), np.zeros(3), np.zeros((1, 3))
        ck.compute_forces(
            anchors, np.zeros((1, 3)), state.mass_pos_enu, mass_vel, state.payload_pos_enu, np.zeros(3),
            wind, kp, mass_f, payload_f, anchor_f,
        )  # fmt: skip
        return mass_f, payload_f, anchor_f

    # Last mass moving at twice the wind: the last link's mean relative velocity is zero, so
    # the payload's change is its own drag only.
    vel = np.zeros_like(state.mass_vel_enu)
    vel[0, -1] = 2.0 * wind
    on, off = forces(True, vel), forces(False, vel)
    drag_payload = on[1] - off[1]
    np.testing.assert_allclose(drag_payload, expected_payload_n * wind / 8.5, rtol=1e-12)
    # Everything at rest: 40 links of drag in total, half of the first one on the anchor.
    vel[:] = 0.0
    on, off = forces(True, vel), forces(False, vel)
    total = (on[0] - off[0]).sum(axis=(0, 1)) + (on[1] - off[1]) + (on[2] - off[2])[0]
    unit = wind / 8.5
    np.testing.assert_allclose(total, (40 * link_n + expected_payload_n) * unit, rtol=1e-12)
    np.testing.assert_allclose((on[2] - off[2])[0], 0.5 * link_n * unit, rtol=1e-12)


def test_kelvin_voigt_damps_stretch_rate_only():
    """Axial damper: a link turning rigidly feels no damping; the NeHe option damps it."""
    anchors = np.zeros((1, 3))
    mass_pos = np.array([[[0.15, 0.0, 0.0]]])
    mass_vel = np.array([[[0.0, 1.0, 0.0]]])  # perpendicular to the link
    payload_pos = np.array([0.30, 0.0, 0.0])
    payload_vel = np.array([0.0, 2.0, 0.0])
    results = []
    for axial in (True, False):
        cable = CableParams(n_masses=1, length_m=0.3, damping_along_link=axial)
        kp = CableSystemParams(
            cable=cable, env=AirGroundParams(drag_enabled=False, gravity_m_s2=0.0)
        ).kernel()
        anchor_f = np.zeros((1, 3))
        ck.first_link_forces(anchors, np.zeros((1, 3)), mass_pos, mass_vel, payload_pos, payload_vel,
                             np.zeros(3), kp, anchor_f)  # fmt: skip
        results.append(anchor_f[0])
    np.testing.assert_allclose(results[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(results[1], [0.0, 0.2, 0.0], rtol=1e-12)


def test_long_horizon_stable_with_moving_anchors_and_wind():
    """60 s of Table I at 1 ms with the default sub-steps: anchors flying a circle at 2 m/s,
    8.5 m/s wind from 20 s on. No blow-up, bounded stretch and energy."""
    n_sub = TABLE_I.stable_substeps(1e-3)
    kp = TABLE_I.kernel()
    state = hanging_equilibrium(SQUARE_ANCHORS)
    mass_pos, mass_vel = state.mass_pos_enu.copy(), state.mass_vel_enu.copy()
    payload_pos, payload_vel = state.payload_pos_enu.copy(), state.payload_vel_enu.copy()
    force = np.zeros((4, 3))
    dt, radius, speed = 1e-3, 10.0, 2.0

    def anchors_at(t):
        angle = speed / radius * t
        centre = radius * np.array([math.cos(angle) - 1.0, math.sin(angle), 0.0])
        return SQUARE_ANCHORS + centre

    max_force, max_speed = 0.0, 0.0
    for k in range(60000):
        wind = np.array([-6.0, -6.0, 0.0]) if k * dt >= 20.0 else np.zeros(3)
        ck.advance(anchors_at(k * dt), anchors_at((k + 1) * dt), mass_pos, mass_vel, payload_pos, payload_vel,
                   wind, kp, dt, n_sub, force)  # fmt: skip
        if k % 100 == 0:
            max_force = max(max_force, float(np.max(np.linalg.norm(force, axis=1))))
            max_speed = max(max_speed, float(np.max(np.linalg.norm(mass_vel, axis=2))))
    assert np.all(np.isfinite(mass_pos)) and np.all(np.isfinite(payload_pos))
    # Static 13.9 N per cable; with the wind, air friction on the 156 masses adds ~30 N.
    assert max_force < 100.0
    assert max_speed < 10.0
    anchors = anchors_at(60.0)
    lengths = np.linalg.norm(np.diff(np.concatenate([anchors[:, None], mass_pos,
                                                     np.broadcast_to(payload_pos, (4, 1, 3))], axis=1),
                                     axis=1), axis=2)  # fmt: skip
    assert np.max(lengths) < 0.15 + 100.0 / TABLE_I.cable.spring_rate_n_m  # stretch = tension / k
    assert payload_pos[2] < anchors[0, 2] - 3.0  # still hanging (tilted by the wind)


def test_rk4_at_1ms_is_unstable_where_verlet_substeps_are_not():
    """The paper's RK4 at 1 ms blows the Table I cable up (paper-notes.md)."""
    anchors = np.array([[0.0, 0.0, 10.0]])
    kp = TABLE_I.kernel()
    state = hanging_equilibrium(anchors)
    rng = np.random.default_rng(1)
    kick = 1e-6 * rng.standard_normal(state.mass_pos_enu.shape)

    def derivative(y):
        mass_pos, mass_vel = y[0], y[1]
        mass_f, payload_f, anchor_f = np.zeros_like(mass_pos), np.zeros(3), np.zeros((1, 3))
        ck.compute_forces(anchors, np.zeros((1, 3)), mass_pos, mass_vel, state.payload_pos_enu, np.zeros(3),
                          np.zeros(3), kp, mass_f, payload_f, anchor_f)  # fmt: skip
        return np.stack([mass_vel, mass_f / kp.link_mass_kg])

    y = np.stack([state.mass_pos_enu + kick, np.zeros_like(kick)])  # payload held still
    h = 1e-3
    for _ in range(50):
        k1 = derivative(y)
        k2 = derivative(y + 0.5 * h * k1)
        k3 = derivative(y + 0.5 * h * k2)
        k4 = derivative(y + h * k3)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    rk4_error = np.max(np.abs(y[0] - state.mass_pos_enu))

    mass_pos, mass_vel = state.mass_pos_enu + kick, np.zeros_like(kick)
    payload_pos, payload_vel = state.payload_pos_enu.copy(), np.zeros(3)
    force = np.zeros((1, 3))
    for _ in range(50):
        ck.advance(anchors, anchors, mass_pos, mass_vel, payload_pos, payload_vel, np.zeros(3), kp, h,
                   TABLE_I.stable_substeps(h), force)  # fmt: skip
    verlet_error = np.max(np.abs(mass_pos - state.mass_pos_enu))
    assert rk4_error > 1e3 * np.max(np.abs(kick))
    assert verlet_error < 10.0 * np.max(np.abs(kick))


@pytest.mark.parametrize(("n_cables", "n_masses"), [(1, 10), (8, 39), (3, 80), (8, 80)])
def test_any_number_of_cables_and_masses(n_cables, n_masses):
    angles = 2.0 * math.pi * np.arange(n_cables) / n_cables
    anchors = np.column_stack([2.5 * np.cos(angles), 2.5 * np.sin(angles), np.full(n_cables, 12.0)])
    if n_cables == 1:
        anchors[0, :2] = 0.0
    cable = CableParams(n_masses=n_masses, link_mass_kg=0.1287 / n_masses)
    params = CableSystemParams(cable=cable)
    system = CableSystem.hanging(anchors, cable=cable)
    payload_0 = system.payload_pos_enu.copy()
    forces = run(system, 0.5, 1e-3)
    weight_n = total_weight_n(params, n_cables)
    assert forces.sum(axis=0)[2] == pytest.approx(-weight_n, rel=1e-4)
    np.testing.assert_allclose(forces[:, 2], -weight_n / n_cables, rtol=1e-3)
    assert np.linalg.norm(system.payload_pos_enu - payload_0) < 1e-3
    assert system.substeps_for(1e-3) == params.stable_substeps(1e-3, n_cables=n_cables)


def test_py_func_matches_jitted_advance():
    """The plain-Python kernel and the compiled one agree on a short run that exercises wind,
    moving anchors and ground contact."""
    cable = CableParams(n_masses=5, length_m=1.2)
    kp = CableSystemParams(cable=cable).kernel()
    rng = np.random.default_rng(7)
    anchors = np.array([[0.0, 0.0, 0.9], [0.8, 0.1, 1.0]])
    mass_pos = np.linspace(anchors, [[0.4, 0.0, 0.13]] * 2, 7, axis=1)[:, 1:-1] + 0.01 * rng.standard_normal(
        (2, 5, 3)
    )
    mass_pos[0, 3, 2] = -0.002  # one mass in the ground
    mass_vel = 0.1 * rng.standard_normal((2, 5, 3))
    results = []
    for fn in (ck.advance, ck.advance.py_func):
        mp, mv = mass_pos.copy(), mass_vel.copy()
        pp, pv, force = np.array([0.4, 0.0, 0.12]), np.array([0.0, 0.0, -0.1]), np.zeros((2, 3))
        for k in range(5):
            start = anchors + 0.001 * k
            fn(start, start + 0.001, mp, mv, pp, pv, np.array([-3.0, 1.0, 0.0]), kp, 1e-3, 4, force)
        results.append((mp, mv, pp, pv, force))
    for jitted, plain in zip(results[0], results[1], strict=True):
        np.testing.assert_allclose(jitted, plain, rtol=1e-10, atol=1e-12)


def test_hanging_equilibrium_rejects_impossible_anchors():
    with pytest.raises(ValueError, match="too far apart"):
        hanging_equilibrium(np.array([[-6.5, 0.0, 10.0], [6.5, 0.0, 10.0]]))
    with pytest.raises(ValueError, match="too low"):
        hanging_equilibrium(np.array([[0.0, 0.0, 4.0]]))
    with pytest.raises(ValueError, match="anchor_pos_enu"):
        hanging_equilibrium(np.zeros(3))
