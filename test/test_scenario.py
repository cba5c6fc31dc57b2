"""Scenario files: paper.yaml against Section VII, library defaults, time-varying objectives and
one ScenarioError naming the key for every kind of bad file."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from nsb_transport.cables.cable_params import AirGroundParams, CableParams, CableSystemParams, PayloadParams
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.control.objectives import traversal_time_s
from nsb_transport.scenario import RecordRates, ScenarioError, load_scenario
from nsb_transport.scenario.schema import (
    END_OF_PATH_MARGIN_S,
    END_OF_PATH_TIME_FACTOR,
    TimedChange,
    TimedValue,
)
from nsb_transport.sensors.lidar import LidarParams
from nsb_transport.sim.closed_loop import LoopRates
from nsb_transport.sim.testbed import TestbedParams
from nsb_transport.vehicles.xcell60.adaptation import XCellAdaptationParams
from nsb_transport.vehicles.xcell60.kind import THRUST_USABLE_FRACTION, main_rotor_thrust_max_n
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.wind.wind import NoWind

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
PAPER = SCENARIOS / "paper.yaml"


@pytest.fixture(scope="module")
def paper():
    return load_scenario(PAPER)


@pytest.fixture(scope="module")
def paper_dict():
    return yaml.safe_load(PAPER.read_text())


def write(tmp_path: Path, data: dict, name: str = "case.yaml") -> Path:
    file = tmp_path / name
    file.write_text(yaml.safe_dump(data, sort_keys=False))
    return file


def error_of(tmp_path: Path, data: dict) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, data))
    error = info.value
    assert isinstance(error, ValueError)
    assert "\n" not in str(error)
    assert str(error).startswith("case.yaml: ")
    return error


# ----------------------------------------------------------------------------- paper.yaml


def test_paper_matches_section_vii(paper):
    assert paper.n_vehicles == 4
    c = paper.cables
    assert c.cable.length_m == 6.0 and c.cable.n_masses == 39
    assert c.payload.mass_kg == 4.5
    assert paper.nu_max_m_s == 2.5
    # xi* = [r cos t, r sin 2t, r t / (2 pi) + 8], r = 60, at the path's own parameter.
    s = np.linspace(0.0, paper.path.length_m, 37)
    t = paper.path.parameter(s)
    r = 60.0
    expected = np.column_stack((r * np.cos(t), r * np.sin(2 * t), r * t / (2 * math.pi) + 8.0))
    np.testing.assert_allclose(paper.path.position(s), expected, atol=1e-6)
    assert t[0] == pytest.approx(0.0) and t[-1] == pytest.approx(2 * math.pi)
    # rho_i = 1/4 throughout, a 4 m square (four 4 m sides, two 4 sqrt 2 diagonals).
    for time_s in (0.0, 100.0, 300.0):
        np.testing.assert_allclose(paper.load_shares.at(time_s), 0.25)
    offsets = paper.formation.offsets_m(0.0)
    distances = np.sort(np.linalg.norm(offsets[:, None] - offsets[None, :], axis=2)[np.triu_indices(4, 1)])
    np.testing.assert_allclose(distances, [4, 4, 4, 4, 4 * math.sqrt(2), 4 * math.sqrt(2)])
    # Wind: none before 150 s, then 8.5 m/s toward -x and -y.
    np.testing.assert_array_equal(paper.wind.velocity_enu(149.99), 0.0)
    for time_s in (150.0, 250.0):
        wind = paper.wind.velocity_enu(time_s)
        assert np.linalg.norm(wind) == pytest.approx(8.5)
        np.testing.assert_allclose(wind / 8.5, [-math.sqrt(0.5), -math.sqrt(0.5), 0.0], atol=1e-12)
    assert paper.wind_onsets_s == (150.0,)
    # Run to the end of the path.
    assert paper.ends_at_path_end
    # At nu*_max, slowed over the last 12 m (paper.yaml's linear stop) to 0.5 m from the end.
    flying_s = traversal_time_s(paper.path, 2.5, 0.0, 12.0, False)
    assert flying_s > paper.path.length_m / 2.5
    expected_bound = flying_s * END_OF_PATH_TIME_FACTOR + END_OF_PATH_MARGIN_S
    assert paper.duration_s == pytest.approx(expected_bound)
    assert paper.duration_s > paper.path.length_m / 2.5


def test_paper_start_hangs_the_payload_at_the_path_start(paper):
    np.testing.assert_allclose(paper.payload_start_enu, [60.0, 0.0, 8.0], atol=1e-9)
    joints = paper.vehicle_pos_enu - [0.0, 0.0, paper.heli.joint_offset_m]
    # Taut cables: every joint exactly one cable length from the payload, square centred over it.
    np.testing.assert_allclose(np.linalg.norm(joints - paper.payload_start_enu, axis=1), 6.0)
    np.testing.assert_allclose(paper.vehicle_pos_enu[:, :2].mean(axis=0), [60.0, 0.0], atol=1e-12)
    height = paper.vehicle_pos_enu[:, 2] - 8.0
    np.testing.assert_allclose(height, math.sqrt(36.0 - 8.0) + 0.2)
    # Headings along the path tangent at s = 0 (dxi/dt = [0, 2r, r / 2pi]: due north).
    tangent = paper.path.tangent(0.0)
    np.testing.assert_allclose(paper.vehicle_yaw_enu_rad, math.atan2(tangent[1], tangent[0]))
    np.testing.assert_allclose(paper.vehicle_yaw_enu_rad, math.pi / 2, atol=1e-6)
    assert not paper.world.inside_obstacle(np.vstack((paper.vehicle_pos_enu, paper.payload_start_enu))).any()


def test_paper_obstacles_sit_on_the_path_ahead_of_the_wind(paper):
    assert len(paper.world.obstacles) == 2
    s = np.linspace(0.0, paper.path.length_m, 20001)
    points = paper.path.position(s)
    clearance = paper.world.clearance_per_obstacle(points)
    arc_150_s = 150.0 * paper.nu_max_m_s
    closest = []
    for k in range(2):
        i = int(np.argmin(clearance[:, k]))
        assert clearance[i, k] < 2.0  # the path runs into or within 2 m of each surface
        assert 50.0 < s[i] < arc_150_s  # not near the start, passed before the wind
        # Only one stretch of the path comes near each obstacle (not the other loop).
        near = s[clearance[:, k] < 10.0]
        assert near.max() - near.min() < 40.0
        closest.append((s[i], points[i]))
    assert closest[0][0] < closest[1][0]
    wall, tower = paper.world.obstacles
    top = wall.center_m[2] + 0.5 * wall.size_m[2]
    # First: passed by climbing, its top a few metres above the path where it crosses.
    crossing = points[clearance[:, 0] <= 0.0]
    assert crossing.size and 1.0 < top - crossing[:, 2].max() < 3.0
    # Second: far too tall to climb, and the square's half-width (2 m) would hit it.
    assert tower.z_min_m + tower.height_m > closest[1][1][2] + 15.0
    assert 0.0 < clearance[:, 1].min() < 2.0


def test_paper_raw_is_the_file_and_serialisable(paper, paper_dict):
    assert paper.raw == paper_dict
    assert json.loads(json.dumps(paper.raw)) == paper_dict
    assert paper.record == RecordRates(states_hz=50.0, scans_hz=10.0, markers_hz=5.0)


@pytest.mark.parametrize("file", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.name)
def test_example_scenarios_load(file):
    scenario = load_scenario(file)
    n = scenario.n_vehicles
    assert scenario.vehicle_pos_enu.shape == (n, 3) and scenario.vehicle_yaw_enu_rad.shape == (n,)
    assert scenario.duration_s > 0.0
    for time_s in np.linspace(0.0, scenario.duration_s, 50):
        rho = scenario.load_shares.at(time_s)
        assert rho.sum() == pytest.approx(1.0) and np.all(rho > 0)
        offsets = scenario.formation.offsets_m(time_s)
        gaps = np.linalg.norm(offsets[:, None] - offsets[None, :], axis=2)[np.triu_indices(n, 1)]
        assert gaps.min() >= scenario.controller.distance_min_m
        assert np.linalg.norm(offsets, axis=1).max() < scenario.cables.cable.length_m


# ----------------------------------------------------------------------------- defaults, overrides


MINIMAL = {"vehicles": {"count": 4}, "path": {"type": "figure_eight"}}


def test_defaults_are_the_library_defaults(tmp_path):
    scenario = load_scenario(write(tmp_path, MINIMAL, "minimal.yaml"))
    assert scenario.name == "minimal"
    assert scenario.rates == LoopRates(adaptation_hz=500.0, controller_hz=60.0)
    assert scenario.heli == XCellParams()
    assert scenario.cables == CableSystemParams(CableParams(), PayloadParams(), AirGroundParams())
    assert scenario.lidar == LidarParams()
    assert scenario.controller == ControllerParams()
    assert scenario.adaptation == XCellAdaptationParams()
    assert scenario.testbed == TestbedParams()
    assert scenario.record == RecordRates()
    assert isinstance(scenario.wind, NoWind) and scenario.wind_onsets_s == ()
    assert scenario.world.obstacles == () and scenario.world.ground_height_m == 0.0
    np.testing.assert_allclose(scenario.load_shares.at(10.0), 0.25)
    assert scenario.ends_at_path_end and scenario.transitions_s == ()
    # Default formation: 4 m square with its edges along x and y.
    np.testing.assert_allclose(np.abs(scenario.formation.offsets_m(0.0)), 2.0)


def test_overrides_reach_the_parameter_sets(tmp_path):
    data = copy.deepcopy(MINIMAL)
    data["controller"] = {"distance_min_m": 3.0, "path_gain_m_s": [1.0, 1.0, 1.5], "force_filter_window": 12}
    data["adaptation"] = {"speed_kp_per_s": 1.2}
    data["lidar"] = {"vertical_fov_deg": [-45, 30], "rate_hz": 20}
    data["testbed"] = {"cable_substeps": 6}
    data["environment"] = {"air_density_kg_m3": 1.225, "ground_height_m": -1.0}
    data["helicopter"] = {"mass_kg": 9.0}
    data["path"]["nu_max"] = 2.0
    data["record"] = {"scans_hz": 20}
    data["duration"] = 60
    scenario = load_scenario(write(tmp_path, data))
    assert scenario.controller == ControllerParams(
        distance_min_m=3.0, path_gain_m_s=(1.0, 1.0, 1.5), force_filter_window=12, speed_max_m_s=2.0
    )
    assert scenario.adaptation == XCellAdaptationParams(speed_kp_per_s=1.2)
    assert scenario.lidar == LidarParams(vertical_fov_deg=(-45.0, 30.0), rate_hz=20.0)
    assert scenario.testbed == TestbedParams(cable_substeps=6)
    # The environment's air reaches the helicopter model too; the ground reaches the world.
    assert scenario.heli == XCellParams(mass_kg=9.0, air_density_kg_m3=1.225)
    assert scenario.world.ground_height_m == -1.0
    assert scenario.duration_s == 60.0 and not scenario.ends_at_path_end
    assert scenario.record == RecordRates(scans_hz=20.0)


def test_exponent_numbers_are_numbers(tmp_path):
    file = tmp_path / "exp.yaml"
    file.write_text("vehicles: {count: 4}\npath: {type: figure_eight}\ncable: {spring_rate: 2e4}\n")
    assert load_scenario(file).cables.cable.spring_rate_n_m == 20000.0


def test_explicit_positions_hang_the_payload_under_the_centroid(tmp_path):
    data = copy.deepcopy(MINIMAL)
    data["vehicles"] = {"count": 3, "positions": [[0, 0, 20], [4, 0, 21], [2, 3.5, 20]], "yaw": [0, 90, 180]}
    data["formation"] = {"side": 4.0}
    scenario = load_scenario(write(tmp_path, data))
    joints = scenario.vehicle_pos_enu - [0, 0, scenario.heli.joint_offset_m]
    distance = np.linalg.norm(joints - scenario.payload_start_enu, axis=1)
    # Within one cable length of every joint, and the limiting cable taut.
    assert np.all(distance <= 6.0 + 1e-9) and distance.max() == pytest.approx(6.0)
    np.testing.assert_allclose(scenario.payload_start_enu[:2], [2.0, 3.5 / 3])
    np.testing.assert_allclose(scenario.vehicle_yaw_enu_rad, np.radians([0, 90, 180]))


# ----------------------------------------------------------------------------- time-varying objectives


def test_load_share_change_of_the_hover_scenario():
    scenario = load_scenario(SCENARIOS / "hover_unequal_load.yaml")
    np.testing.assert_allclose(scenario.load_shares.at(29.9), 0.25)
    np.testing.assert_allclose(scenario.load_shares.at(35.0), [0.4, 0.2, 0.2, 0.2])
    during = np.array([scenario.load_shares.at(t) for t in np.linspace(30.0, 35.0, 21)])
    assert np.all(np.diff(during[:, 0]) > 0) and np.all(np.diff(during[:, 1]) < 0)
    assert scenario.transitions_s == ((30.0, 35.0),)
    # The payload is held at the hover point, below the square.
    np.testing.assert_allclose(scenario.path.position(0.0), [0.0, 0.0, 10.0])
    np.testing.assert_allclose(scenario.payload_start_enu, [0.0, 0.0, 10.0])


def test_timed_value_rate_is_the_derivative():
    a, b, c = (
        np.array([[1.0, 0.0], [-1.0, 0.0]]),
        np.array([[0.0, 2.0], [0.0, -2.0]]),
        np.array([[3.0, 0], [-3, 0]]),
    )
    timed = TimedValue(a, (TimedChange(10.0, 4.0, b), TimedChange(14.0, 2.0, c)))
    h = 1e-6
    for t in (5.0, 10.5, 12.0, 13.9, 14.5, 15.99, 20.0):
        numeric = (timed(t + h) - timed(t - h)) / (2 * h)
        np.testing.assert_allclose(timed.rate(t), numeric, atol=1e-6)
        np.testing.assert_allclose(timed(t).mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_array_equal(timed(9.0), a)
    np.testing.assert_array_equal(timed(14.0), b)
    np.testing.assert_array_equal(timed(16.0), c)
    np.testing.assert_array_equal(TimedValue(a, (TimedChange(1.0, 0.0, b),))(1.0), b)  # a step


def test_formation_change_blends_with_exact_rates():
    scenario = load_scenario(SCENARIOS / "line_with_wind.yaml")
    formation = scenario.formation
    side = lambda t: np.linalg.norm(formation.offsets_m(t)[0] - formation.offsets_m(t)[1])  # noqa: E731
    assert side(29.0) == pytest.approx(4.0) and side(40.0) == pytest.approx(5.0)
    assert 4.0 < side(35.0) < 5.0
    h = 1e-5
    numeric = (formation.offsets_m(33.0 + h) - formation.offsets_m(33.0 - h)) / (2 * h)
    np.testing.assert_allclose(formation.rates_m_s(33.0), numeric, atol=1e-6)
    assert scenario.transitions_s == ((30.0, 40.0),)
    # The mean wind plus the gust at its peak.
    np.testing.assert_allclose(scenario.wind.velocity_enu(37.0), [0.0, -8.0, 0.0])
    np.testing.assert_array_equal(scenario.wind.velocity_enu(50.0), 0.0)


# ----------------------------------------------------------------------------- validation


def mutate(paper_dict: dict, edit) -> dict:
    data = copy.deepcopy(paper_dict)
    edit(data)
    return data


def set_in(data: dict, keys: tuple, value) -> None:
    target = data
    for key in keys[:-1]:
        target = target[key]
    target[keys[-1]] = value


CASES = {
    # unknown keys (with the closest known key suggested)
    "unknown top key": (lambda d: d.update(formaton={}), "formaton", "formation"),
    "unknown nested key": (lambda d: set_in(d, ("formation", "sid"), 4), "formation.sid", "side"),
    "unknown override field": (lambda d: d.update(adaptation={"speed_kp": 1.0}), "adaptation.speed_kp", None),
    "unknown path type": (lambda d: set_in(d, ("path", "type"), "figure8"), "path.type", "figure_eight"),
    # wrong types
    "string for number": (lambda d: set_in(d, ("path", "r"), "abc"), "path.r", None),
    "float for count": (lambda d: set_in(d, ("vehicles", "count"), 4.5), "vehicles.count", None),
    "bool for number": (lambda d: set_in(d, ("payload", "mass"), True), "payload.mass", None),
    "float for integer field": (
        lambda d: d.update(testbed={"cable_substeps": 2.5}),
        "testbed.cable_substeps",
        None,
    ),
    "number for bool field": (lambda d: d.update(lidar={"include_ground": 1}), "lidar.include_ground", None),
    "short vector": (
        lambda d: set_in(d, ("obstacles", 0, "box", "center"), [1, 2]),
        "obstacles[0].box.center",
        None,
    ),
    "section not a mapping": (lambda d: d.update(wind=8.5), "wind", None),
    # missing required keys
    "missing vehicles": (lambda d: d.pop("vehicles"), "vehicles", None),
    "missing path type": (lambda d: d["path"].pop("type"), "path.type", None),
    "missing box size": (lambda d: d["obstacles"][0]["box"].pop("size"), "obstacles[0].box.size", None),
    "missing change time": (
        lambda d: d.update(rho={"changes": [{"shares": "even"}]}),
        "rho.changes[0].at",
        None,
    ),
    # load shares
    "share not positive": (lambda d: d.update(rho=[0.6, 0.6, 0.2, -0.4]), "rho", None),
    "shares not summing to 1": (lambda d: d.update(rho=[0.3, 0.3, 0.3, 0.3]), "rho", None),
    "share count": (lambda d: d.update(rho=[0.5, 0.5]), "rho", None),
    "changed shares invalid": (
        lambda d: d.update(rho={"changes": [{"at": 10, "shares": [0.5, 0.5, 0.5, -0.5]}]}),
        "rho.changes[0].shares",
        None,
    ),
    "changes out of order": (
        lambda d: d.update(
            rho={"changes": [{"at": 10, "ramp": 5, "shares": "even"}, {"at": 12, "shares": "even"}]}
        ),
        "rho.changes[1].at",
        None,
    ),
    # formation
    "offset count": (
        lambda d: d.update(formation={"offsets": [[1, 0], [-1, 0], [0, 0]]}),
        "formation.offsets",
        None,
    ),
    "offsets off-centre": (
        lambda d: d.update(formation={"offsets": [[3, 3], [-2, 3], [-2, -2], [3, -2]]}),
        "formation.offsets",
        None,
    ),
    "closer than d_min": (lambda d: set_in(d, ("formation", "side"), 2.0), "formation", None),
    "d_min raised": (lambda d: d.update(controller={"distance_min_m": 4.5}), "formation", None),
    "blend through the centre": (
        lambda d: set_in(d, ("formation", "changes"), [{"at": 20, "orientation": 225}]),
        "formation.changes[0]",
        None,
    ),
    # cables and start
    "cable too short": (lambda d: set_in(d, ("cable", "length"), 2.5), "cable.length", None),
    "start too high": (
        lambda d: set_in(d, ("vehicles", "height_above_payload"), 6.0),
        "vehicles.height_above_payload",
        None,
    ),
    "position count": (
        lambda d: set_in(d, ("vehicles", "positions"), [[0, 0, 10]] * 3),
        "vehicles.positions",
        None,
    ),
    "payload on the ground": (lambda d: set_in(d, ("path", "base_height"), 0.1), "path", None),
    # obstacles at the start: around a vehicle, the payload, and only the middle of a cable
    "obstacle on a vehicle": (
        lambda d: d["obstacles"].append({"box": {"center": [62, 2, 13.5], "size": [1, 1, 1]}}),
        "obstacles[2].box",
        None,
    ),
    "obstacle on the payload": (
        lambda d: d["obstacles"].append({"cylinder": {"center": [60, 0], "radius": 0.5, "height": 9}}),
        "obstacles[2].cylinder",
        None,
    ),
    "obstacle on a cable": (
        lambda d: d["obstacles"].append({"box": {"center": [61, 1, 10.65], "size": [0.3, 0.3, 0.3]}}),
        "obstacles[2].box",
        None,
    ),
    # negative masses and sizes
    "negative payload mass": (lambda d: set_in(d, ("payload", "mass"), -4.5), "payload.mass", None),
    "negative link mass": (lambda d: set_in(d, ("cable", "link_mass"), -0.1), "cable.link_mass", None),
    "no cable masses": (lambda d: set_in(d, ("cable", "masses"), 0), "cable.masses", None),
    "negative box size": (
        lambda d: set_in(d, ("obstacles", 0, "box", "size"), [24, -4, 21]),
        "obstacles[0].box.size",
        None,
    ),
    "zero radius": (
        lambda d: set_in(d, ("obstacles", 1, "cylinder", "radius"), 0),
        "obstacles[1].cylinder.radius",
        None,
    ),
    "negative override": (lambda d: d.update(lidar={"rate_hz": -10.0}), "lidar.rate_hz", None),
    # times and speeds
    "wind ends before it starts": (lambda d: set_in(d, ("wind", "end"), 100.0), "wind.end", None),
    "zero duration": (lambda d: d.update(duration=0), "duration", None),
    "negative duration": (lambda d: d.update(duration=-5.0), "duration", None),
    "duration word": (lambda d: d.update(duration="forever"), "duration", None),
    "end of a closed path": (
        lambda d: d.update(path={"type": "circle", "center": [60, 40, 8], "radius": 40}),
        "duration",
        None,
    ),
    "zero nu_max": (lambda d: set_in(d, ("path", "nu_max"), 0.0), "path.nu_max", None),
    "negative nu_max": (lambda d: set_in(d, ("path", "nu_max"), -2.5), "path.nu_max", None),
    "speed set in the controller": (
        lambda d: d.update(controller={"speed_max_m_s": 3.0}),
        "controller.speed_max_m_s",
        "nu_max",
    ),
    "scans faster than the lidar": (lambda d: set_in(d, ("record", "scans_hz"), 50), "record.scans_hz", None),
    "zero record rate": (lambda d: set_in(d, ("record", "markers_hz"), 0), "record.markers_hz", None),
    # loop rates
    "zero controller rate": (lambda d: d.update(controller={"rate_hz": 0}), "controller.rate_hz", None),
    "negative adaptation rate": (
        lambda d: d.update(adaptation={"rate_hz": -500}),
        "adaptation.rate_hz",
        None,
    ),
    "adaptation rate not dividing the physics rate": (
        lambda d: d.update(adaptation={"rate_hz": 300}),
        "adaptation.rate_hz",
        "divide the physics rate 1000 Hz",
    ),
    "adaptation faster than the physics": (
        lambda d: d.update(adaptation={"rate_hz": 2000}),
        "adaptation.rate_hz",
        "divide the physics rate",
    ),
    "physics step not a whole number of adaptation periods": (
        lambda d: d.update(testbed={"physics_step_s": 0.0015}),
        "adaptation.rate_hz",
        "1 / testbed.physics_step_s",
    ),
    "controller faster than the adaptation": (
        lambda d: d.update(controller={"rate_hz": 600}),
        "controller.rate_hz",
        "adaptation.rate_hz (500 Hz)",
    ),
    "controller faster than a slower adaptation": (
        lambda d: d.update(adaptation={"rate_hz": 50}),
        "controller.rate_hz",
        "adaptation.rate_hz (50 Hz)",
    ),
    "states faster than the adaptation": (
        lambda d: set_in(d, ("record", "states_hz"), 1000),
        "record.states_hz",
        "adaptation.rate_hz",
    ),
    "markers faster than the adaptation": (
        lambda d: set_in(d, ("record", "markers_hz"), 600),
        "record.markers_hz",
        "adaptation.rate_hz",
    ),
    "scene more often than the markers": (
        lambda d: set_in(d, ("record", "scene_hz"), 10),
        "record.scene_hz",
        "record.markers_hz",
    ),
    "lidar faster than the adaptation": (
        lambda d: d.update(lidar={"rate_hz": 1000}),
        "lidar.rate_hz",
        "adaptation.rate_hz",
    ),
    # thrust
    "payload beyond the fleet's thrust": (
        lambda d: set_in(d, ("payload", "mass"), 40.0),
        "payload.mass",
        "beyond the fleet's thrust",
    ),
    "shares beyond the most loaded vehicle's thrust": (
        lambda d: (set_in(d, ("payload", "mass"), 10.0), d.update(rho=[0.85, 0.05, 0.05, 0.05])),
        "payload.mass",
        "vehicle 1 carries up to 0.85",
    ),
    "a later share change beyond the thrust": (
        lambda d: (
            set_in(d, ("payload", "mass"), 10.0),
            d.update(rho={"changes": [{"at": 10, "shares": [0.05, 0.05, 0.85, 0.05]}]}),
        ),
        "payload.mass",
        "vehicle 3 carries",
    ),
    "a key that does nothing": (lambda d: d.update(seed=3), "seed", "has no effect"),
}


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_bad_value_names_its_key(tmp_path, paper_dict, case):
    edit, key, hint = CASES[case]
    error = error_of(tmp_path, mutate(paper_dict, edit))
    assert error.key == key
    assert f": {key}: " in str(error)
    if hint is not None:
        assert hint in error.problem


def test_the_unedited_paper_dict_is_valid(tmp_path, paper_dict):
    # The cases above fail because of their edit, not because the dumped file is bad.
    assert load_scenario(write(tmp_path, paper_dict)).n_vehicles == 4


def test_yaml_syntax_error_gives_the_line(tmp_path):
    file = tmp_path / "broken.yaml"
    file.write_text("vehicles:\n  count: 4\npath:\n  type: figure_eight\n   r: 60\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(file)
    assert info.value.line == 5 and info.value.key == ""
    assert str(info.value).startswith("broken.yaml: line 5")


def test_duplicate_key_gives_the_line(tmp_path):
    file = tmp_path / "twice.yaml"
    file.write_text("vehicles: {count: 4}\npath: {type: figure_eight}\nname: a\nname: b\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(file)
    assert info.value.line == 4


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "nowhere.yaml")
    assert info.value.source == "nowhere.yaml" and info.value.key == ""
    (tmp_path / "empty.yaml").write_text("# nothing\n")
    with pytest.raises(ScenarioError):
        load_scenario(tmp_path / "empty.yaml")


# ----------------------------------------------------------------------------- rates and thrust


def test_rates_are_scenario_data(tmp_path):
    data = copy.deepcopy(MINIMAL)
    data["controller"] = {"rate_hz": 30}
    data["adaptation"] = {"rate_hz": 250}
    data["testbed"] = {"physics_step_s": 0.002}
    scenario = load_scenario(write(tmp_path, data))
    assert scenario.rates == LoopRates(adaptation_hz=250.0, controller_hz=30.0)
    assert scenario.rates.physics_steps_per_adaptation(scenario.testbed.physics_step_s) == 2
    # rate_hz is the loop's, not a field of the adaptation stage's parameters.
    assert scenario.adaptation == XCellAdaptationParams()


def test_thrust_limit_is_the_models_ct_clip_and_bounds_the_payload(tmp_path):
    heli = XCellParams()
    weight_n = heli.mass_kg * heli.gravity_m_s2
    # [H] Eq. 15.7 with Table 15.1 at the paper's air: 2.5 m g (xcell60-model.md 1.2, 4.8).
    assert main_rotor_thrust_max_n(heli) == pytest.approx(200.09, abs=0.01)
    assert main_rotor_thrust_max_n(heli) / weight_n == pytest.approx(2.49, abs=0.01)
    # Four vehicles at even shares: the heaviest payload the loader takes, found from the limit.
    cables_kg = 4 * CableParams().mass_kg
    limit_kg = (THRUST_USABLE_FRACTION * main_rotor_thrust_max_n(heli) - weight_n) / (
        0.25 * AirGroundParams().gravity_m_s2
    ) - cables_kg
    data = copy.deepcopy(MINIMAL)
    data["payload"] = {"mass": limit_kg - 0.01}
    assert load_scenario(write(tmp_path, data)).cables.payload.mass_kg == pytest.approx(limit_kg - 0.01)
    data["payload"] = {"mass": limit_kg + 0.01}
    with pytest.raises(ScenarioError, match=r"payload\.mass: .* beyond the fleet's thrust"):
        load_scenario(write(tmp_path, data))
    # More vehicles carry it.
    data["vehicles"] = {"count": 6}
    assert load_scenario(write(tmp_path, data)).n_vehicles == 6
