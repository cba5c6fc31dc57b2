"""Closed loop of the X-Cell adaptation stage (500 Hz) on the physics testbed (1 kHz RK4).

Hover and wind tests close a simple position loop in the test, v_c = K (p* - p) saturated, with
a heading-rate command from the heading error; the adaptation stage only sees velocities.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nsb_transport import frames
from nsb_transport.sim.testbed import Testbed, vehicle_states
from nsb_transport.vehicles.xcell60.adaptation import XCellAdaptation
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.vehicles.xcell60.trim import hover_trim
from nsb_transport.wind import ConstantWind

DT_S = 0.002  # adaptation period: 500 Hz, two 1 ms physics steps
START_ENU = np.array([[0.0, 0.0, 10.0]])
POSITION_GAIN_PER_S = 1.0  # test position loop K [1/s]
MAX_SPEED_M_S = 2.0  # saturation of the test position loop [m/s]
HEADING_GAIN_PER_S = 1.5  # heading-rate command per heading error [1/s]
MAX_HEADING_RATE_RAD_S = 0.5


def _position_hold(target_enu: np.ndarray, target_yaw_rad: float):
    def command(state) -> np.ndarray:
        v = np.clip(
            POSITION_GAIN_PER_S * (target_enu - np.array(state.position_m)), -MAX_SPEED_M_S, MAX_SPEED_M_S
        )
        yaw_err = math.remainder(target_yaw_rad - state.yaw_rad, 2.0 * math.pi)
        rate = float(np.clip(HEADING_GAIN_PER_S * yaw_err, -MAX_HEADING_RATE_RAD_S, MAX_HEADING_RATE_RAD_S))
        return np.array([v[0], v[1], v[2], rate])

    return command


def _fly(tb: Testbed, adapters: list[XCellAdaptation], commands, duration_s: float) -> dict[str, np.ndarray]:
    """Run the loop for duration_s; log time (k,), positions and velocities (k, n, 3) [ENU],
    heading rates and headings (k, n)."""
    for adapter, state in zip(adapters, vehicle_states(tb), strict=True):
        adapter.reset(state)
    n_steps = round(duration_s / DT_S)
    log = {k: [] for k in ("t", "pos", "vel", "rate", "yaw")}
    servo = np.empty((tb.n_vehicles, 5))
    for _ in range(n_steps):
        states = vehicle_states(tb)
        for i, state in enumerate(states):
            servo[i] = adapters[i].update(commands[i](state), state, DT_S)
        tb.step(servo, n_steps=2)
        log["t"].append(tb.time_s)
        log["pos"].append(tb.position_enu())
        log["vel"].append(tb.velocity_enu())
        after = vehicle_states(tb)
        log["rate"].append([s.heading_rate_rad_s() for s in after])
        log["yaw"].append([s.yaw_rad for s in after])
    return {k: np.array(v) for k, v in log.items()}


def _single(yaw_enu_rad: float = 0.0, wind=None) -> Testbed:
    return Testbed.hovering(START_ENU, np.array([yaw_enu_rad]), carry_payload=False, lidar=None, wind=wind)


def test_hover_holds_position_within_0p1_m():
    # The exact trim would hold by itself; feed-forward from a trim under a cable pull of
    # (1, 1, 3) N NED that is not there leaves the integrators a real offset to absorb.
    wrong_trim = hover_trim(XCellParams(), load_force_ned=np.array([1.0, 1.0, 3.0]))
    tb = _single(0.4)
    log = _fly(tb, [XCellAdaptation(trim=wrong_trim)], [_position_hold(START_ENU[0], 0.4)], 8.0)
    deviation = np.linalg.norm(log["pos"][:, 0] - START_ENU[0], axis=1)
    assert deviation.max() > 0.01  # the offset is felt ...
    assert deviation.max() < 0.1  # ... and held within 0.1 m
    assert deviation[log["t"] > 6.0].max() < 0.05
    assert np.abs(log["yaw"][:, 0] - 0.4).max() < 0.02


def _settling_time_s(t: np.ndarray, y: np.ndarray, target: float, band: float) -> float:
    outside = np.nonzero(np.abs(y - target) > band * abs(target))[0]
    return 0.0 if outside.size == 0 else float(t[outside[-1]])


# (v_c, logged quantity, component): world velocity [m/s] or heading rate [rad/s].
STEPS = {
    "forward 1 m/s": (np.array([1.0, 0.0, 0.0, 0.0]), "vel", 0),
    "sideways 1 m/s": (np.array([0.0, 1.0, 0.0, 0.0]), "vel", 1),
    "climb 0.5 m/s": (np.array([0.0, 0.0, 0.5, 0.0]), "vel", 2),
    "yaw rate 0.3 rad/s": (np.array([0.0, 0.0, 0.0, 0.3]), "rate", 0),
}


@pytest.mark.parametrize("name", list(STEPS))
def test_velocity_step_settles_with_small_steady_error(name):
    v_c, quantity, axis = STEPS[name]
    tb = _single(0.0)
    log = _fly(tb, [XCellAdaptation()], [lambda state: v_c], 6.0)
    target = float(v_c[axis] if quantity == "vel" else v_c[3])
    y = log[quantity][:, 0, axis] if quantity == "vel" else log["rate"][:, 0]
    t = log["t"]
    steady = y[t > t[-1] - 1.0].mean()
    assert abs(steady - target) < 0.05 * abs(target)
    assert _settling_time_s(t, y, target, 0.05) < 4.0
    assert y.max() < 1.15 * target  # well damped: overshoot below 15 %
    # The other translational axes stay nearly still.
    others = [k for k in range(3) if not (quantity == "vel" and k == axis)]
    assert np.abs(log["vel"][:, 0, others]).max() < 0.1 * max(abs(target), 1.0)


@pytest.mark.parametrize("world_velocity", [(1.0, 0.0), (0.0, 1.0)])
def test_world_velocity_matches_with_heading_90_deg(world_velocity):
    # Heading north: a world x command is sideways flight for the vehicle, y is forward.
    v_c = np.array([*world_velocity, 0.0, 0.0])
    tb = _single(0.5 * math.pi)
    log = _fly(tb, [XCellAdaptation()], [lambda state: v_c], 6.0)
    t = log["t"]
    steady = log["vel"][t > t[-1] - 1.0, 0, :].mean(axis=0)
    np.testing.assert_allclose(steady[:2], v_c[:2], atol=0.05)
    assert abs(steady[2]) < 0.05
    assert np.abs(log["yaw"][:, 0] - 0.5 * math.pi).max() < 0.1


def test_wind_8p5_m_s_switched_on_is_rejected_within_0p3_m():
    onset_s = 1.0
    tb = _single(0.0, wind=ConstantWind.toward((-1.0, -1.0, 0.0), 8.5, start_s=onset_s))
    log = _fly(tb, [XCellAdaptation()], [_position_hold(START_ENU[0], 0.0)], 11.0)
    t = log["t"]
    deviation = np.linalg.norm(log["pos"][:, 0] - START_ENU[0], axis=1)
    assert deviation[t < onset_s].max() < 0.05
    assert deviation.max() > 0.3  # the gust really pushes the vehicle ...
    assert deviation[t > 9.0].max() < 0.3  # ... and the loop brings it back
    assert deviation[-1] < deviation[t > 6.0].max()  # still converging, not drifting


def test_four_helicopters_with_payload_hold_position():
    half = 2.0  # regular square of 4 m
    pos = np.array([[half, half, 10.0], [-half, half, 10.0], [-half, -half, 10.0], [half, -half, 10.0]])
    yaw = np.zeros(4)
    tb = Testbed.hovering(pos, yaw, carry_payload=True, lidar=None)
    heli = XCellParams()
    # Feed-forward from each vehicle's trim under its measured cable force.
    adapters = [
        XCellAdaptation(
            trim=hover_trim(heli, load_force_ned=frames.enu_to_ned(f), yaw_ned_rad=frames.yaw_enu_to_ned(0.0))
        )
        for f in tb.cable_force_enu
    ]
    log = _fly(tb, adapters, [_position_hold(p, 0.0) for p in pos], 10.0)
    deviation = np.linalg.norm(log["pos"] - pos[None], axis=2)
    assert deviation.max() < 0.3
    assert np.all(np.isfinite(tb.payload_position_enu()))
    assert abs(tb.payload_position_enu()[2] - 4.4) < 0.5  # hangs ~6 m below, still there
