"""X500 quadrotor kind: parameters, kernel vs its plain form, rigid-body invariants, rotor signs,
motor lag and saturation, hover trim with a cable load, and the adaptation stage in closed loop
(hover under load, velocity and heading-rate steps against a linear model of the gains, wind).

Closed loops run as the testbed does: RK4 physics at 1 kHz, the adaptation stage at 500 Hz.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from scipy import signal

from nsb_transport.frames import enu_to_ned, euler_to_quat, quat_to_rotmat
from nsb_transport.vehicles.adaptation import VehicleAdapter
from nsb_transport.vehicles.quadrotor import QuadrotorParams, hover_trim
from nsb_transport.vehicles.quadrotor import adaptation_kernel as ak
from nsb_transport.vehicles.quadrotor import dynamics as qd
from nsb_transport.vehicles.quadrotor import dynamics_kernel as qk
from nsb_transport.vehicles.quadrotor.adaptation import (
    QuadrotorAdaptation,
    QuadrotorAdaptationParams,
    allocation_flu,
)
from nsb_transport.vehicles.quadrotor.observation import vehicle_state

ZERO3 = np.zeros(3)
P = QuadrotorParams()
GAINS = QuadrotorAdaptationParams()
PHYSICS_DT_S = 0.001
ADAPT_EVERY = 2  # 500 Hz
LOAD_N = 10.0
THRUST_USABLE_FRACTION = 0.65  # the scenario loader's margin for the X-Cell (loader.py)


@cache
def _trim(load_enu: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_ned_rad: float = 0.0):
    return hover_trim(P, load_force_ned=enu_to_ned(np.array(load_enu)), yaw_ned_rad=yaw_ned_rad)


def _random_state(rng: np.random.Generator) -> np.ndarray:
    s = np.zeros(qk.STATE_SIZE)
    s[qk.I_POS : qk.I_POS + 3] = rng.normal(0.0, 5.0, 3)
    s[qk.I_VEL : qk.I_VEL + 3] = rng.normal(0.0, 3.0, 3)
    s[qk.I_QUAT : qk.I_QUAT + 4] = euler_to_quat(*rng.uniform(-1.0, 1.0, 3))
    s[qk.I_RATES : qk.I_RATES + 3] = rng.normal(0.0, 1.0, 3)
    s[qk.I_ROTOR_SPEED : qk.I_ROTOR_SPEED + 4] = rng.uniform(150.0, 1000.0, 4)
    return s


def _fly(v_c, duration_s, load_enu=ZERO3, wind_enu=ZERO3, trim=None, start=None, adapter=None):
    """Closed loop from ``start`` (default the trim state); returns times [s], kernel states and
    the adapter. v_c: function of time -> (4,)."""
    trim = trim or _trim(tuple(load_enu))
    adapter = adapter or QuadrotorAdaptation(GAINS, trim, P)
    kp = P.kernel()
    state = (trim.state if start is None else start).copy()
    state[qk.I_POS + 2] = -20.0
    load_ned, wind_ned = enu_to_ned(np.asarray(load_enu, float)), enu_to_ned(np.asarray(wind_enu, float))
    adapter.reset(vehicle_state(state))
    n = int(round(duration_s / PHYSICS_DT_S))
    states = np.empty((n + 1, qk.STATE_SIZE))
    states[0] = state
    cmd = trim.cmd
    for k in range(n):
        if k % ADAPT_EVERY == 0:
            cmd = adapter.update(v_c(k * PHYSICS_DT_S), vehicle_state(state), ADAPT_EVERY * PHYSICS_DT_S)
        state = qk.rk4_step(state, cmd, wind_ned, load_ned, kp, PHYSICS_DT_S)
        states[k + 1] = state
    return np.arange(n + 1) * PHYSICS_DT_S, states, adapter


def _world_velocity(states: np.ndarray) -> np.ndarray:
    return np.array([vehicle_state(s).velocity_m_s for s in states])


def _rise_and_overshoot(t: np.ndarray, y: np.ndarray, final: float) -> tuple[float, float]:
    """10-90 % rise time [s] and overshoot [fraction] of a step response toward ``final``."""
    y = y / final
    return float(t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)]), float(y.max() - 1.0)


def _linear_loop(kp: float, ki: float, damping_per_s: float, lag_s: float) -> tuple[float, float]:
    """Rise time and overshoot of a PI loop (kp s + ki)/s around the plant 1/((s + d)(lag s + 1)):
    the velocity or rate loop with the vehicle's own linear damping d and its inner loop (attitude
    or motors) as one lag."""
    num = [kp, ki]
    den = np.polyadd(np.polymul([1.0, 0.0], np.polymul([1.0, damping_per_s], [lag_s, 1.0])), num)
    t = np.linspace(0.0, 10.0, 100001)
    _, y = signal.step((num, den), T=t)
    return _rise_and_overshoot(t, y, 1.0)


# --- parameters ----------------------------------------------------------------------------------


def test_airframe_numbers_are_the_x500s() -> None:
    assert P.mass_kg == pytest.approx(2.064, abs=5e-4)
    assert P.max_rotor_thrust_n == pytest.approx(8.55, abs=0.005)
    assert P.max_thrust_n == pytest.approx(34.19, abs=0.01)
    # Reference table (g 9.81): 5.06 N per rotor at ~770 rad/s without load, T/W 1.69.
    sea = QuadrotorParams(gravity_m_s2=9.81)
    per_rotor = sea.mass_kg * 9.81 / 4
    assert per_rotor == pytest.approx(5.06, abs=0.005)
    assert math.sqrt(per_rotor / sea.motor_constant_n_s2) == pytest.approx(770.0, abs=1.0)
    assert sea.thrust_to_weight == pytest.approx(1.69, abs=0.005)
    # Load capacity: the reference's 0.5 + 0.13 kg at a thrust margin of 1.29; at the X-Cell's
    # usable fraction 0.65 only ~2 N (0.2 kg) per vehicle, cable included.
    assert sea.load_capacity_n(1.0 / 1.29) / 9.81 == pytest.approx(0.63, abs=0.01)
    assert P.load_capacity_n(THRUST_USABLE_FRACTION) == pytest.approx(2.01, abs=0.01)
    # Composite inertia: base + rotors, larger than the base alone, axisymmetric in roll/pitch.
    xx, yy, zz = P.inertia_kg_m2
    assert xx == yy and 0.0237 < xx < 0.0241 and 0.0437 < zz < 0.0443
    assert P.cg_height_m == pytest.approx(4 * 0.016077 * 0.06 / P.mass_kg)


@pytest.mark.parametrize(
    "bad",
    [{"base_mass_kg": 0.0}, {"motor_time_constant_up_s": -1.0}, {"idle_rotor_speed_rad_s": 1000.0}],
)
def test_bad_parameters_raise(bad) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        QuadrotorParams(**bad)
    with pytest.raises(ValueError, match="aero_enabled"):
        QuadrotorParams(aero_enabled=1)
    with pytest.raises(ValueError, match="max_tilt_rad"):
        QuadrotorAdaptationParams(max_tilt_rad=2.0)


# --- kernel ---------------------------------------------------------------------------------------


def test_kernel_equals_the_plain_form_on_random_states() -> None:
    rng = np.random.default_rng(10)
    kp = P.kernel()
    for params in (P, QuadrotorParams(aero_enabled=False), QuadrotorParams(rotors_enabled=False)):
        kparams = params.kernel()
        for _ in range(50):
            s = _random_state(rng)
            cmd = rng.uniform(-0.2, 1.2, 4)
            wind, load = rng.normal(0.0, 4.0, 3), rng.normal(0.0, 6.0, 3)
            jit = qk.derivative(s, cmd, wind, load, kparams)
            np.testing.assert_allclose(qd.derivative(s, cmd, wind, load, params), jit, rtol=1e-11, atol=1e-11)
    # The kernel's own Python form (the dispatcher's py_func), outputs and RK4 included.
    s, cmd, wind, load = _random_state(rng), np.array([0.3, 0.9, 0.5, 0.7]), np.ones(3), -np.ones(3)
    dx, out = np.empty(qk.STATE_SIZE), np.empty(qk.N_OUTPUTS)
    qk._evaluate.py_func(s, cmd, wind, load, kp, dx, out, True)
    np.testing.assert_allclose(dx, qk.derivative(s, cmd, wind, load, kp), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(out, qk.outputs(s, cmd, wind, load, kp), rtol=1e-13, atol=1e-13)
    a = qk.rk4_step(s, cmd, wind, load, kp, 0.001)
    np.testing.assert_allclose(qk.rk4_step.py_func(s, cmd, wind, load, kp, 0.001), a, rtol=1e-13, atol=1e-13)


def _invariants(s: np.ndarray, kp) -> tuple[float, np.ndarray, np.ndarray]:
    inertia = np.diag([kp.inertia_xx_kg_m2, kp.inertia_yy_kg_m2, kp.inertia_zz_kg_m2])
    v, w = s[qk.I_VEL : qk.I_VEL + 3], s[qk.I_RATES : qk.I_RATES + 3]
    R = quat_to_rotmat(s[qk.I_QUAT : qk.I_QUAT + 4])
    energy = 0.5 * kp.mass_kg * v @ v + 0.5 * w @ inertia @ w
    return energy, R @ (inertia @ w), kp.mass_kg * (R @ v)


def test_free_rigid_body_conserves_energy_and_momenta() -> None:
    """Aerodynamics and motors off, no gravity: a tumbling body keeps its kinetic energy, world
    angular momentum and linear momentum to RK4 accuracy; with gravity, total energy."""
    bare = QuadrotorParams(aero_enabled=False, rotors_enabled=False, gravity_m_s2=0.0)
    kp = bare.kernel()
    s = _random_state(np.random.default_rng(4))
    s[qk.I_RATES : qk.I_RATES + 3] = [2.0, -1.4, 1.0]  # tumbling about all axes
    e0, h0, p0 = _invariants(s, kp)
    cmd = np.full(4, 0.8)  # ignored: the rotors are off
    for _ in range(5000):  # 5 s
        s = qk.rk4_step(s, cmd, np.array([3.0, 1.0, 0.0]), ZERO3, kp, 0.001)
    e1, h1, p1 = _invariants(s, kp)
    assert abs(e1 - e0) < 1e-9 * e0
    np.testing.assert_allclose(h1, h0, rtol=0, atol=1e-9 * np.linalg.norm(h0))
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-9 * np.linalg.norm(p0))
    assert np.linalg.norm(s[qk.I_RATES : qk.I_RATES + 3] - [2.0, -1.4, 1.0]) > 0.5  # it tumbled
    falling = QuadrotorParams(aero_enabled=False, rotors_enabled=False).kernel()
    e0 = _invariants(s, falling)[0] - falling.mass_kg * falling.gravity_m_s2 * s[qk.I_POS + 2]
    z0 = s[qk.I_POS + 2]
    for _ in range(3000):
        s = qk.rk4_step(s, cmd, ZERO3, ZERO3, falling, 0.001)
    e1 = _invariants(s, falling)[0] - falling.mass_kg * falling.gravity_m_s2 * s[qk.I_POS + 2]
    assert abs(e1 - e0) < 1e-9 * falling.mass_kg * falling.gravity_m_s2 * (s[qk.I_POS + 2] - z0)
    assert s[qk.I_POS + 2] - z0 > 40.0  # fell ~44 m (NED z grows)


def test_rotor_signs_and_load_moment() -> None:
    kp = P.kernel()
    trim = _trim()
    base = qk.derivative(trim.state, trim.cmd, ZERO3, ZERO3, kp)
    assert np.max(np.abs(base[qk.I_VEL :])) < 1e-9

    def faster(rotors):
        s = trim.state.copy()
        for i in rotors:
            s[qk.I_ROTOR_SPEED + i] += 20.0
        return qk.derivative(s, trim.cmd, ZERO3, ZERO3, kp)[qk.I_RATES : qk.I_RATES + 3]

    assert faster((1, 2))[0] > 0.0  # left rotors (back left, front left): roll right (FRD p > 0)
    assert faster((0, 2))[1] > 0.0  # front rotors: nose up (FRD q > 0)
    assert faster((0, 1))[2] > 0.0  # ccw rotors: the body turns cw seen from above (FRD r > 0)
    # Cable force at the joint l below the c.g.: force on the c.g. and moment l e_z x F.
    load = np.array([3.0, -4.0, 12.0])
    d = qk.derivative(trim.state, trim.cmd, ZERO3, load, kp) - base
    np.testing.assert_allclose(d[qk.I_VEL : qk.I_VEL + 3], load / P.mass_kg, atol=1e-12)
    moment = np.cross([0.0, 0.0, P.joint_offset_m], load)
    np.testing.assert_allclose(d[qk.I_RATES : qk.I_RATES + 3] * P.inertia_kg_m2, moment, atol=1e-12)
    # Joint kinematics: position l below the c.g., velocity its time derivative.
    s = _random_state(np.random.default_rng(2))
    R = quat_to_rotmat(s[qk.I_QUAT : qk.I_QUAT + 4])
    np.testing.assert_allclose(qk.joint_position_ned(s, kp), s[:3] + P.joint_offset_m * R[:, 2], atol=1e-14)
    h = 1e-5
    after = qk.rk4_step(s, trim.cmd, ZERO3, ZERO3, kp, h)
    before = qk.rk4_step(s, trim.cmd, ZERO3, ZERO3, kp, -h)
    rate = (qk.joint_position_ned(after, kp) - qk.joint_position_ned(before, kp)) / (2 * h)
    np.testing.assert_allclose(qk.joint_velocity_ned(s, kp), rate, atol=1e-6)


def test_drag_opposes_the_airspeed_and_wind_enters_through_it() -> None:
    kp = P.kernel()
    trim = _trim()
    wind = np.array([0.0, 5.0, 0.0])  # air moving east; the vehicle faces north
    out = qk.outputs(trim.state, trim.cmd, wind, ZERO3, kp)
    np.testing.assert_allclose(
        out[qk.O_AIRSPEED_BODY_M_S : qk.O_AIRSPEED_BODY_M_S + 3], [0, -5, 0], atol=1e-12
    )
    w = trim.rotor_speeds_rad_s[0]
    rotor_drag = 4 * w * P.rotor_drag_coefficient_n_s2_m * 5.0  # -w c_d v_perp at each hub
    body_drag = 0.5 * P.air_density_kg_m3 * P.body_drag_coefficient * P.body_area_y_m2 * 25.0
    assert out[qk.O_ROTOR_DRAG_N + 1] == pytest.approx(rotor_drag, rel=1e-12)
    assert out[qk.O_BODY_DRAG_N + 1] == pytest.approx(body_drag, rel=1e-12)
    # Moving west through still air gives the same forces as this wind over a hovering body.
    moving = trim.state.copy()
    moving[qk.I_VEL + 1] = -5.0
    still = qk.outputs(moving, trim.cmd, ZERO3, ZERO3, kp)
    forces = slice(qk.O_ROTOR_FORCE_N, qk.O_BODY_DRAG_N + 3)
    np.testing.assert_allclose(still[forces], out[forces], atol=1e-12)
    # Axial flow costs thrust linearly (Gazebo: none left at 25 m/s).
    climb = qk.outputs(trim.state, trim.cmd, np.array([0.0, 0.0, 2.5]), ZERO3, kp)
    np.testing.assert_allclose(climb[qk.O_ROTOR_THRUST_N : 4], 0.9 * trim.rotor_thrusts_n, rtol=1e-12)


def test_motor_time_constants_are_visible_in_a_thrust_step() -> None:
    kp = QuadrotorParams(aero_enabled=False).kernel()  # no axial thrust loss as the body climbs
    trim = _trim()
    w0 = trim.rotor_speeds_rad_s[0]
    for cmd_value, tau in ((0.95, P.motor_time_constant_up_s), (0.3, P.motor_time_constant_down_s)):
        target = P.idle_rotor_speed_rad_s + cmd_value * (P.max_rotor_speed_rad_s - P.idle_rotor_speed_rad_s)
        s = trim.state.copy()
        dt = tau / 50
        for _ in range(50):  # one time constant
            s = qk.rk4_step(s, np.full(4, cmd_value), ZERO3, ZERO3, kp, dt)
        speed = s[qk.I_ROTOR_SPEED]
        assert (speed - w0) / (target - w0) == pytest.approx(1.0 - math.exp(-1.0), abs=1e-6)
        thrust = qk.outputs(s, np.full(4, cmd_value), ZERO3, ZERO3, kp)[qk.O_ROTOR_THRUST_N]
        assert thrust == pytest.approx(P.motor_constant_n_s2 * speed**2, rel=1e-12)


def test_commands_saturate_at_full_and_idle_speed() -> None:
    kp = P.kernel()
    trim = _trim()
    below = qk.derivative(trim.state, np.full(4, -0.5), ZERO3, ZERO3, kp)
    idle = qk.derivative(trim.state, np.zeros(4), ZERO3, ZERO3, kp)
    np.testing.assert_array_equal(below, idle)
    over = qk.derivative(trim.state, np.full(4, 1.7), ZERO3, ZERO3, kp)
    full = qk.derivative(trim.state, np.ones(4), ZERO3, ZERO3, kp)
    np.testing.assert_array_equal(over, full)
    s = trim.state.copy()
    static = QuadrotorParams(aero_enabled=False).kernel()  # no axial thrust loss as the body climbs
    for _ in range(300):
        s = qk.rk4_step(s, np.full(4, 3.0), ZERO3, ZERO3, static, 0.001)
    assert np.all(s[qk.I_ROTOR_SPEED :] <= P.max_rotor_speed_rad_s + 1e-9)
    thrust = qk.outputs(s, np.full(4, 3.0), ZERO3, ZERO3, static)[qk.O_ROTOR_THRUST_N : 4]
    assert np.all(thrust <= P.max_rotor_thrust_n + 1e-9) and thrust.sum() == pytest.approx(
        P.max_thrust_n, rel=1e-4
    )


# --- trim -----------------------------------------------------------------------------------------


def test_hover_trim_thrust_equals_weight_plus_load() -> None:
    weight = P.mass_kg * P.gravity_m_s2
    plain = _trim()
    assert plain.thrust_n == pytest.approx(weight, rel=1e-10)
    np.testing.assert_allclose(plain.rotor_thrusts_n, weight / 4, rtol=1e-10)
    assert plain.roll_rad == pytest.approx(0.0, abs=1e-12) and plain.pitch_rad == pytest.approx(
        0.0, abs=1e-12
    )
    loaded = _trim((0.0, 0.0, -LOAD_N))
    assert loaded.thrust_n == pytest.approx(weight + LOAD_N, rel=1e-10)
    assert loaded.cmd.min() > 0.0 and loaded.cmd.max() < 1.0
    # A slanted pull: the thrust vector balances weight and load exactly (the attitude tilts) and
    # the differential thrust balances the joint's moment.
    load_enu = (3.0, -2.0, -LOAD_N)
    slanted = _trim(load_enu, 0.4)
    load_ned = enu_to_ned(np.array(load_enu))
    R = quat_to_rotmat(slanted.state[qk.I_QUAT : qk.I_QUAT + 4])
    np.testing.assert_allclose(
        R @ [0, 0, -slanted.thrust_n], -(weight * np.array([0, 0, 1]) + load_ned), atol=1e-8
    )
    tilt = math.acos(R[2, 2])
    assert tilt == pytest.approx(math.atan2(math.hypot(3.0, 2.0), weight + LOAD_N), abs=1e-9)
    lever = np.cross([0.0, 0.0, P.joint_offset_m], R.T @ load_ned)
    torque = allocation_flu(P)[1:] @ slanted.rotor_thrusts_n * np.array([1.0, -1.0, -1.0])  # FLU -> FRD
    np.testing.assert_allclose(torque, -lever, atol=1e-9)
    with pytest.raises(RuntimeError, match="beyond"):
        hover_trim(P, load_force_ned=np.array([0.0, 0.0, 20.0]))  # 40 N > 34.2 N of thrust


# --- adaptation -----------------------------------------------------------------------------------


def test_adapter_interface_and_trim_output() -> None:
    trim = _trim((3.0, -2.0, -LOAD_N), 0.4)
    adapter = QuadrotorAdaptation(GAINS, trim, P)
    assert isinstance(adapter, VehicleAdapter) and adapter.command_size == qk.CMD_SIZE
    state = vehicle_state(trim.state)
    adapter.reset(state)
    np.testing.assert_allclose(adapter.update(np.zeros(4), state, 0.002), trim.cmd, atol=1e-12)
    record = adapter.last_command
    assert record.collective_thrust_n == pytest.approx(
        sum(P.motor_constant_n_s2 * trim.rotor_speeds_rad_s**2)
    )
    assert not record.saturated
    # A world command along the heading gives the same motor commands at any heading.
    east = _trim(yaw_ned_rad=0.5 * math.pi)  # facing east: heading frame = world frame
    reference = QuadrotorAdaptation(GAINS, east, P)
    level = vehicle_state(east.state)
    ref_cmd = reference.update(np.array([0.8, -0.3, 0.2, 0.1]), level, 0.002)
    for yaw_ned in (0.7, -2.5):
        turned = _trim(yaw_ned_rad=yaw_ned)
        s = vehicle_state(turned.state)
        c, si = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        v_c = np.array([0.8 * c + 0.3 * si, 0.8 * si - 0.3 * c, 0.2, 0.1])
        np.testing.assert_allclose(
            QuadrotorAdaptation(GAINS, turned, P).update(v_c, s, 0.002), ref_cmd, atol=1e-12
        )
    with pytest.raises(ValueError, match="dt_s"):
        adapter.update(np.zeros(4), state, 0.0)


def test_mixer_inverts_the_kernel_and_keeps_attitude_over_collective() -> None:
    kp = P.kernel()
    k = QuadrotorAdaptation(GAINS, _trim(), P).constants
    rng = np.random.default_rng(7)
    thrusts = np.empty(4)
    for _ in range(20):
        wanted = np.array([rng.uniform(12.0, 26.0), *rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.05, 0.05)])
        assert not ak.mix(wanted[0], wanted[1:], k, thrusts)
        s = _trim().state.copy()
        s[qk.I_ROTOR_SPEED :] = np.sqrt(thrusts / P.motor_constant_n_s2)
        out = qk.outputs(s, np.zeros(4), ZERO3, ZERO3, kp)
        frd_to_flu = np.array([1.0, -1.0, -1.0])
        assert -out[qk.O_ROTOR_FORCE_N + 2] == pytest.approx(wanted[0], rel=1e-12)
        np.testing.assert_allclose(
            out[qk.O_ROTOR_MOMENT_N_M : qk.O_ROTOR_MOMENT_N_M + 3] * frd_to_flu, wanted[1:], atol=1e-12
        )
    # Full collective and a roll torque: the roll torque is kept, the collective gives way.
    roll = np.array([0.5, 0.0, 0.0])
    assert ak.mix(P.max_thrust_n, roll, k, thrusts)
    assert np.all(thrusts <= P.max_rotor_thrust_n + 1e-12)
    assert (allocation_flu(P) @ thrusts)[1] == pytest.approx(0.5, rel=1e-12)
    assert thrusts.sum() < P.max_thrust_n
    # More yaw than fits beside a roll demand: the yaw is cut, the roll kept.
    assert ak.mix(20.0, np.array([1.0, 0.0, 0.4]), k, thrusts)
    wrench = allocation_flu(P) @ thrusts
    assert wrench[1] == pytest.approx(1.0, rel=1e-9) and 0.0 < wrench[3] < 0.4


def test_thrust_saturation_and_tilt_limit_are_honoured() -> None:
    trim = _trim()
    adapter = QuadrotorAdaptation(GAINS, trim, P)
    level = vehicle_state(trim.state)
    adapter.reset(level)
    for _ in range(2500):  # 5 s of a climb demand far beyond the thrust
        cmd = adapter.update(np.array([0.0, 0.0, 30.0, 0.0]), level, 0.002)
    np.testing.assert_allclose(cmd, 1.0, rtol=1e-12)
    assert adapter.last_command.saturated
    assert adapter.last_command.collective_thrust_n == pytest.approx(P.max_thrust_n, rel=1e-12)
    # No wind-up: the vertical integral stayed where saturation began (not ki * 30 * 5 = 600).
    assert adapter.memory[ak.M_UP_INTEGRAL] < 0.05
    cmd = adapter.update(np.zeros(4), level, 0.002)
    assert np.all(cmd < 1.0)
    # A lateral demand far beyond the tilt limit: the thrust vector leans by max_tilt_rad.
    adapter.reset(level)
    west = np.array([-50.0, 0.0, 0.0, 0.0])  # to the left of the north-facing vehicle
    adapter.update(west, level, 0.002)
    record = adapter.last_command
    assert record.roll_des_rad == pytest.approx(-GAINS.max_tilt_rad, rel=1e-12) and record.saturated
    for _ in range(500):
        adapter.update(west, level, 0.002)
    assert abs(adapter.memory[ak.M_LEFT_INTEGRAL]) < 1e-12
    # In closed loop with the 10 N load and a 3 m/s climb demand: full thrust, and the climb
    # levels off where the axial thrust loss and the frame drag leave only weight plus load:
    # T_max (1 - v / 25) = W + L + 1/2 rho C_D A_z v^2.
    t, states, adapter = _fly(lambda _t: np.array([0.0, 0.0, 3.0, 0.0]), 6.0, load_enu=(0.0, 0.0, -LOAD_N))
    vz = _world_velocity(states)[:, 2]
    drag = 0.5 * P.air_density_kg_m3 * P.body_drag_coefficient * P.body_area_z_m2
    spare = P.max_thrust_n - P.mass_kg * P.gravity_m_s2 - LOAD_N
    terminal = max(np.roots([drag, P.max_thrust_n / P.axial_thrust_loss_speed_m_s, -spare]))
    print(f"saturated climb: {vz[-1]:.3f} m/s (terminal {terminal:.3f} m/s)")
    assert adapter.last_command.saturated
    assert adapter.last_command.collective_thrust_n == pytest.approx(P.max_thrust_n, rel=1e-12)
    assert vz.max() < terminal and vz[-1] == pytest.approx(terminal, rel=0.02)
    tilt = [math.acos(quat_to_rotmat(s[qk.I_QUAT : qk.I_QUAT + 4])[2, 2]) for s in states]
    assert max(tilt) < 1e-6


def test_closed_loop_holds_hover_with_a_load() -> None:
    """10 N at the joint, the loaded trim as feed-forward; the start is disturbed (rotors at the
    unloaded hover speed, as if the load had just been hooked on, and 2.8 cm/s of horizontal
    drift): within 2 cm for 10 s, back to the start, and the rotors then carry weight plus load."""
    load = (0.0, 0.0, -LOAD_N)
    trim = _trim(load)
    start = trim.state.copy()
    start[qk.I_ROTOR_SPEED :] = _trim().rotor_speeds_rad_s
    start[qk.I_VEL : qk.I_VEL + 3] = [0.02, -0.02, 0.0]
    t, states, adapter = _fly(lambda _t: np.zeros(4), 10.0, load_enu=load, trim=trim, start=start)
    drift = np.linalg.norm(states[:, :3] - states[0, :3], axis=1)
    assert drift.max() < 0.02
    assert drift[-1] < 1e-3
    cmd = np.array(adapter.last_command.motor_commands)
    out = qk.outputs(states[-1], cmd, ZERO3, enu_to_ned(np.array(load)), P.kernel())
    assert -out[qk.O_ROTOR_FORCE_N + 2] == pytest.approx(P.mass_kg * P.gravity_m_s2 + LOAD_N, rel=1e-3)


def _hover_damping() -> tuple[float, float, float]:
    """Linear damping of the hovering X500 [1/s]: horizontal (rotor drag 4 w c_d / m), vertical
    (axial thrust loss T / (25 m/s m)), heading (rotor drag at the arms 4 w c_d r^2 / Izz)."""
    w = _trim().rotor_speeds_rad_s[0]
    weight = P.mass_kg * P.gravity_m_s2
    horizontal = 4 * w * P.rotor_drag_coefficient_n_s2_m / P.mass_kg
    vertical = weight / (P.axial_thrust_loss_speed_m_s * P.mass_kg)
    arm_sq = P.rotor_arm_x_m**2 + P.rotor_arm_y_m**2
    heading = 4 * w * P.rotor_drag_coefficient_n_s2_m * arm_sq / P.inertia_kg_m2[2]
    return horizontal, vertical, heading


@pytest.mark.parametrize("axis", ["x", "y", "z", "yaw"])
def test_step_responses_match_the_loop_design(axis) -> None:
    """1 m/s steps in x, y, z and a 0.5 rad/s heading-rate step. Expected rise time and overshoot
    from the gains: the PI loop on the vehicle's linear damping with the inner loop as one lag
    (attitude 1/attitude_kp for x, y; the motors for z and yaw). Bounds: rise time within 15 %,
    overshoot within 3 points of that model; little coupling into the other axes (a tilt costs
    vertical thrust for a moment, and the motors' faster spin-up than spin-down lifts the vehicle
    briefly in a yaw step: both ~1 cm/s)."""
    horizontal, vertical, heading = _hover_damping()
    tau_mean = 0.5 * (P.motor_time_constant_up_s + P.motor_time_constant_down_s)
    index = {"x": 0, "y": 1, "z": 2, "yaw": 3}[axis]
    size = 0.5 if axis == "yaw" else 1.0
    if axis == "z":
        model = _linear_loop(
            GAINS.climb_kp_per_s, GAINS.climb_ki_per_s2, vertical, P.motor_time_constant_up_s
        )
    elif axis == "yaw":
        model = _linear_loop(GAINS.yaw_rate_kp_per_s, GAINS.yaw_rate_ki_per_s2, heading, tau_mean)
    else:
        model = _linear_loop(
            GAINS.speed_kp_per_s, GAINS.speed_ki_per_s2, horizontal, 1.0 / GAINS.attitude_kp_per_s
        )
    v_c = np.zeros(4)
    v_c[index] = size
    t, states, _ = _fly(lambda _t: v_c, 6.0)
    response = np.column_stack(
        [_world_velocity(states), [vehicle_state(s).heading_rate_rad_s() for s in states]]
    )
    rise, overshoot = _rise_and_overshoot(t, response[:, index], size)
    print(
        f"{axis}: rise {rise:.3f} s (model {model[0]:.3f}), overshoot {overshoot:.3f} (model {model[1]:.3f})"
    )
    assert rise == pytest.approx(model[0], rel=0.15)
    assert overshoot == pytest.approx(model[1], abs=0.03)
    assert response[-1, index] == pytest.approx(size, rel=0.02)
    coupling = np.abs(response).max(axis=0)
    coupling[index] = 0.0
    assert coupling[:3].max() < 0.02 and coupling[3] < 0.002


def test_wind_is_rejected() -> None:
    """A 5 m/s wind from the west while hovering: the velocity error decays and the drift settles
    at the drag the integrator takes over, F / (m ki) (the kinematic controller closes the
    position loop)."""
    wind = np.array([5.0, 0.0, 0.0])
    t, states, adapter = _fly(lambda _t: np.zeros(4), 15.0, wind_enu=wind)
    drift = states[:, qk.I_POS + 1] - states[0, qk.I_POS + 1]  # NED east
    windy = hover_trim(P, wind_ned=enu_to_ned(wind))
    drag = windy.thrust_n * math.sin(math.acos(quat_to_rotmat(windy.state[qk.I_QUAT : qk.I_QUAT + 4])[2, 2]))
    expected = drag / (P.mass_kg * GAINS.speed_ki_per_s2)
    speed = np.abs(_world_velocity(states)[:, 0])
    print(f"wind: drift {drift[-1]:.3f} m (expected {expected:.3f}), peak speed {speed.max():.3f} m/s")
    assert drift[-1] == pytest.approx(expected, rel=0.02)
    assert drift.max() < 1.02 * expected
    assert speed[t >= 10.0].max() < 0.01 * speed.max() and speed[-1] < 1e-3
    assert abs(drift[-1] - drift[t >= 12.0][0]) < 0.01 * expected  # settled
