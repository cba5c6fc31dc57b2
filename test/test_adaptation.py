"""Unit tests of the adaptation stage: heading-frame rotation, signs, saturation, anti-windup,
reset, the state helper and parameter checks (no physics integration)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nsb_transport import frames
from nsb_transport.sim.testbed import Testbed, vehicle_states
from nsb_transport.vehicles.adaptation import VehicleAdapter, VehicleState, heading_frame
from nsb_transport.vehicles.xcell60 import dynamics_kernel as xk
from nsb_transport.vehicles.xcell60.adaptation import XCellAdaptation, XCellAdaptationParams
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.vehicles.xcell60.trim import hover_trim

HELI = XCellParams()
TRIM = hover_trim(HELI)
DT_S = 0.002


def _state(yaw_rad=0.0, velocity=(0.0, 0.0, 0.0), roll_rad=None, pitch_rad=None, rates=(0.0, 0.0, 0.0)):
    return VehicleState(
        position_m=(0.0, 0.0, 10.0),
        velocity_m_s=tuple(float(v) for v in velocity),
        roll_rad=TRIM.roll_rad if roll_rad is None else roll_rad,
        pitch_rad=-TRIM.pitch_rad if pitch_rad is None else pitch_rad,
        yaw_rad=yaw_rad,
        body_rates_rad_s=rates,
        rotor_speed_rad_s=167.0,
    )


def _adapter(**gains) -> XCellAdaptation:
    adapter = XCellAdaptation(XCellAdaptationParams(**gains), TRIM, HELI)
    adapter.reset(_state())
    return adapter


def test_implements_the_vehicle_interface():
    assert isinstance(_adapter(), VehicleAdapter)
    assert _adapter().command_size == xk.CMD_SIZE


def test_heading_frame_rotation():
    fwd, left = heading_frame(0.0, 1.0, 0.5 * math.pi)  # north-going, facing north
    assert fwd == pytest.approx(1.0) and left == pytest.approx(0.0, abs=1e-15)
    fwd, left = heading_frame(1.0, 0.0, 0.5 * math.pi)  # east-going, facing north: to the right
    assert fwd == pytest.approx(0.0, abs=1e-15) and left == pytest.approx(-1.0)
    rng = np.random.default_rng(3)
    for vx, vy, yaw in rng.uniform(-3.0, 3.0, (20, 3)):
        fwd, left = heading_frame(vx, vy, yaw)
        assert math.hypot(fwd, left) == pytest.approx(math.hypot(vx, vy))
        assert fwd * math.cos(yaw) - left * math.sin(yaw) == pytest.approx(vx)


def test_at_trim_with_zero_command_outputs_the_trim_commands():
    np.testing.assert_allclose(_adapter().update(np.zeros(4), _state(), DT_S), TRIM.cmd, atol=1e-15)


def test_commands_rotate_with_the_heading():
    # A world command along the heading gives the same servo commands at any heading.
    reference = _adapter().update(np.array([0.8, -0.3, 0.2, 0.1]), _state(0.0), DT_S)
    for yaw in (0.7, 0.5 * math.pi, -2.5):
        c, s = math.cos(yaw), math.sin(yaw)
        v_c = np.array([0.8 * c + 0.3 * s, 0.8 * s - 0.3 * c, 0.2, 0.1])
        np.testing.assert_allclose(_adapter().update(v_c, _state(yaw), DT_S), reference, atol=1e-14)


def test_command_signs():
    trim = TRIM.cmd
    fwd = _adapter().update(np.array([1.0, 0.0, 0.0, 0.0]), _state(), DT_S)
    assert fwd[1] < trim[1] and fwd[2] == pytest.approx(trim[2])  # nose down, no roll
    left = _adapter().update(np.array([0.0, 1.0, 0.0, 0.0]), _state(), DT_S)
    assert left[2] < trim[2] and left[1] == pytest.approx(trim[1])  # roll left
    climb = _adapter().update(np.array([0.0, 0.0, 0.5, 0.0]), _state(), DT_S)
    assert climb[0] == pytest.approx(trim[0] + 0.5 * XCellAdaptationParams().climb_kp_rad_s_m)
    turn_left = _adapter().update(np.array([0.0, 0.0, 0.0, 0.3]), _state(), DT_S)
    assert turn_left[3] < trim[3]  # less tail pitch: nose left
    # Facing north, an east command is a flight to the right: roll right.
    east = _adapter().update(np.array([1.0, 0.0, 0.0, 0.0]), _state(0.5 * math.pi), DT_S)
    assert east[2] > trim[2] and east[1] == pytest.approx(trim[1])


def test_outputs_saturate_at_the_input_ranges():
    limits = (
        HELI.collective_limit_rad,
        HELI.cyclic_limit_rad,
        HELI.cyclic_limit_rad,
        HELI.tail_pitch_cmd_limit_rad,
    )
    # Huge demands (fast forward-left climb turning right) with the attitude far off.
    up = _adapter().update(
        np.array([100.0, 100.0, 100.0, -100.0]), _state(roll_rad=1.2, pitch_rad=-1.2), DT_S
    )
    np.testing.assert_allclose(up[:4], [limits[0], -limits[1], -limits[2], limits[3]])
    down = _adapter().update(
        np.array([-100.0, -100.0, -100.0, 100.0]), _state(roll_rad=-1.2, pitch_rad=1.2), DT_S
    )
    np.testing.assert_allclose(down[:4], [-limits[0], limits[1], limits[2], -limits[3]])
    assert up[4] == down[4] == 167.0


def test_tilt_demand_is_bounded():
    tilt = XCellAdaptationParams().max_tilt_rad
    # Already pitched nose-down at the bound: more forward demand asks for no more cyclic.
    cmd = _adapter().update(np.array([50.0, 0.0, 0.0, 0.0]), _state(pitch_rad=tilt), DT_S)
    assert cmd[1] == pytest.approx(TRIM.lon_cyclic_rad, abs=1e-15)
    cmd = _adapter().update(np.array([0.0, 50.0, 0.0, 0.0]), _state(roll_rad=-tilt), DT_S)
    assert cmd[2] == pytest.approx(TRIM.lat_cyclic_rad, abs=1e-15)


def test_integrators_integrate_when_not_saturated():
    p = XCellAdaptationParams()
    adapter = _adapter()
    for _ in range(500):  # 1 s of small errors
        adapter.update(np.array([0.1, 0.0, 0.1, 0.05]), _state(), DT_S)
    assert adapter.climb_integral_rad == pytest.approx(p.climb_ki_rad_m * 0.1 * 1.0)
    assert adapter.forward_integral_m_s2 == pytest.approx(p.speed_ki_per_s2 * 0.1 * 1.0)
    assert adapter.yaw_integral_rad == pytest.approx(p.yaw_rate_ki_rad_rad * 0.05 * 1.0)


def test_anti_windup_stops_integration_in_saturation():
    adapter = _adapter()
    # 10 s of demands that saturate collective, tilt and tail pitch.
    for _ in range(5000):
        adapter.update(np.array([30.0, 30.0, 10.0, 5.0]), _state(), DT_S)
    # Without anti-windup the climb integral alone would be 0.02 * 10 * 10 = 2 rad.
    assert adapter.climb_integral_rad < HELI.collective_limit_rad - TRIM.collective_rad
    assert abs(adapter.forward_integral_m_s2) < 1e-12 and abs(adapter.left_integral_m_s2) < 1e-12
    assert abs(adapter.yaw_integral_rad) < HELI.tail_pitch_cmd_limit_rad + abs(TRIM.tail_pitch_cmd_rad)
    # Back at zero error the outputs leave saturation at once.
    cmd = adapter.update(np.zeros(4), _state(), DT_S)
    assert abs(cmd[0]) < HELI.collective_limit_rad and abs(cmd[3]) < HELI.tail_pitch_cmd_limit_rad
    np.testing.assert_allclose(cmd[1:3], TRIM.cmd[1:3], atol=1e-12)


def test_reset_forgets_the_history():
    adapter = _adapter()
    for k in range(300):
        adapter.update(np.array([0.4, -0.2, 0.3, 0.1]), _state(velocity=(0.0, 0.0, 0.001 * k)), DT_S)
    start = _state(yaw_rad=0.3, velocity=(0.2, 0.1, -0.1))
    adapter.reset(start)
    fresh = XCellAdaptation(XCellAdaptationParams(), TRIM, HELI)
    fresh.reset(start)
    v_c = np.array([0.5, 0.5, 0.1, -0.2])
    np.testing.assert_array_equal(adapter.update(v_c, start, DT_S), fresh.update(v_c, start, DT_S))


def test_vertical_acceleration_derivative():
    p = XCellAdaptationParams()
    adapter = _adapter()
    accel = 1.0  # climbing faster by 1 m/s^2, commanded speed always equal to the measured one
    for k in range(1, 501):
        vz = accel * k * DT_S
        cmd = adapter.update(np.array([0.0, 0.0, vz, 0.0]), _state(velocity=(0.0, 0.0, vz)), DT_S)
    assert cmd[0] == pytest.approx(TRIM.collective_rad - p.climb_kd_rad_s2_m * accel, abs=1e-9)


def test_vehicle_states_from_the_testbed():
    tb = Testbed.hovering(np.array([[1.0, 2.0, 10.0]]), np.array([0.0]), carry_payload=False, lidar=None)
    roll, pitch_ned, yaw_ned = 0.1, 0.2, 0.3
    tb.states[0, xk.I_QUAT : xk.I_QUAT + 4] = frames.euler_to_quat(roll, pitch_ned, yaw_ned)
    tb.states[0, xk.I_RATES : xk.I_RATES + 3] = (0.01, 0.02, 0.03)  # FRD
    (s,) = vehicle_states(tb)
    assert s.position_m == pytest.approx((1.0, 2.0, 10.0))
    assert (s.roll_rad, s.pitch_rad, s.yaw_rad) == pytest.approx((roll, -pitch_ned, 0.5 * math.pi - yaw_ned))
    # Same angles from the ENU/FLU quaternion, an independent path.
    assert (s.roll_rad, s.pitch_rad, s.yaw_rad) == pytest.approx(
        tuple(frames.quat_to_euler(tb.attitude_enu()[0]))
    )
    assert s.body_rates_rad_s == pytest.approx((0.01, -0.02, -0.03))
    assert s.rotor_speed_rad_s == pytest.approx(167.0)
    level = _state(roll_rad=0.0, pitch_rad=0.0, rates=(0.0, 0.0, 0.4))
    assert level.heading_rate_rad_s() == pytest.approx(0.4)


@pytest.mark.parametrize(
    "bad",
    [
        {"climb_kp_rad_s_m": -0.1},
        {"speed_ki_per_s2": math.nan},
        {"max_tilt_rad": 2.0},
        {"accel_filter_time_constant_s": 0.0},
        {"rotor_speed_cmd_rad_s": 0.0},
    ],
)
def test_bad_parameters_raise(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        XCellAdaptationParams(**bad)


def test_bad_time_step_raises():
    with pytest.raises(ValueError, match="dt_s"):
        _adapter().update(np.zeros(4), _state(), 0.0)
