"""Every key a scenario file accepts takes effect (issue 9): set to another valid value, it changes
what the run does (a controller update on fixed inputs, an adapter, helicopter, cable or LiDAR
evaluation, a short closed loop or run), or the loader rejects it with one line naming it.

The override sections are enumerated from their dataclasses (and the loader's own extra keys),
the other sections from the loader's key lists, so a key added later is tested here at once.
"""

from __future__ import annotations

import copy
import dataclasses
import io
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from nsb_transport.cables.cable import CableState, CableSystem
from nsb_transport.cables.cable_params import AirGroundParams
from nsb_transport.composition import build_loop, scenario_adapter, scenario_controller
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.frames import euler_to_quat
from nsb_transport.runner import run_scenario
from nsb_transport.scenario import Scenario, ScenarioError, load_scenario
from nsb_transport.scenario import loader as ld
from nsb_transport.sensors.lidar import Lidar, LidarParams
from nsb_transport.sim.closed_loop import LoopRates
from nsb_transport.sim.testbed import SimulationDivergedError, TestbedParams
from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.quadrotor import dynamics_kernel as qk
from nsb_transport.vehicles.quadrotor.adaptation import QuadrotorAdaptationParams
from nsb_transport.vehicles.quadrotor.params import QuadrotorParams
from nsb_transport.vehicles.xcell60 import dynamics_kernel as xk
from nsb_transport.vehicles.xcell60.adaptation import XCellAdaptationParams
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.world.obstacles import Box, Cylinder, World

# The base scenario of every case: four vehicles on 5-mass cables along a curved 40 m path.
WAYPOINTS = [[0.0, 0.0, 10.0], [10.0, 0.0, 10.0], [18.0, 6.0, 11.0], [22.0, 14.0, 12.0], [24.0, 24.0, 12.0]]
BASE = {
    "duration": 0.3,
    "vehicles": {"count": 4},
    "cable": {"masses": 5},
    "path": {"type": "waypoints", "points": WAYPOINTS},
}
LOOP_S = 0.3  # simulated time of a closed-loop probe [s]


class Replace(dict):
    """A mapping that replaces the base's instead of merging into it (a path of another type)."""


def deep_merged(base: dict, fragment: dict) -> dict:
    """``base`` with ``fragment`` merged in: mappings key by key (but ``Replace``), anything else
    replaced."""
    out = copy.deepcopy(base)
    for key, value in fragment.items():
        if isinstance(value, dict) and not isinstance(value, Replace) and isinstance(out.get(key), dict):
            out[key] = deep_merged(out[key], value)
        elif isinstance(value, dict):
            out[key] = deep_merged({}, value)
        else:
            out[key] = copy.deepcopy(value)
    return out


@pytest.fixture(scope="module")
def load(tmp_path_factory) -> Callable[[dict], Scenario]:
    """The Scenario of BASE merged with a fragment (a new file each time)."""
    folder = tmp_path_factory.mktemp("keys")
    count = [0]

    def build(fragment: dict) -> Scenario:
        count[0] += 1
        file = folder / f"case{count[0]}.yaml"
        file.write_text(yaml.safe_dump(deep_merged(BASE, fragment)))
        return load_scenario(file)

    return build


def _flat(*parts) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(p, dtype=float)) for p in parts])


# ----------------------------------------------------------------------------- probes


def _with_return_past(
    range_m: np.ndarray, azimuth_rad: np.ndarray, elevation_rad: np.ndarray, pos: np.ndarray, yaw, i: int
) -> tuple:
    """Vehicle i's scan plus one return 1.8 m beyond the vehicle across the formation (the
    teammate filter's edge), in the gimbaled sensor frame."""
    toward = pos[(i + 2) % len(pos)] - pos[i]
    horizontal = math.hypot(toward[0], toward[1])
    return (
        np.append(range_m, np.linalg.norm(toward) + 1.8),
        np.append(azimuth_rad, math.atan2(toward[1], toward[0]) - yaw[i]),
        np.append(elevation_rad, math.atan2(toward[2], horizontal)),
    )


def controller_probe(scenario: Scenario) -> np.ndarray:
    """v_c and s(t) of the scenario's controller over eight updates on fixed inputs chosen so that
    every term acts: a pair inside d_min, altitudes and cable forces apart, the payload off the
    path 15 m before its end and jumping 6 m ahead (the tracker's window), scans with readings
    inside and outside [D_min, D_max] ahead, aside and below and one just past a teammate (then
    held); and one update with two
    vehicles 1.25 um apart (the coincident fallback)."""
    path = scenario.path
    n = scenario.n_vehicles
    offsets = scenario.formation.offsets_m(0.0)
    out = []
    controller = scenario_controller(scenario)
    ranges = np.array([8.0, 12.0, 15.0, 18.0, 6.0, 25.0, 9.5, 14.0])
    azimuth = np.array([0.0, 0.3, -0.5, 1.0, 0.0, 0.0, 0.05, 3.0])
    elevation = np.array([0.0, -0.3, 0.2, -0.4, 0.0, 0.0, -0.45, 0.1])
    for k in range(8):
        s = path.length_m - 15.0 + (6.0 if k >= 4 else 0.0) + 0.2 * k
        below = np.asarray(path.position(s), dtype=float) + [0.3, -0.4, 0.2]
        payload = below + [0.05 * k, 0.0, 0.0]  # swinging under the vehicles: h changes
        pos = np.column_stack((below[:2] + offsets, below[2] + 5.5 + 0.1 * np.arange(n)))
        pos[1, :2] = pos[0, :2] + 2.2 * (offsets[1] - offsets[0]) / np.linalg.norm(offsets[1] - offsets[0])
        vel = np.tile([0.8, -0.3, 0.1], (n, 1)) + 0.05 * k
        yaw = np.array([0.1, 0.5, -0.3, 1.0])[:n] + 0.02 * k
        forces = np.array([12.0, 14.5, 11.0, 13.5])[:n] + k * np.array([0.6, -0.4, 0.3, -0.1])[:n]
        scans = None
        if k in (0, 3):
            scans = [_with_return_past(ranges + 0.7 * i, azimuth, elevation, pos, yaw, i) for i in range(n)]
        v_c, status = controller.update(k / 60.0, pos, vel, yaw, payload, [0.5, 0.1, -0.1], forces, scans)
        out.append(_flat(v_c, status.s_m))
    coincident = scenario_controller(scenario)
    pos[3] = pos[2] + [1.25e-6, 0.0, 0.0]
    v_c, _ = coincident.update(0.0, pos, vel, yaw, payload, [0.0, 0.0, 0.0], forces, None)
    return _flat(*out, v_c)


def path_integral_probe(scenario: Scenario) -> np.ndarray:
    """v_c of the scenario's controller over 3 s of updates with no obstacle in view (the
    integral holds while the avoidance acts, and the controller probe's scans keep it acting),
    the payload 1 m beside the path under the fleet."""
    path = scenario.path
    n = scenario.n_vehicles
    offsets = scenario.formation.offsets_m(0.0)
    controller = scenario_controller(scenario)
    rate_hz = scenario.rates.controller_hz
    out = []
    for k in range(int(3.0 * rate_hz)):
        payload = np.asarray(path.position(20.0), dtype=float) + [0.0, 1.0, 0.0]
        pos = np.column_stack((payload[:2] + offsets, np.full(n, payload[2] + 5.5)))
        v_c, _ = controller.update(k / rate_hz, pos, np.zeros((n, 3)), np.zeros(n), payload, np.zeros(3),
                                   np.full(n, 12.0), None)  # fmt: skip
        out.append(v_c)
    return _flat(*out)


def adaptation_probe(scenario: Scenario) -> np.ndarray:
    """Servo commands of vehicle 0's adaptation stage over 60 periods of the scenario's rate,
    with a v_c far from the measured motion (tilt limit, integrators, vertical acceleration)."""
    adapter = scenario_adapter(scenario, 0, np.array([0.0, 0.0, -12.0]))
    dt = 1.0 / scenario.rates.adaptation_hz
    commands = []
    for k in range(60):
        state = VehicleState(
            position_m=(0.0, 0.0, 10.0 + 0.01 * k),
            velocity_m_s=(0.2 * math.sin(0.1 * k), 0.1, 0.3 * math.sin(0.2 * k)),
            roll_rad=0.05,
            pitch_rad=-0.04,
            yaw_rad=0.3 + 0.01 * k,
            body_rates_rad_s=(0.1, -0.05, 0.2),
            rotor_speed_rad_s=160.0,
        )
        commands.append(adapter.update(np.array([3.0, -2.0, 1.0, 0.6]), state, dt))
    return _flat(commands)


def quadrotor_adaptation_probe(scenario: Scenario) -> np.ndarray:
    """Motor commands of vehicle 0's quadrotor adaptation stage over 60 periods, with a v_c off
    the measured motion but within the thrust and tilt limits (a saturated vector hides the
    velocity gains), and one far beyond them (the tilt limit)."""
    adapter = scenario_adapter(scenario, 0, np.array([0.0, 0.0, -4.0]))
    dt = 1.0 / scenario.rates.adaptation_hz
    commands = []
    for k in range(60):
        state = VehicleState(
            position_m=(0.0, 0.0, 10.0 + 0.01 * k),
            velocity_m_s=(0.2 * math.sin(0.1 * k), 0.1, 0.3 * math.sin(0.2 * k)),
            roll_rad=0.05,
            pitch_rad=-0.04,
            yaw_rad=0.3 + 0.01 * k,
            body_rates_rad_s=(0.1, -0.05, 0.2),
        )
        v_c = np.array([0.6, -0.4, 0.2, 0.3]) if k < 40 else np.array([8.0, 0.0, 0.0, 0.0])
        commands.append(adapter.update(v_c, state, dt))
    return _flat(commands)


def quadrotor_probe(scenario: Scenario) -> np.ndarray:
    """X500 state derivatives and outputs of the scenario's quadrotor model at states away from
    every symmetry (wind, a cable load, rotors speeding up and slowing down, axial flow), and
    the start positions (the joint offset sets their height)."""
    params = next(v.params for v in scenario.vehicles if v.kind == "quadrotor")
    kp = params.kernel()
    out = [scenario.vehicle_pos_enu]
    for velocity, euler in (([3.0, -1.5, 2.0], (0.2, -0.15, 0.9)), ([0.0, 0.0, 0.0], (0.0, 0.0, 0.0))):
        state = np.zeros(qk.STATE_SIZE)
        state[qk.I_POS : qk.I_POS + 3] = [3.0, -2.0, -10.0]
        state[qk.I_VEL : qk.I_VEL + 3] = velocity
        state[qk.I_QUAT : qk.I_QUAT + 4] = euler_to_quat(*euler)
        state[qk.I_RATES : qk.I_RATES + 3] = [0.3, -0.2, 0.25]
        state[qk.I_ROTOR_SPEED : qk.I_ROTOR_SPEED + 4] = [700.0, 720.0, 680.0, 710.0]
        command = np.array([0.9, 0.2, 0.5, 0.7])
        for wind in ([-2.0, 3.0, 0.5], [0.0, 0.0, 0.0]):
            wind = np.array(wind)
            load = np.array([1.0, -2.0, 6.0])
            out += [qk.derivative(state, command, wind, load, kp), qk.outputs(state, command, wind, load, kp)]
    return _flat(*out)


def helicopter_probe(scenario: Scenario) -> np.ndarray:
    """X-Cell state derivatives and outputs at states away from every symmetry (wind, a cable
    load), one with commands beyond their ranges and the rotor slow, one in hover, one in a fast
    descent at full collective (C_T at its clip)."""
    kp = scenario.heli.kernel()
    out = []
    cases = (
        ([3.0, -1.5, 0.7], (0.2, -0.15, 0.9), 160.0, [0.09, 0.01, -0.02, 0.05, 167.0]),
        ([1.0, 0.5, -0.3], (-0.1, 0.1, 0.2), 30.0, [0.25, 0.12, -0.13, 0.5, 150.0]),
        ([0.0, 0.0, 0.0], (0.0, 0.0, 0.0), 167.0, [0.1, 0.0, 0.0, 0.075, 167.0]),
        ([0.0, 0.0, 20.0], (0.0, 0.0, 0.0), 167.0, [0.18, 0.0, 0.0, 0.075, 167.0]),
    )
    for velocity, euler, omega, cmd in cases:
        state = np.zeros(xk.STATE_SIZE)
        state[xk.I_POS : xk.I_POS + 3] = [3.0, -2.0, -10.0]
        state[xk.I_VEL : xk.I_VEL + 3] = velocity
        state[xk.I_QUAT : xk.I_QUAT + 4] = euler_to_quat(*euler)
        state[xk.I_RATES : xk.I_RATES + 3] = [0.3, -0.2, 0.25]
        state[xk.I_A1], state[xk.I_B1] = 0.01, -0.02
        state[xk.I_OMEGA], state[xk.I_GOV] = omega, 27.0
        for servo in (xk.I_SERVO_COL, xk.I_SERVO_LON, xk.I_SERVO_LAT):
            state[servo + xk.SERVO_RATE] = 0.3
            state[servo + xk.SERVO_OUT] = 0.05
        state[xk.I_SERVO_TAIL + xk.SERVO_RATE] = -0.2  # second order: no lead-lag state
        for i, servo in enumerate((xk.I_SERVO_COL, xk.I_SERVO_LON, xk.I_SERVO_LAT, xk.I_SERVO_TAIL)):
            state[servo + xk.SERVO_POS] = cmd[i]  # the surfaces where the commands put them
        command = np.array(cmd)
        for wind in ([-2.0, 3.0, 0.5], [0.0, 0.0, 0.0]):
            wind = np.array(wind)
            load = np.array([1.0, -2.0, 12.0])
            out += [xk.derivative(state, command, wind, load, kp), xk.outputs(state, command, wind, load, kp)]
    return _flat(*out)


def cable_probe(scenario: Scenario) -> np.ndarray:
    """Five 1 ms steps of the scenario's cables and payload from a moving state with the payload
    below the ground, in wind: every cable, payload and environment constant acts."""
    params = scenario.cables
    cable, env = params.cable, params.env
    ground = env.ground_height_m
    payload = np.array([0.0, 0.0, ground - 0.3])
    corners = np.array([[2.0, 2.0], [-2.0, 2.0], [-2.0, -2.0], [2.0, -2.0]])
    height = math.sqrt(cable.length_m**2 - 8.0) * 0.995
    anchors = np.column_stack((corners, np.full(4, payload[2] + height)))
    u = (np.arange(1, cable.n_masses + 1) / (cable.n_masses + 1))[None, :, None]
    masses = anchors[:, None, :] + u * (payload - anchors)[:, None, :]
    velocity = np.broadcast_to([0.4, -0.3, -0.2], masses.shape).copy()
    state = CableState(masses, velocity, payload, np.array([0.5, -0.2, -0.6]))
    system = CableSystem(state, anchors, cable, params.payload, env)
    forces = [system.step(anchors, anchors + [0.01, 0.0, 0.0], np.array([3.0, -1.0, 0.5]), 1e-3).copy()]
    for _ in range(4):
        forces.append(system.step(anchors, anchors, np.array([3.0, -1.0, 0.5]), 1e-3).copy())
    state = (system.mass_pos_enu, system.mass_vel_enu, system.payload_pos_enu, system.payload_vel_enu)
    return _flat(*forces, *state)


def lidar_probe(scenario: Scenario) -> np.ndarray:
    """One scan with the scenario's LiDAR of a box 30 m ahead, a box 45 m aside, a cylinder, the
    ground, two other vehicles and the payload."""
    ahead, aside = Box((30.0, 0.0, 10.0), (2.0, 6.0, 8.0)), Box((0.0, 45.0, 10.0), (6.0, 2.0, 8.0))
    world = World((ahead, aside, Cylinder((-15.0, -10.0), 1.5, height_m=30.0)), ground_height_m=0.0)
    scan = Lidar(scenario.lidar).scan(
        np.array([0.0, 0.0, 10.0]),
        0.2,
        world,
        other_vehicle_pos=np.array([[3.0, 0.0, 10.0], [0.0, -3.0, 10.5]]),
        payload_pos=np.array([6.0, 0.0, 8.0]),
        payload_edge_m=0.25,
    )
    return _flat(scan.range_m, scan.azimuth_rad, scan.elevation_rad)


def loop_probe(scenario: Scenario) -> np.ndarray:
    """LOOP_S of the embedded closed loop: controller updates and scans taken, the final state;
    or the divergence the testbed reported (its message's length, then NaN)."""
    loop = build_loop(scenario)
    counts = {"controller": 0, "scans": 0, "scan_stamp": -1.0}

    def observe(tick) -> None:
        counts["controller"] += tick.status is not None
        scans = loop.testbed.latest_scans
        if scans and scans[0].stamp_s != counts["scan_stamp"]:
            counts["scan_stamp"] = scans[0].stamp_s
            counts["scans"] += 1

    try:
        loop.run(LOOP_S, observer=observe)
    except SimulationDivergedError as error:
        return np.array([len(str(error)), math.nan])
    tb = loop.testbed
    return _flat(counts["controller"], counts["scans"], tb.time_s, tb.states, tb.payload_position_enu())


PROBES: dict[str, Callable[[Scenario], np.ndarray]] = {
    "controller": controller_probe,
    "adaptation": adaptation_probe,
    "helicopter": helicopter_probe,
    "quadrotor": quadrotor_probe,
    "quadrotor_adaptation": quadrotor_adaptation_probe,
    "environment": cable_probe,
    "lidar": lidar_probe,
    "testbed": loop_probe,
}
"""The probe of each override section; PROBE_OF names the keys that another probe shows."""
QUADROTORS = {"vehicles": {"type": "quadrotor"}, "payload": {"mass": 1.0}}
SECTION_CONTEXT = {"quadrotor": QUADROTORS, "quadrotor_adaptation": QUADROTORS}
"""What the cases of a section need: the quadrotor sections act on quadrotors, with a payload
they can lift."""
LINE_FORMATION = {  # the swing damping acts on formations on one line only
    "formation": {"offsets": [[-5.25, 0.0], [-1.75, 0.0], [1.75, 0.0], [5.25, 0.0]]},
    "cable": {"length": 9.0},
}
CONTEXT = {
    # Keys that act only together with another setting: both runs of the case get it.
    "controller.force_gain_1_n": {"controller": {"load_law": "paper"}},
    "controller.share_loop_gain_1_s": {"controller": {"share_loop_bounce_fraction": 0.0}},
    # The probe flies 15 m before the path's end: the default 36 m stop would hide the turn limit.
    "controller.turn_acceleration_max_m_s2": {"controller": {"end_slowdown_distance_m": 12.0}},
    # The tilt term's b is raised for loads lighter than share_tilt_light_load_kg (3 kg).
    "controller.share_tilt_light_load_kg": {"payload": {"mass": 1.0}},
    "controller.share_tilt_raise_max": {"payload": {"mass": 1.0}},
    "controller.swing_damping_gain_1_s": LINE_FORMATION,
    "controller.swing_washout_s": LINE_FORMATION,
    "controller.turn_lookahead_m": {  # a bend ahead of where the probe flies, the limit acting
        "controller": {"turn_acceleration_max_m_s2": 0.05},
        "path": Replace(
            type="waypoints",
            points=[[0.0, 0.0, 10.0], [30.0, 0.0, 10.0], [33.0, 1.0, 10.0], [34.0, 4.0, 10.0]],
        ),
    },
}
PROBE_OF = {
    "controller.path_integral_gain_1_s2": path_integral_probe,
    "controller.path_integral_limit_m_s": path_integral_probe,
    "controller.rate_hz": loop_probe,
    "adaptation.rate_hz": loop_probe,
    "lidar.rate_hz": loop_probe,
}
VALUES = {
    "controller.end_slowdown_profile": ["linear"],
    # Where 1.5 x and 0.5 x the default do not fit (a choice) or do not act on the probe (a limit
    # the probe must reach, an iteration it must stop early).
    "controller.swing_rate_gain": [0.0, 1.0],
    "controller.load_law": ["paper"],
    "controller.speed_limit_m_s": [1.0],
    "controller.path_integral_limit_m_s": [0.01],  # 3 s of a 1 m error stay below the default
    "helicopter.inflow_max_iterations": [2],
    # 1.5 x and 0.5 x leave no hover trim (the loader rejects them): 1.1 x.
    "helicopter.nominal_rotor_speed_rad_s": [185.0],
    "helicopter.main_rotor_radius_m": [0.85],
    "helicopter.rotor_speed_floor_rad_s": [40.0],
    "quadrotor_adaptation.rate_integral_limit_rad_s2": [0.1],  # the probe's integral stays below
    "testbed.max_body_speed_m_s": [0.05],
    "testbed.max_body_rate_rad_s": [0.001],
    "testbed.max_link_stretch": [1.0001],
}


def candidates(key: str, default: object) -> list:
    """Values to try for ``key``: VALUES' own, else 1.5 x and 0.5 x the default (or its negation,
    + 1 and x 2 for integers)."""
    if key in VALUES:
        return VALUES[key]
    if isinstance(default, bool):
        return [not default]
    if isinstance(default, int):
        return [default + 1, 2 * default + 2]
    if isinstance(default, float):
        return [1.5 * default, 0.5 * default] if default != 0.0 else [0.5, 1.0]
    if isinstance(default, tuple):
        return [[1.5 * v for v in default], [0.5 * v for v in default]]
    return []


OVERRIDE_SECTIONS = {
    "controller": ControllerParams,
    "adaptation": XCellAdaptationParams,
    "helicopter": XCellParams,
    "quadrotor": QuadrotorParams,
    "quadrotor_adaptation": QuadrotorAdaptationParams,
    "environment": AirGroundParams,
    "lidar": LidarParams,
    "testbed": TestbedParams,
}


def override_keys() -> list[tuple[str, str, object]]:
    """(section, key, default) of every override key, from the dataclasses and the loader."""
    keys = []
    for section, cls in OVERRIDE_SECTIONS.items():
        for field in dataclasses.fields(cls):
            if field.init:
                keys.append((section, field.name, field.default))
    keys += [("adaptation", key, LoopRates.adaptation_hz) for key in ld.ADAPTATION_LOOP_KEYS]
    return keys


RESERVED = {
    "controller.speed_max_m_s": "path.nu_max",
    "helicopter.aero_enabled": "hover trim",
    "quadrotor.rotors_enabled": "hover trim",
}
"""Override keys that the loader rejects, pointing to where they are set."""


@pytest.fixture(scope="module")
def reference(load) -> Callable[..., np.ndarray]:
    """Each probe's response to BASE (merged with a context fragment), computed once."""
    cache: dict = {}

    def response(probe: Callable[[Scenario], np.ndarray], context: dict | None = None) -> np.ndarray:
        key = (probe, repr(context))
        if key not in cache:
            cache[key] = probe(load(context or {}))
        return cache[key]

    return response


def _same(a: object, b: object) -> bool:
    """Probe responses alike: arrays bit for bit (NaN equal to NaN), tuples item by item."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _differs(a: object, b: object) -> bool:
    return not _same(a, b)


@pytest.mark.parametrize(
    ("section", "key", "default"), [pytest.param(*k, id=f"{k[0]}.{k[1]}") for k in override_keys()]
)
def test_every_override_key_changes_behaviour_or_is_rejected(section, key, default, load, reference):
    name = f"{section}.{key}"
    if name in RESERVED:
        with pytest.raises(ScenarioError) as info:
            load(deep_merged(SECTION_CONTEXT.get(section, {}), {section: {key: default}}))
        assert info.value.key == name and RESERVED[name] in info.value.problem
        return
    probe = PROBE_OF.get(name, PROBES[section])
    context = CONTEXT.get(name, SECTION_CONTEXT.get(section, {}))
    tried = []
    for value in candidates(name, default):
        try:
            scenario = load(deep_merged(context, {section: {key: value}}))
        except ScenarioError as error:
            tried.append(f"{value!r}: rejected ({error.problem})")
            continue
        if _differs(probe(scenario), reference(probe, context)):
            return
        tried.append(f"{value!r}: no change in {probe.__name__}")
    pytest.fail(f"{name} took no effect: " + "; ".join(tried))


# ----------------------------------------------------------------------------- the other sections


def start_probe(scenario: Scenario) -> tuple:
    """The testbed the runner builds: positions and headings of the vehicles, the payload's."""
    tb = build_loop(scenario).testbed
    return tb.position_enu(), tb.yaw_enu(), tb.payload_position_enu()


def formation_probe(scenario: Scenario) -> tuple:
    """Desired offsets and their rates over 40 s, as the controller reads them."""
    times = np.arange(0.0, 40.0, 0.25)
    formation = scenario.formation
    return _flat([formation.offsets_m(t) for t in times]), _flat([formation.rates_m_s(t) for t in times])


def shares_probe(scenario: Scenario) -> tuple:
    """Desired load shares over 40 s, and the changes the metrics skip."""
    times = np.arange(0.0, 40.0, 0.25)
    return _flat([scenario.load_shares.at(t) for t in times]), scenario.transitions_s


def path_probe(scenario: Scenario) -> tuple:
    """The reference path: points and tangents along it, its length and closedness."""
    path = scenario.path
    s = np.linspace(0.0, path.length_m, 50)
    return _flat(path.position(s)), _flat([path.tangent(v) for v in s]), path.length_m, path.closed


def world_probe(scenario: Scenario) -> tuple:
    """Clearances to each obstacle over a grid of points, and the obstacles' names."""
    grid = np.stack(np.meshgrid(*(np.linspace(-30.0, 30.0, 13),) * 2, [2.0, 6.0, 12.0]), axis=-1)
    return scenario.world.clearance_per_obstacle(grid.reshape(-1, 3)), scenario.obstacle_names


def wind_probe(scenario: Scenario) -> tuple:
    """The air velocity over 60 s, and the onsets that mark wind zones."""
    return _flat([scenario.wind.velocity_enu(t) for t in np.arange(0.0, 60.0, 0.25)]), scenario.wind_onsets_s


def run_probe(scenario: Scenario) -> tuple:
    """A short embedded run: the name and sim time in its summary and its messages per topic."""
    with tempfile.TemporaryDirectory() as folder:
        result = run_scenario(scenario, Path(folder, "run"), plot=False, progress_stream=io.StringIO())
    summary = result.summary
    counts = summary["message_counts"]
    return summary["scenario"], summary["sim_time_s"], tuple(sorted(counts.items()))


SQUARE = [[3.0, 0.0], [0.0, 3.0], [-3.0, 0.0], [0.0, -3.0]]
RHO_A, RHO_B = [0.4, 0.2, 0.2, 0.2], [0.1, 0.3, 0.3, 0.3]
CHANGE = {"at": 5.0, "side": 5.0}
SHARE_CHANGE = {"at": 5.0, "ramp": 2.0, "shares": RHO_A}
LINE = {"type": "line", "start": [0.0, 0.0, 10.0], "end": [40.0, 0.0, 10.0]}
CIRCLE = {"type": "circle", "center": [0.0, 0.0, 10.0], "radius": 20.0}
HELIX = {"type": "helix", "center": [0.0, 0.0, 10.0], "radius": 20.0}
HOVER = {"type": "hover", "point": [0.0, 0.0, 10.0]}
BOX = {"center": [20.0, 20.0, 5.0], "size": [2.0, 2.0, 2.0]}
CYLINDER = {"center": [20.0, -20.0], "radius": 1.0, "height": 5.0}
GUST = {"peak": [0.0, 2.0, 0.0], "start": 10.0, "duration": 4.0}
WIND = {"velocity": [1.0, 2.0, 0.0]}


def _paths(reference: dict, **changed) -> tuple:
    return {"path": Replace(reference)}, {"path": Replace({**reference, **changed})}


STRUCTURAL = {
    # key: (fragment of the reference, fragment of the change, probe)
    "name": ({}, {"name": "renamed"}, run_probe),
    "duration": ({}, {"duration": 0.2}, run_probe),
    "vehicles.count": ({}, {"vehicles": {"count": 3}}, start_probe),
    "vehicles.positions": (
        {},
        {"vehicles": {"positions": [[2.5, 2.0, 15.5], [-2, 2, 15.5], [-2, -2, 15.5], [2, -2, 15.5]]}},
        start_probe,
    ),
    "vehicles.height_above_payload": ({}, {"vehicles": {"height_above_payload": 5.0}}, start_probe),
    "vehicles.yaw": ({}, {"vehicles": {"yaw": 30.0}}, start_probe),
    "formation.side": ({}, {"formation": {"side": 5.0}}, formation_probe),
    "formation.orientation": ({}, {"formation": {"orientation": 30.0}}, formation_probe),
    "formation.offsets": ({}, {"formation": {"offsets": SQUARE}}, formation_probe),
    "formation.changes": ({}, {"formation": {"changes": [CHANGE]}}, formation_probe),
    "formation.changes[].at": (
        {"formation": {"changes": [CHANGE]}},
        {"formation": {"changes": [{**CHANGE, "at": 8.0}]}},
        formation_probe,
    ),
    "formation.changes[].ramp": (
        {"formation": {"changes": [CHANGE]}},
        {"formation": {"changes": [{**CHANGE, "ramp": 3.0}]}},
        formation_probe,
    ),
    "formation.changes[].side": (
        {"formation": {"changes": [CHANGE]}},
        {"formation": {"changes": [{**CHANGE, "side": 6.0}]}},
        formation_probe,
    ),
    "formation.changes[].orientation": (
        {"formation": {"changes": [CHANGE]}},
        {"formation": {"changes": [{**CHANGE, "orientation": 30.0}]}},
        formation_probe,
    ),
    "formation.changes[].offsets": (
        {"formation": {"changes": [CHANGE]}},
        {"formation": {"changes": [{"at": 5.0, "offsets": SQUARE}]}},
        formation_probe,
    ),
    "rho": ({}, {"rho": RHO_A}, shares_probe),
    "rho.shares": ({}, {"rho": {"shares": RHO_A}}, shares_probe),
    "rho.changes": ({}, {"rho": {"changes": [SHARE_CHANGE]}}, shares_probe),
    "rho.changes[].at": (
        {"rho": {"changes": [SHARE_CHANGE]}},
        {"rho": {"changes": [{**SHARE_CHANGE, "at": 8.0}]}},
        shares_probe,
    ),
    "rho.changes[].ramp": (
        {"rho": {"changes": [SHARE_CHANGE]}},
        {"rho": {"changes": [{**SHARE_CHANGE, "ramp": 0.0}]}},
        shares_probe,
    ),
    "rho.changes[].shares": (
        {"rho": {"changes": [SHARE_CHANGE]}},
        {"rho": {"changes": [{**SHARE_CHANGE, "shares": RHO_B}]}},
        shares_probe,
    ),
    "payload.mass": ({}, {"payload": {"mass": 3.0}}, cable_probe),
    "payload.edge": ({}, {"payload": {"edge": 0.4}}, cable_probe),
    "payload.drag_coefficient": ({}, {"payload": {"drag_coefficient": 0.5}}, cable_probe),
    "cable.length": ({}, {"cable": {"length": 7.0}}, cable_probe),
    "cable.masses": ({}, {"cable": {"masses": 6}}, cable_probe),
    "cable.link_mass": ({}, {"cable": {"link_mass": 0.005}}, cable_probe),
    "cable.diameter": ({}, {"cable": {"diameter": 0.008}}, cable_probe),
    "cable.drag_coefficient": ({}, {"cable": {"drag_coefficient": 0.5}}, cable_probe),
    "cable.spring_rate": ({}, {"cable": {"spring_rate": 20000.0}}, cable_probe),
    "cable.spring_damping": ({}, {"cable": {"spring_damping": 0.5}}, cable_probe),
    "cable.damping_along_link": ({}, {"cable": {"damping_along_link": False}}, cable_probe),
    "record.states_hz": ({}, {"record": {"states_hz": 25.0}}, run_probe),
    "record.viewer_hz": ({}, {"record": {"viewer_hz": 10.0}}, run_probe),
    "vehicles.type": ({"payload": {"mass": 1.0}}, QUADROTORS, loop_probe),
    "record.scans_hz": ({}, {"record": {"scans_hz": 5.0}}, run_probe),
    "record.markers_hz": ({}, {"record": {"markers_hz": 2.5}}, run_probe),
    "record.scene_hz": ({}, {"record": {"scene_hz": 5.0}}, run_probe),
    "path.type": ({}, {"path": Replace(LINE)}, path_probe),
    "path.nu_max": ({}, {"path": {"nu_max": 1.5}}, controller_probe),
    "path.figure_eight.r": (*_paths({"type": "figure_eight"}, r=40.0), path_probe),
    "path.figure_eight.base_height": (*_paths({"type": "figure_eight"}, base_height=12.0), path_probe),
    "path.line.start": (*_paths(LINE, start=[0.0, 5.0, 10.0]), path_probe),
    "path.line.end": (*_paths(LINE, end=[40.0, 0.0, 12.0]), path_probe),
    "path.circle.center": (*_paths(CIRCLE, center=[0.0, 0.0, 12.0]), path_probe),
    "path.circle.radius": (*_paths(CIRCLE, radius=25.0), path_probe),
    "path.circle.start_angle": (*_paths(CIRCLE, start_angle=30.0), path_probe),
    "path.helix.center": (*_paths(HELIX, center=[0.0, 0.0, 12.0]), path_probe),
    "path.helix.radius": (*_paths(HELIX, radius=25.0), path_probe),
    "path.helix.climb_per_turn": (*_paths(HELIX, climb_per_turn=5.0), path_probe),
    "path.helix.turns": (*_paths(HELIX, turns=2.0), path_probe),
    "path.helix.start_angle": (*_paths(HELIX, start_angle=30.0), path_probe),
    "path.waypoints.points": (
        {},
        {"path": {"points": [[0.0, 0.0, 10.0], *WAYPOINTS[2:]]}},
        path_probe,
    ),
    "path.hover.point": (*_paths(HOVER, point=[0.0, 0.0, 12.0]), path_probe),
    "path.hover.heading": (*_paths(HOVER, heading=30.0), path_probe),
    "obstacles[].box.center": (
        {"obstacles": [{"box": BOX}]},
        {"obstacles": [{"box": {**BOX, "center": [21.0, 20.0, 5.0]}}]},
        world_probe,
    ),
    "obstacles[].box.size": (
        {"obstacles": [{"box": BOX}]},
        {"obstacles": [{"box": {**BOX, "size": [3.0, 2.0, 2.0]}}]},
        world_probe,
    ),
    "obstacles[].box.name": (
        {"obstacles": [{"box": BOX}]},
        {"obstacles": [{"box": {**BOX, "name": "crate"}}]},
        world_probe,
    ),
    "obstacles[].cylinder.center": (
        {"obstacles": [{"cylinder": CYLINDER}]},
        {"obstacles": [{"cylinder": {**CYLINDER, "center": [21.0, -20.0]}}]},
        world_probe,
    ),
    "obstacles[].cylinder.radius": (
        {"obstacles": [{"cylinder": CYLINDER}]},
        {"obstacles": [{"cylinder": {**CYLINDER, "radius": 2.0}}]},
        world_probe,
    ),
    "obstacles[].cylinder.height": (
        {"obstacles": [{"cylinder": CYLINDER}]},
        {"obstacles": [{"cylinder": {**CYLINDER, "height": 9.0}}]},
        world_probe,
    ),
    "obstacles[].cylinder.z_min": (
        {"obstacles": [{"cylinder": CYLINDER}]},
        {"obstacles": [{"cylinder": {**CYLINDER, "z_min": 3.0}}]},
        world_probe,
    ),
    "obstacles[].cylinder.name": (
        {"obstacles": [{"cylinder": CYLINDER}]},
        {"obstacles": [{"cylinder": {**CYLINDER, "name": "mast"}}]},
        world_probe,
    ),
    "wind.velocity": ({}, {"wind": WIND}, wind_probe),
    "wind.toward": (
        {"wind": {"toward": [1.0, 0.0, 0.0], "speed": 3.0}},
        {"wind": {"toward": [0.0, 1.0, 0.0], "speed": 3.0}},
        wind_probe,
    ),
    "wind.speed": (
        {"wind": {"toward": [1.0, 0.0, 0.0], "speed": 3.0}},
        {"wind": {"toward": [1.0, 0.0, 0.0], "speed": 4.0}},
        wind_probe,
    ),
    "wind.start": ({"wind": WIND}, {"wind": {**WIND, "start": 5.0}}, wind_probe),
    "wind.end": ({"wind": WIND}, {"wind": {**WIND, "end": 20.0}}, wind_probe),
    "wind.gusts": ({"wind": WIND}, {"wind": {**WIND, "gusts": [GUST]}}, wind_probe),
    "wind.gusts[].peak": (
        {"wind": {"gusts": [GUST]}},
        {"wind": {"gusts": [{**GUST, "peak": [1.0, 2.0, 0.0]}]}},
        wind_probe,
    ),
    "wind.gusts[].start": (
        {"wind": {"gusts": [GUST]}},
        {"wind": {"gusts": [{**GUST, "start": 12.0}]}},
        wind_probe,
    ),
    "wind.gusts[].duration": (
        {"wind": {"gusts": [GUST]}},
        {"wind": {"gusts": [{**GUST, "duration": 6.0}]}},
        wind_probe,
    ),
}


def structural_keys() -> list[str]:
    """Every key of the sections that are not parameter sets, from the loader's key lists."""
    keys = ["name", "duration"]
    keys += [f"vehicles.{k}" for k in ld.VEHICLES_KEYS]
    keys += [f"formation.{k}" for k in ld.FORMATION_KEYS]
    keys += [f"formation.changes[].{k}" for k in ld.FORMATION_CHANGE_KEYS]
    keys += ["rho", *(f"rho.{k}" for k in ld.RHO_KEYS), *(f"rho.changes[].{k}" for k in ld.RHO_CHANGE_KEYS)]
    keys += [f"payload.{k}" for k in ld.PAYLOAD_FIELDS] + [f"cable.{k}" for k in ld.CABLE_FIELDS]
    keys += [f"record.{k}" for k in ld.RECORD_FIELDS]
    keys += ["path.type", "path.nu_max", *(f"path.{t}.{k}" for t, ks in ld.PATH_KEYS.items() for k in ks)]
    keys += [f"obstacles[].box.{k}" for k in ld.BOX_KEYS]
    keys += [f"obstacles[].cylinder.{k}" for k in ld.CYLINDER_KEYS]
    keys += [f"wind.{k}" for k in ld.WIND_KEYS] + [f"wind.gusts[].{k}" for k in ld.GUST_KEYS]
    return keys


def test_every_key_the_loader_knows_has_a_case():
    keys = structural_keys()
    assert sorted(keys) == sorted(STRUCTURAL)
    # Every top-level key is a key above, a parameter set enumerated from its dataclass, or rejected.
    sections = {key.split(".")[0].split("[")[0] for key in keys}
    assert set(ld.TOP_LEVEL_KEYS) == sections | set(OVERRIDE_SECTIONS)
    assert not set(ld.REJECTED_KEYS) & set(ld.TOP_LEVEL_KEYS)


@pytest.mark.parametrize("key", list(STRUCTURAL))
def test_every_other_key_changes_behaviour(key, load):
    reference_fragment, changed_fragment, probe = STRUCTURAL[key]
    assert _differs(probe(load(changed_fragment)), probe(load(reference_fragment))), key


@pytest.mark.parametrize("key", list(ld.REJECTED_KEYS))
def test_keys_that_would_do_nothing_are_rejected_naming_the_key(key, load):
    with pytest.raises(ScenarioError) as info:
        load({key: 1})
    assert info.value.key == key and "no effect" in info.value.problem
    assert str(info.value).count("\n") == 0


# ----------------------------------------------------------------------------- rates in the runs

RATE_SCENARIO = {
    "duration": 0.3,
    "vehicles": {"count": 2},
    "formation": {"side": 4.0},
    "cable": {"masses": 5},
    "path": {"type": "hover", "point": [0.0, 0.0, 10.0]},
    "controller": {"rate_hz": 30},
    "adaptation": {"rate_hz": 250},
}


def _stamps_s(run_dir: Path, topic: str) -> np.ndarray:
    """Header stamps [s] of ``topic`` in the run's MCAP bag, read with the mcap library."""
    (mcap_file,) = (run_dir / "bag").glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        stamps = [
            decoded.header.stamp.sec + 1e-9 * decoded.header.stamp.nanosec
            for _, channel, _, decoded in reader.iter_decoded_messages(topics=[topic])
        ]
    return np.array(stamps)


def _schedule_s(duration_s: float, controller_hz: float, adaptation_hz: float) -> np.ndarray:
    """The controller's ticks: the first adaptation period at or after each k / controller_hz."""
    period_s = 1.0 / adaptation_hz
    ticks = [
        math.ceil((k / controller_hz - 1e-9) / period_s) for k in range(math.ceil(duration_s * controller_hz))
    ]
    return np.array([t for t in ticks if t * period_s < duration_s - 1e-9]) * period_s


@pytest.fixture(scope="module")
def rate_file(tmp_path_factory) -> Path:
    file = tmp_path_factory.mktemp("rates") / "rates.yaml"
    file.write_text(yaml.safe_dump(RATE_SCENARIO))
    return file


@pytest.fixture(scope="module")
def embedded_rate_run(rate_file, tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("embedded") / "run"
    run_scenario(load_scenario(rate_file), run_dir, plot=False, progress_stream=io.StringIO())
    return run_dir


def test_controller_rate_hz_30_runs_the_embedded_controller_at_30_hz(embedded_rate_run):
    status = _stamps_s(embedded_rate_run, "/controller/status")
    # 0.3 s at 30 Hz: 9 updates, each at the first 4 ms period (250 Hz) at or after k / 30 s.
    assert len(status) == 9
    np.testing.assert_allclose(status, _schedule_s(0.3, 30.0, 250.0), atol=1e-9)
    np.testing.assert_allclose(_stamps_s(embedded_rate_run, "/uav1/cmd_vel"), status, atol=1e-9)
    summary = json.loads((embedded_rate_run / "summary.json").read_text())
    assert summary["rates_hz"]["controller"] == 30.0 and summary["rates_hz"]["adaptation"] == 250.0
    # The servo commands recorded with the states are those of the 4 ms adaptation periods.
    servo = _stamps_s(embedded_rate_run, "/uav1/servo_cmd")
    assert np.allclose(np.round(servo / 0.004) * 0.004, servo, atol=1e-9)


def test_the_node_graph_runs_at_the_scenarios_rates_in_lockstep(rate_file, embedded_rate_run, tmp_path):
    pytest.importorskip("rclpy")
    pytest.importorskip("nsb_transport_msgs.msg")
    from nsb_ros import launch

    run_dir = tmp_path / "graph"
    run_dir.mkdir()
    domain = 190 + os.getpid() % 30
    graph = launch.start_graph(rate_file, run_dir, domain_id=domain, compose_adaptation=True, duration_s=0.3)
    try:
        assert launch.supervise(graph, drain_s=0.5) == 0
    finally:
        codes = graph.stop()
    assert all(code == 0 for code in codes.values()), codes
    status = _stamps_s(run_dir, "/controller/status")
    assert len(status) == 9
    np.testing.assert_allclose(status, _stamps_s(embedded_rate_run, "/controller/status"), atol=1e-9)
    # The simulator and adaptation nodes step 4 ms periods: 75 answers in 0.3 s, and 76 states
    # (the engine also records the state the run ends in).
    for topic, count in (("/uav1/state_compact", 76), ("/uav2/servo_cmd", 75)):
        stamps = _stamps_s(run_dir, topic)
        assert len(stamps) == count
        np.testing.assert_allclose(np.diff(stamps), 0.004, atol=1e-9)
