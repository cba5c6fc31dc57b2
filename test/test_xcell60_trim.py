"""X-Cell .60 trim: published hover/forward-flight values, governor, trim holding, yaw
invariance, cable load, and the stabiliser's static pitch stability ([H] 4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nsb_transport.frames import quat_to_euler
from nsb_transport.vehicles.xcell60 import dynamics_kernel as xk
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.vehicles.xcell60.trim import forward_trim, hover_trim

ZERO3 = np.zeros(3)
SEA_LEVEL = {"air_density_kg_m3": 1.225, "gravity_m_s2": 9.81}


@pytest.fixture(scope="module")
def hover() -> tuple[XCellParams, object]:
    P = XCellParams()
    return P, hover_trim(P)


def test_hover_trim_matches_published_values(hover) -> None:
    P, trim = hover
    kp = P.kernel()
    # Solved, not hard-coded: every derivative except the position rate vanishes.
    d = xk.derivative(trim.state, trim.cmd, ZERO3, ZERO3, kp)
    assert np.max(np.abs(d[3:])) < 1e-9
    assert trim.rotor_torque_n_m == pytest.approx(6.3, rel=0.10)  # [H] 5: Q_mr ~ 6.3 N m
    # Induced velocity: momentum theory with the model's wake factor at this density
    # (sqrt(m g / (2 eta_w rho pi R^2)) = 4.53 m/s at 1.151 kg/m^3) ...
    assert trim.induced_velocity_m_s == pytest.approx(P.hover_induced_velocity_m_s, rel=0.05)
    # ... and exactly the momentum value at the trimmed thrust (the inflow iteration converged).
    area = math.pi * P.main_rotor_radius_m**2
    v_momentum = math.sqrt(trim.thrust_n / (2 * P.wake_contraction * P.air_density_kg_m3 * area))
    assert trim.induced_velocity_m_s == pytest.approx(v_momentum, rel=1e-7)
    assert trim.rotor_speed_rad_s == 167.0 and trim.state[xk.I_OMEGA] == 167.0
    assert 0.0 < trim.throttle < 1.0
    assert trim.state[xk.I_GOV] == pytest.approx(trim.throttle / P.governor_ki_per_rad)
    # Thrust carries the weight plus the fuselage download (fix 4.3) over a tilt of phi.
    assert trim.thrust_n > P.mass_kg * P.gravity_m_s2
    assert trim.thrust_n < 1.05 * P.mass_kg * P.gravity_m_s2


def test_hover_trim_rolls_right_to_balance_the_tail_rotor(hover) -> None:
    """Tail thrust pushes left (Y_tr < 0); the trim banks right (FRD +phi, a few degrees) and
    tilts the disc right (b1 > 0) so that gravity's side component balances it."""
    P, trim = hover
    assert trim.tail_rotor_force_n < -3.0
    assert math.radians(2.0) < trim.roll_rad < math.radians(8.0)
    assert trim.b1_rad > 0.0
    assert abs(trim.pitch_rad) < 1e-6 and abs(trim.a1_rad) < 1e-6
    kp = P.kernel()
    out = xk.outputs(trim.state, trim.cmd, ZERO3, ZERO3, kp)
    side = (
        P.mass_kg * P.gravity_m_s2 * math.sin(trim.roll_rad) * math.cos(trim.pitch_rad)
        + trim.thrust_n * trim.b1_rad
        + trim.tail_rotor_force_n
        + out[xk.O_FIN_FORCE_N]
    )
    assert side == pytest.approx(0.0, abs=1e-8)


def test_forward_trim_pitch_at_14_5_m_s_matches_published() -> None:
    P = XCellParams(**SEA_LEVEL)
    trim = forward_trim(P, 14.5)
    assert math.degrees(trim.pitch_rad) == pytest.approx(-10.0, abs=3.0)
    # Faster flight needs more nose-down pitch.
    assert forward_trim(P, 20.0).pitch_rad < trim.pitch_rad < forward_trim(P, 10.0).pitch_rad < 0.0


def test_trim_commands_hold_the_trim_for_a_second(hover) -> None:
    P, trim = hover
    kp = P.kernel()
    for start in (trim, forward_trim(P, 14.5)):
        s = start.state.copy()
        for _ in range(1000):
            s = xk.rk4_step(s, start.cmd, ZERO3, ZERO3, kp, 0.001)
        v_ned = xk.derivative(start.state, start.cmd, ZERO3, ZERO3, kp)[:3]
        np.testing.assert_allclose(s[:3], start.state[:3] + v_ned * 1.0, atol=1e-3)
        angles = quat_to_euler(s[xk.I_QUAT : xk.I_QUAT + 4])
        assert abs(angles[0] - start.roll_rad) < 1e-3 and abs(angles[1] - start.pitch_rad) < 1e-3
        assert abs(s[xk.I_OMEGA] - 167.0) < 1e-3  # the governor holds the rotor speed
        assert np.max(np.abs(s[xk.I_RATES : xk.I_RATES + 3])) < 1e-3


def test_yawed_90_degree_hover_trim_is_the_same_and_holds(hover) -> None:
    P, trim0 = hover
    kp = P.kernel()
    trim = hover_trim(P, yaw_ned_rad=math.pi / 2)
    assert trim.roll_rad == pytest.approx(trim0.roll_rad, abs=1e-9)
    np.testing.assert_allclose(trim.cmd, trim0.cmd, atol=1e-9)
    s = trim.state.copy()
    for _ in range(1000):
        s = xk.rk4_step(s, trim.cmd, ZERO3, ZERO3, kp, 0.001)
    angles = quat_to_euler(s[xk.I_QUAT : xk.I_QUAT + 4])
    assert angles[2] == pytest.approx(math.pi / 2, abs=1e-4)
    assert np.linalg.norm(s[:3] - trim.state[:3]) < 1e-3


def test_governor_recovers_and_matches_eq_15_34(hover) -> None:
    P, trim = hover
    kp = P.kernel()

    # Linearised rotor-speed loop with the airframe held (r_dot = 0 removed from Omega_dot):
    # compare with chi(s) = s^2 + s (3 Q0 + P_max K_p)/(Omega I_rot) + P_max K_i/(Omega I_rot).
    def rotor_rates(omega: float, integral: float) -> np.ndarray:
        s = trim.state.copy()
        s[xk.I_OMEGA], s[xk.I_GOV] = omega, integral
        d = xk.derivative(s, trim.cmd, ZERO3, ZERO3, kp)
        return np.array([d[xk.I_OMEGA] + d[xk.I_RATES + 2], d[xk.I_GOV]])

    x0 = trim.state[[xk.I_OMEGA, xk.I_GOV]]
    jac = np.empty((2, 2))
    for j, h in enumerate((1e-4, 1e-4)):
        e = np.zeros(2)
        e[j] = h
        jac[:, j] = (rotor_rates(*(x0 + e)) - rotor_rates(*(x0 - e))) / (2 * h)
    wn = math.sqrt(np.linalg.det(jac))
    zeta = -np.trace(jac) / (2 * wn)
    inertia = P.rotating_inertia_kg_m2 * P.nominal_rotor_speed_rad_s
    wn_ref = math.sqrt(P.engine_max_power_w * P.governor_ki_per_rad / inertia)
    zeta_ref = (
        (3 * trim.rotor_torque_n_m + P.engine_max_power_w * P.governor_kp_s_rad) / inertia / (2 * wn_ref)
    )
    assert wn == pytest.approx(wn_ref, rel=0.05)
    assert zeta == pytest.approx(zeta_ref, rel=0.05)
    # A 10 rad/s droop with the airframe held on a stand: the governor brings 167 rad/s back.
    s = trim.state.copy()
    s[xk.I_OMEGA] -= 10.0
    lowest = s[xk.I_OMEGA]
    for _ in range(800):  # 8 s
        s = xk.rk4_step(s, trim.cmd, ZERO3, ZERO3, kp, 0.01)
        s[: xk.I_A1] = trim.state[: xk.I_A1]
        lowest = min(lowest, s[xk.I_OMEGA])
        assert s[xk.I_OMEGA] < 167.0 + 2.5  # PI zero: some overshoot, under 25 % of the droop
    assert lowest >= 157.0 - 1e-9
    assert s[xk.I_OMEGA] == pytest.approx(167.0, abs=0.05)


def test_governor_off_trim_uses_the_same_throttle(hover) -> None:
    P, trim = hover
    manual = hover_trim(XCellParams(governor_enabled=False))
    assert manual.cmd[4] == pytest.approx(trim.throttle, rel=1e-8)
    assert manual.collective_rad == pytest.approx(trim.collective_rad, rel=1e-8)


def test_hover_trim_with_cable_load(hover) -> None:
    P, trim0 = hover
    kp = P.kernel()
    load = np.array([0.0, 0.0, 12.3])  # a quarter of the payload weight, pulling down
    trim = hover_trim(P, load_force_ned=load)
    assert trim.thrust_n - trim0.thrust_n == pytest.approx(12.3, rel=0.05)
    assert trim.collective_rad > trim0.collective_rad
    # A load pulling forward (north) on the joint below the c.g.: nose up, disc tilted back.
    pulled = hover_trim(P, load_force_ned=np.array([3.0, 0.0, 12.3]))
    assert pulled.pitch_rad > 0.02
    d = xk.derivative(pulled.state, pulled.cmd, ZERO3, np.array([3.0, 0.0, 12.3]), kp)
    assert np.max(np.abs(d[3:])) < 1e-9


def test_stabiliser_is_statically_stabilising_in_forward_flight() -> None:
    """[H] 4.2: with the corrected sign, more angle of attack (w up) makes a nose-down tail
    moment (M_w < 0), the tail damps pitch (M_q < 0), and the aircraft is statically stable
    in pitch with the rotor's quasi-steady flapping included."""
    P = XCellParams(**SEA_LEVEL)
    kp = P.kernel()
    trim = forward_trim(P, 14.5)

    def pitch(dw: float, dq: float, quasi_steady: bool) -> tuple[float, float]:
        s = trim.state.copy()
        s[xk.I_VEL + 2] += dw
        s[xk.I_RATES + 1] += dq
        d = xk.derivative(s, trim.cmd, ZERO3, ZERO3, kp)
        if quasi_steady:  # flapping at its new equilibrium (a1_dot linear in a1)
            s[xk.I_A1] += d[xk.I_A1] * xk.outputs(s, trim.cmd, ZERO3, ZERO3, kp)[xk.O_FLAP_TIME_CONSTANT_S]
            d = xk.derivative(s, trim.cmd, ZERO3, ZERO3, kp)
        return xk.outputs(s, trim.cmd, ZERO3, ZERO3, kp)[xk.O_STAB_PITCH_MOMENT_N_M], d[xk.I_RATES + 1]

    h = 0.05
    m_w_tail = (pitch(h, 0, False)[0] - pitch(-h, 0, False)[0]) / (2 * h)
    m_q_tail = (pitch(0, h, False)[0] - pitch(0, -h, False)[0]) / (2 * h)
    # Linear tail theory: dZ/dw = -1/2 rho S C_La |u|, moment arm l_ht.
    u = trim.state[xk.I_VEL]
    expected = -0.5 * P.air_density_kg_m3 * P.stab_area_m2 * P.stab_lift_slope_per_rad * abs(u) * P.stab_arm_m
    assert m_w_tail < 0.0 and m_q_tail < 0.0
    # The rotor downwash on the tail grows with w as well (w_ht = w_a - K_lambda V_imr), which
    # takes part of the slope away; the sign and the order of magnitude must hold.
    assert 1.2 * expected < m_w_tail < 0.5 * expected
    m_w_total = (pitch(h, 0, True)[1] - pitch(-h, 0, True)[1]) / (2 * h) * P.inertia_yy_kg_m2
    assert m_w_total < 0.0
