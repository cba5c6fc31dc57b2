"""X-Cell .60 kernel: rigid-body invariants, load terms (paper 17), inflow, servos, print-error
decisions of the reference (4.1: side gust), jit vs plain Python, and a timing printout."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from numba import njit

from nsb_transport.frames import euler_to_quat, quat_to_rotmat
from nsb_transport.vehicles.xcell60 import dynamics_kernel as xk
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.vehicles.xcell60.trim import hover_trim

ZERO3 = np.zeros(3)


def generic_state(kp) -> tuple[np.ndarray, np.ndarray]:
    """A state away from every symmetry: attitude, velocity, rates, flapping, servo transients."""
    s = np.zeros(xk.STATE_SIZE)
    s[xk.I_POS : xk.I_POS + 3] = [3.0, -2.0, -10.0]
    s[xk.I_VEL : xk.I_VEL + 3] = [4.0, -1.5, 0.7]
    s[xk.I_QUAT : xk.I_QUAT + 4] = euler_to_quat(0.2, -0.15, 0.9)
    s[xk.I_RATES : xk.I_RATES + 3] = [0.3, -0.2, 0.25]
    s[xk.I_A1], s[xk.I_B1] = 0.01, -0.02
    s[xk.I_OMEGA], s[xk.I_GOV] = 160.0, 27.0
    cmd = np.array([0.09, 0.01, -0.02, 0.05, 167.0])
    xk.servo_steady_state(s, cmd, kp)
    s[xk.I_SERVO_COL + xk.SERVO_RATE] = 0.3
    s[xk.I_SERVO_LAT + xk.SERVO_OUT] = -0.01
    s[xk.I_SERVO_TAIL + xk.SERVO_RATE] = -0.2
    return s, cmd


def test_bad_parameters_raise_value_error() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        XCellParams(mass_kg=-1.0)
    with pytest.raises(ValueError, match="inflow_newton_damping"):
        XCellParams(inflow_newton_damping=1.5)
    with pytest.raises(ValueError, match="inflow_max_iterations"):
        XCellParams(inflow_max_iterations=0)
    with pytest.raises(ValueError, match="governor_enabled"):
        XCellParams(governor_enabled=1)


def test_plain_python_equals_jit() -> None:
    kp = XCellParams().kernel()
    s, cmd = generic_state(kp)
    wind = np.array([-2.0, 3.0, 0.5])
    load = np.array([1.0, -2.0, 12.0])
    d_jit = xk.derivative(s, cmd, wind, load, kp)
    d_py = xk.derivative.py_func(s, cmd, wind, load, kp)
    np.testing.assert_allclose(d_py, d_jit, rtol=1e-12, atol=1e-12)
    # The whole model body in plain Python (inflow, servos, every component).
    dx, out = np.empty(xk.STATE_SIZE), np.empty(xk.N_OUTPUTS)
    xk._evaluate.py_func(s, cmd, wind, load, kp, dx, out, True)
    np.testing.assert_allclose(dx, d_jit, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out, xk.outputs(s, cmd, wind, load, kp), rtol=1e-12, atol=1e-12)
    a, b = s.copy(), s.copy()
    for _ in range(5):
        a = xk.rk4_step(a, cmd, wind, load, kp, 0.001)
        b = xk.rk4_step.py_func(b, cmd, wind, load, kp, 0.001)
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)


def _invariants(s: np.ndarray, kp) -> tuple[float, np.ndarray, np.ndarray]:
    inertia = np.diag([kp.inertia_xx_kg_m2, kp.inertia_yy_kg_m2, kp.inertia_zz_kg_m2])
    v, w = s[xk.I_VEL : xk.I_VEL + 3], s[xk.I_RATES : xk.I_RATES + 3]
    R = quat_to_rotmat(s[xk.I_QUAT : xk.I_QUAT + 4])
    energy = 0.5 * kp.mass_kg * v @ v + 0.5 * w @ inertia @ w
    return energy, R @ (inertia @ w), kp.mass_kg * (R @ v)


def test_rigid_body_conserves_energy_and_momenta_without_aero() -> None:
    kp = XCellParams(aero_enabled=False, gravity_m_s2=0.0).kernel()
    s, cmd = generic_state(kp)
    s[xk.I_RATES : xk.I_RATES + 3] = [1.0, -0.7, 0.5]  # tumbling about all axes
    e0, h0, p0 = _invariants(s, kp)
    for _ in range(5000):  # 5 s
        s = xk.rk4_step(s, cmd, np.array([3.0, 1.0, 0.0]), ZERO3, kp, 0.001)
    e1, h1, p1 = _invariants(s, kp)
    assert abs(e1 - e0) < 1e-9 * e0
    np.testing.assert_allclose(h1, h0, rtol=0, atol=1e-9 * np.linalg.norm(h0))
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-9 * np.linalg.norm(p0))
    # The body really tumbled (the test is not vacuous).
    assert np.linalg.norm(s[xk.I_RATES : xk.I_RATES + 3] - [1.0, -0.7, 0.5]) > 0.1


def test_rigid_body_with_gravity_conserves_total_energy() -> None:
    kp = XCellParams(aero_enabled=False).kernel()
    s, cmd = generic_state(kp)
    e0 = _invariants(s, kp)[0] - kp.mass_kg * kp.gravity_m_s2 * s[xk.I_POS + 2]
    for _ in range(3000):
        s = xk.rk4_step(s, cmd, ZERO3, ZERO3, kp, 0.001)
    e1 = _invariants(s, kp)[0] - kp.mass_kg * kp.gravity_m_s2 * s[xk.I_POS + 2]
    assert abs(e1 - e0) < 1e-8 * e0
    assert s[xk.I_POS + 2] > 30.0  # fell ~44 m down (NED z grows)


def test_load_force_enters_as_paper_17_with_all_force_components() -> None:
    kp = XCellParams().kernel()
    s, cmd = generic_state(kp)
    load_ned = np.array([3.0, -4.0, 12.0])
    d0 = xk.derivative(s, cmd, ZERO3, ZERO3, kp)
    d1 = xk.derivative(s, cmd, ZERO3, load_ned, kp)
    f_body = quat_to_rotmat(s[xk.I_QUAT : xk.I_QUAT + 4]).T @ load_ned
    l_l = 0.2
    np.testing.assert_allclose(
        d1[xk.I_VEL : xk.I_VEL + 3] - d0[xk.I_VEL : xk.I_VEL + 3], f_body / 8.2, atol=1e-12
    )
    expected_moment = np.cross([0.0, 0.0, l_l], f_body)  # = [-F_v l_l, F_u l_l, 0]
    got_moment = (d1 - d0)[xk.I_RATES : xk.I_RATES + 3] * [0.18, 0.34, 0.28]
    np.testing.assert_allclose(got_moment, expected_moment, atol=1e-12)
    assert expected_moment[0] == pytest.approx(-f_body[1] * l_l)
    assert expected_moment[1] == pytest.approx(f_body[0] * l_l)
    out = xk.outputs(s, cmd, ZERO3, load_ned, kp)
    np.testing.assert_allclose(out[xk.O_LOAD_FORCE_BODY_N : xk.O_LOAD_FORCE_BODY_N + 3], f_body, atol=1e-12)


def test_joint_position_and_velocity() -> None:
    kp = XCellParams(aero_enabled=False).kernel()
    s, cmd = generic_state(kp)
    R = quat_to_rotmat(s[xk.I_QUAT : xk.I_QUAT + 4])
    np.testing.assert_allclose(xk.joint_position_ned(s, kp), s[:3] + 0.2 * R[:, 2], atol=1e-14)
    h = 1e-4
    before = xk.rk4_step(s, cmd, ZERO3, ZERO3, kp, -h)
    after = xk.rk4_step(s, cmd, ZERO3, ZERO3, kp, h)
    rate = (xk.joint_position_ned(after, kp) - xk.joint_position_ned(before, kp)) / (2 * h)
    np.testing.assert_allclose(xk.joint_velocity_ned(s, kp), rate, atol=1e-7)


def test_inflow_solves_momentum_theory() -> None:
    P = XCellParams()
    kp = P.kernel()
    a_sigma = P.main_rotor_lift_slope_per_rad * P.sigma_mr
    eta = P.wake_contraction
    # Hover: 2 eta lambda^2 = (a sigma / 2)(theta0 / 3 - lambda / 2), closed form.
    theta0 = 0.1
    lam_exact = (-a_sigma / 4 + math.sqrt((a_sigma / 4) ** 2 + 8 * eta * a_sigma * theta0 / 6)) / (4 * eta)
    assert xk.inflow(theta0, 0.0, 0.0, kp)[0] == pytest.approx(lam_exact, rel=1e-8)
    worst = 0.0
    for th in np.linspace(-0.18, 0.18, 7):
        for mu in (0.0, 1e-6, 0.05, 0.12, 0.2):
            for mu_z in np.linspace(-0.08, 0.08, 9):
                lam, ct, n = xk.inflow(th, mu, mu_z, kp)
                assert math.isfinite(lam) and n <= P.inflow_max_iterations + 100
                worst = max(worst, abs(2 * eta * lam * math.sqrt(mu**2 + (lam - mu_z) ** 2) - ct))
    assert worst < 1e-8


def test_commands_saturate_and_servos_settle() -> None:
    P = XCellParams()
    kp = P.kernel()
    sat = xk.saturate_command(np.array([0.5, -0.5, 0.2, 1.0, -3.0]), kp)
    np.testing.assert_allclose(sat, [0.183, -0.096, 0.096, 0.38, 0.0])
    sat_thr = xk.saturate_command(
        np.array([0.0, 0.0, 0.0, 0.0, 1.7]), XCellParams(governor_enabled=False).kernel()
    )
    assert sat_thr[4] == 1.0
    # Servo step from rest: the surfaces reach the (saturated) command, with the lag of 1.3.
    trim = hover_trim(P)
    s = trim.state.copy()
    cmd = trim.cmd.copy()
    cmd[xk.C_LAT_CYCLIC] += 0.02
    s = xk.rk4_step(s, cmd, ZERO3, ZERO3, kp, 0.01)
    moved_early = s[xk.I_SERVO_LAT + xk.SERVO_OUT] - trim.cmd[xk.C_LAT_CYCLIC]
    assert 0.0 < moved_early < 0.002  # third order: barely moved after 10 ms
    for _ in range(39):
        s = xk.rk4_step(s, cmd, ZERO3, ZERO3, kp, 0.01)
    assert s[xk.I_SERVO_LAT + xk.SERVO_OUT] == pytest.approx(cmd[xk.C_LAT_CYCLIC], abs=2e-4)


def test_side_gust_flaps_rotor_away_and_head_wind_tilts_aft() -> None:
    """[H] 4.1: the disc flaps away from the incoming air in both axes: air from the right
    gives b1 < 0 (left tilt, L_v < 0), a head wind a1 > 0 (aft)."""
    P = XCellParams()
    kp = P.kernel()
    trim = hover_trim(P)
    gust_speed = 5.0
    gust_from_right = np.array([0.0, -gust_speed, 0.0])  # air moving west, helicopter facing north
    out = xk.outputs(trim.state, trim.cmd, gust_from_right, ZERO3, kp)
    tip = P.nominal_rotor_speed_rad_s * P.main_rotor_radius_m
    da1_dmu = 2 * P.flap_speed_scaling * (4 / 3 * trim.collective_rad - out[xk.O_LAMBDA0])
    v_air = out[xk.O_AIRSPEED_BODY_M_S + 1]  # body-axis side airspeed (the trim is rolled)
    assert v_air > 0.99 * gust_speed
    shift = -da1_dmu * v_air / tip  # steady change of b1 with the airframe held [rad]
    tau = out[xk.O_FLAP_TIME_CONSTANT_S]
    d = xk.derivative(trim.state, trim.cmd, gust_from_right, ZERO3, kp)
    assert shift < 0.0
    assert d[xk.I_B1] == pytest.approx(shift / tau, rel=1e-9)
    # Airframe held at trim (rigid-body states reset every step): b1 settles at the shift.
    s = trim.state.copy()
    for _ in range(1000):
        s = xk.rk4_step(s, trim.cmd, gust_from_right, ZERO3, kp, 0.001)
        s[: xk.I_A1] = trim.state[: xk.I_A1]
    assert s[xk.I_B1] - trim.b1_rad == pytest.approx(shift, rel=0.01)
    rolled = xk.outputs(s, trim.cmd, gust_from_right, ZERO3, kp)[xk.O_MR_MOMENT_N_M]
    assert rolled < xk.outputs(trim.state, trim.cmd, ZERO3, ZERO3, kp)[xk.O_MR_MOMENT_N_M]
    head_wind = np.array([-gust_speed, 0.0, 0.0])
    assert xk.derivative(trim.state, trim.cmd, head_wind, ZERO3, kp)[xk.I_A1] > 0.01


def test_aero_off_freezes_rotor_states_and_drops_all_forces() -> None:
    kp = XCellParams(aero_enabled=False).kernel()
    s, cmd = generic_state(kp)
    d = xk.derivative(s, cmd, np.array([5.0, -3.0, 1.0]), ZERO3, kp)
    for i in (xk.I_A1, xk.I_B1, xk.I_OMEGA, xk.I_GOV):
        assert d[i] == 0.0
    R = quat_to_rotmat(s[xk.I_QUAT : xk.I_QUAT + 4])
    v, w = s[xk.I_VEL : xk.I_VEL + 3], s[xk.I_RATES : xk.I_RATES + 3]
    expected = -np.cross(w, v) + R.T @ [0.0, 0.0, kp.gravity_m_s2]
    np.testing.assert_allclose(d[xk.I_VEL : xk.I_VEL + 3], expected, atol=1e-12)


@njit
def _run(state, cmd, p, n):
    z = np.zeros(3)
    for _ in range(n):
        state = xk.rk4_step(state, cmd, z, z, p, 0.001)
    return state


def test_rk4_step_timing_printout() -> None:
    """Prints the cost of one rk4_step called from jitted code (the testbed's use); no timing
    assertion, only that the loop ran and stayed at trim."""
    P = XCellParams()
    kp = P.kernel()
    trim = hover_trim(P)
    _run(trim.state, trim.cmd, kp, 10)
    n = 20000
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        s = _run(trim.state, trim.cmd, kp, n)
        best = min(best, (time.perf_counter() - t0) / n)
    print(f"\nrk4_step from jitted code: {best * 1e6:.2f} us per step")
    assert np.all(np.isfinite(s)) and abs(s[xk.I_OMEGA] - 167.0) < 1e-6


def test_fuselage_download_in_hover() -> None:
    """[H] 4.3: the rotor wake pushes the fuselage down in hover, Z_fus = 1/2 rho S_z V_i^2."""
    P = XCellParams()
    trim = hover_trim(P)
    out = xk.outputs(trim.state, trim.cmd, ZERO3, ZERO3, P.kernel())
    v_i = out[xk.O_INDUCED_VELOCITY_M_S]
    expected = 0.5 * P.air_density_kg_m3 * P.fus_area_z_m2 * v_i**2
    assert out[xk.O_FUS_FORCE_N + 2] == pytest.approx(expected, rel=1e-6)
    assert expected > 1.0


def test_engine_torque_is_internal_to_rotor_and_airframe() -> None:
    """[H] 4.4: with Omega_dot = -r_dot + (Q_e - Q_mr - n_tr Q_tr)/I_rot the engine torque only
    exchanges yaw momentum between rotor and airframe: I_zz r_dot + I_rot (r_dot + Omega_dot)
    equals the aerodynamic yaw torques, whatever the throttle."""
    P = XCellParams(governor_enabled=False)
    kp = P.kernel()
    s, cmd = generic_state(kp)
    for throttle in (0.2, 0.9):
        cmd[4] = throttle
        d = xk.derivative(s, cmd, ZERO3, ZERO3, kp)
        out = xk.outputs(s, cmd, ZERO3, ZERO3, kp)
        r_dot, omega_dot = d[xk.I_RATES + 2], d[xk.I_OMEGA]
        angular = P.inertia_zz_kg_m2 * (r_dot - s[xk.I_RATES] * s[xk.I_RATES + 1] * (0.18 - 0.34) / 0.28)
        total = angular + P.rotating_inertia_kg_m2 * (r_dot + omega_dot)
        aero = (
            out[xk.O_TAIL_ROLL_YAW_N_M + 1]
            + out[xk.O_FIN_ROLL_YAW_N_M + 1]
            - out[xk.O_ROTOR_TORQUE_N_M]
            - P.tail_gear_ratio * out[xk.O_TAIL_TORQUE_N_M]
        )
        assert total == pytest.approx(aero, rel=1e-10, abs=1e-10)
        assert out[xk.O_ENGINE_TORQUE_N_M] > 1.0


def test_flapping_response_to_w_reverses_in_backward_flight() -> None:
    """[H] 4.6: da1/dmu_z carries sign(u_a), so the w-induced flapping flips going backward."""
    kp = XCellParams().kernel()
    s, cmd = generic_state(kp)
    s[xk.I_QUAT : xk.I_QUAT + 4] = [1.0, 0.0, 0.0, 0.0]
    s[xk.I_VEL : xk.I_VEL + 3] = [0.0, 0.0, 0.0]
    slopes = []
    for u in (8.0, -8.0):
        rates = []
        for w in (0.5, -0.5):
            s[xk.I_VEL], s[xk.I_VEL + 2] = u, w
            rates.append(xk.derivative(s, cmd, ZERO3, ZERO3, kp)[xk.I_A1])
        slopes.append(rates[0] - rates[1])
    assert slopes[0] > 0.0 > slopes[1]  # forward: w up -> aft flap; backward: forward flap
    assert slopes[0] == pytest.approx(-slopes[1], rel=0.2)


def test_servo_phase_lag_at_30_rad_s() -> None:
    """[H] 4.7: with T_z = 104 and T_p = 33 in rad/s the collective/cyclic servo lags ~96 deg at
    30 rad/s (the source's "90 deg at about 30 rad/s"); its DC gain is 1."""
    kp = XCellParams().kernel()
    s, cmd = generic_state(kp)
    idx = [xk.I_SERVO_COL + k for k in range(3)]
    base = s.copy()
    base[idx] = [cmd[0], 0.0, cmd[0]]
    a = np.empty((3, 3))
    for j, i in enumerate(idx):
        e = base.copy()
        e[i] += 1e-6
        a[:, j] = (
            xk.derivative(e, cmd, ZERO3, ZERO3, kp)[idx] - xk.derivative(base, cmd, ZERO3, ZERO3, kp)[idx]
        ) / 1e-6
    c2 = cmd.copy()
    c2[0] += 1e-6
    b = (
        xk.derivative(base, c2, ZERO3, ZERO3, kp)[idx] - xk.derivative(base, cmd, ZERO3, ZERO3, kp)[idx]
    ) / 1e-6
    c = np.array([0.0, 0.0, 1.0])

    def response(omega: float) -> complex:
        return c @ np.linalg.solve(1j * omega * np.eye(3) - a, b)

    assert abs(response(1e-6)) == pytest.approx(1.0, rel=1e-4)
    assert math.degrees(-np.angle(response(30.0))) == pytest.approx(96.0, abs=3.0)
