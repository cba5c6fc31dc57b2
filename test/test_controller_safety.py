"""Issue 9's controller defects, each as a behaviour: task 1 repels, fades in continuously, stays
bounded near singular configurations, v_c is saturated, and the scheduled load-distribution law
(7) holds unequal shares without a limit cycle for 2, 3, 5 and 8 vehicles."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from nsb_transport.cables.cable_params import CableParams, CableSystemParams, PayloadParams
from nsb_transport.cables.load_stiffness import load_stiffness
from nsb_transport.composition import build_loop
from nsb_transport.control import ControllerParams, Formation, LoadShares, NsbController
from nsb_transport.paths import LinePath, figure_eight_path
from nsb_transport.scenario import load_scenario
from nsb_transport.sensors.lidar import LidarParams
from nsb_transport.sim.testbed import Testbed
from nsb_transport.world.obstacles import Cylinder, World

PARAMS = ControllerParams()
HANG_M = np.array([0.0, 0.0, 6.0])
DT_S = 1.0 / 60.0
SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _line() -> LinePath:
    return LinePath(np.array([0.0, 0.0, 10.0]), np.array([400.0, 0.0, 10.0]))


def _state(offsets_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = len(offsets_xy)
    pos = np.column_stack((offsets_xy, np.full(n, 16.0)))
    return pos, pos.mean(axis=0) - HANG_M


def _command(controller: NsbController, offsets_xy: np.ndarray) -> np.ndarray:
    n = len(offsets_xy)
    pos, payload = _state(offsets_xy)
    v_c, _ = controller.update(
        0.0, pos, np.zeros((n, 3)), np.zeros(n), payload, np.zeros(3), np.full(n, 12.0), None
    )
    return v_c


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 7, 8])
def test_a_pair_inside_d_min_separates_within_2_s_while_the_path_goes_on(n):
    """Kinematic vehicles (q' = v_c), whole controller; the printed (15) pulled such a pair
    together (2.3 m -> 0.025 m in 4 s)."""
    formation = Formation.regular_polygon(n, 4.0)
    controller = NsbController(PARAMS, n, _line(), formation, LoadShares.even(n))
    offsets = formation.offsets_m(0.0).copy()
    towards = offsets[1] - offsets[0]
    offsets[1] = offsets[0] + towards / np.linalg.norm(towards) * (PARAMS.distance_min_m - 0.5)
    pos, _ = _state(offsets)
    yaw = np.zeros(n)
    distances, progress = [], []
    for k in range(int(2.0 / DT_S) + 1):
        payload = pos.mean(axis=0) - HANG_M
        v_c, status = controller.update(
            k * DT_S, pos, np.zeros((n, 3)), yaw, payload, np.zeros(3), np.full(n, 12.0), None
        )
        distances.append(np.linalg.norm(pos[0, :2] - pos[1, :2]))
        progress.append(status.s_m)
        pos = pos + DT_S * v_c[:, :3]
        yaw = yaw + DT_S * v_c[:, 3]
    distances = np.array(distances)
    assert distances[0] == pytest.approx(PARAMS.distance_min_m - 0.5)
    assert np.all(np.diff(distances) > -1e-9)  # never closer
    assert distances[-1] >= PARAMS.distance_min_m
    assert progress[-1] - progress[0] > 1.0  # the payload keeps moving along the path


def test_v_c_is_continuous_as_a_pair_crosses_d_min_and_the_band():
    """One pair's distance swept in 1 mm steps through d_min + band and d_min: with rows
    switched on at d_min (the old task 1) v_c jumped there; now each step changes it by a
    small amount, proportional to the step."""
    n = 3
    formation = Formation.regular_polygon(n, 4.0)
    base = formation.offsets_m(0.0)
    direction = (base[1] - base[0]) / np.linalg.norm(base[1] - base[0])
    band_edge = PARAMS.distance_min_m + PARAMS.distance_band_m
    sweep = np.arange(band_edge + 0.2, PARAMS.distance_min_m - 0.3, -0.001)
    commands = []
    for distance in sweep:
        offsets = base.copy()
        offsets[1] = offsets[0] + direction * distance
        controller = NsbController(PARAMS, n, _line(), formation, LoadShares.even(n), kernel=False)
        commands.append(_command(controller, offsets - offsets.mean(axis=0)))
    steps = np.abs(np.diff(np.array(commands), axis=0)).max(axis=(1, 2))
    assert steps.max() < 0.01  # m/s (or rad/s) per mm of distance
    separation = np.array([np.dot(c[1, :2] - c[0, :2], direction) for c in commands])
    inside = sweep < PARAMS.distance_min_m
    assert np.all(separation[inside] > 0.5)  # inside d_min the pair is pushed apart


@pytest.mark.parametrize("kernel", [True, False])
def test_collinear_and_coincident_vehicles_get_bounded_continuous_commands(kernel):
    """Three vehicles 1.2 m apart on a line, the middle one swept across it (the plain
    pseudo-inverse jumped from 0.47 to 23 m/s when its offset passed 8.6 cm), then two vehicles
    coincident."""
    n = 3
    formation = Formation.regular_polygon(n, 4.0)
    previous = None
    for lateral in np.linspace(-0.3, 0.3, 601):
        offsets = np.array([[-1.2, 0.0], [0.0, lateral], [1.2, 0.0]])
        controller = NsbController(PARAMS, n, _line(), formation, LoadShares.even(n), kernel=kernel)
        v_c = _command(controller, offsets - offsets.mean(axis=0))
        assert np.all(np.isfinite(v_c))
        assert np.linalg.norm(v_c[:, :3], axis=1).max() <= PARAMS.speed_limit_m_s + 1e-9
        if previous is not None:
            assert np.abs(v_c - previous).max() < 0.1  # per mm of offset
        previous = v_c
    coincident = np.array([[0.0, 0.0], [0.0, 0.0], [1.5, 0.0]])
    controller = NsbController(PARAMS, n, _line(), formation, LoadShares.even(n), kernel=kernel)
    v_c = _command(controller, coincident - coincident.mean(axis=0))
    assert np.all(np.isfinite(v_c))
    assert np.linalg.norm(v_c[:, :3], axis=1).max() <= PARAMS.speed_limit_m_s + 1e-9
    assert abs(v_c[0, 0] - v_c[1, 0]) > 0.5  # the coincident pair is driven apart


@pytest.mark.parametrize("kernel", [True, False])
def test_saturation_keeps_every_direction_and_the_limit(kernel):
    slow = dataclasses.replace(PARAMS, speed_limit_m_s=0.5, yaw_rate_limit_rad_s=0.05)
    n = 4
    formation = Formation.regular_polygon(n, 4.0)
    offsets = formation.offsets_m(0.0) * 1.5
    free = NsbController(
        dataclasses.replace(PARAMS, speed_limit_m_s=100.0), n, _line(), formation, LoadShares.even(n)
    )
    limited = NsbController(slow, n, _line(), formation, LoadShares.even(n), kernel=kernel)
    v_free, v_limited = _command(free, offsets), _command(limited, offsets)
    speeds = np.linalg.norm(v_limited[:, :3], axis=1)
    assert speeds.max() == pytest.approx(0.5)
    scale = 0.5 / np.linalg.norm(v_free[:, :3], axis=1).max()
    assert np.allclose(v_limited[:, :3], scale * v_free[:, :3], atol=1e-9)
    assert np.all(np.abs(v_limited[:, 3]) <= 0.05 + 1e-12)


def test_load_stiffness_is_the_held_payload_cable_stiffness():
    """S_i = k_a cos^2 theta + (T / l) sin^2 theta for symmetric cables theta from the vertical,
    with T from the weight they carry; k_a for vertical cables."""
    n, radius_m = 3, 2.5
    angles = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    anchors = np.column_stack((radius_m * np.cos(angles), radius_m * np.sin(angles), np.full(n, 20.0)))
    cable, payload = CableParams(length_m=4.0), PayloadParams(mass_kg=6.0)
    axial = cable.spring_rate_n_m / (cable.n_masses + 1)
    weight_n = (payload.mass_kg + 0.5 * n * cable.mass_kg) * 9.7917
    length_m = cable.length_m
    for _ in range(50):  # the cable stretches by T / k_a (~11 cm here)
        theta = math.asin(radius_m / length_m)
        tension_n = weight_n / (n * math.cos(theta))
        length_m = cable.length_m + tension_n / axial
    expected = axial * math.cos(theta) ** 2 + tension_n / length_m * math.sin(theta) ** 2
    assert np.allclose(load_stiffness(anchors, cable, payload), expected, rtol=5e-3)
    vertical = np.column_stack((anchors[:, :2] * 1e-3, anchors[:, 2]))
    assert np.allclose(load_stiffness(vertical, cable, payload), axial, rtol=1e-3)


LIGHT_ON_LONG_CABLES = (6, 3.34, 1.28, 9.13, [0.15, 0.16, 0.16, 0.17, 0.18, 0.18])
"""Issue 9's sample 134 in hover: a light payload whose sideways mode in the web of cables
(2.4 Hz) the unfiltered h-dot of (14) pumps."""


def _hover_case(
    tmp_path: Path, n: int, side_m: float, mass_kg: float, cable_m: float, shares: list[float]
) -> Path:
    text = f"""
name: hover_{n}
duration: 55.0
vehicles: {{count: {n}, yaw: 0}}
formation: {{side: {side_m}}}
rho: {{shares: even, changes: [{{at: 5.0, ramp: 5.0, shares: {shares}}}]}}
payload: {{mass: {mass_kg}}}
cable: {{length: {cable_m}}}
path: {{type: hover, point: [0.0, 0.0, 12.0], heading: 0}}
"""
    path = tmp_path / f"hover_{n}.yaml"
    path.write_text(text)
    return path


def _band_peak_to_peak(scenario_path: Path, **controller: object) -> tuple[np.ndarray, np.ndarray]:
    """Band-passed (0.5-5 Hz) cable-force peak to peak per vehicle [N] over 25-55 s of hover,
    and the mean measured shares over the last second; ``controller``: ControllerParams fields
    to override."""
    scenario = load_scenario(scenario_path)
    if controller:
        scenario = dataclasses.replace(
            scenario, controller=dataclasses.replace(scenario.controller, **controller)
        )
    loop = build_loop(scenario)
    rows = []

    def observe(tick) -> None:
        if tick.status is not None:
            rows.append((tick.time_s, *loop.testbed.cable_force_norm_n(), *tick.status.measured_shares))

    loop.run(55.0, observer=observe)
    table = np.array(rows)
    n = (table.shape[1] - 1) // 2
    t, force, shares = table[:, 0], table[:, 1 : 1 + n], table[:, 1 + n :]
    b, a = scipy.signal.butter(2, [0.5, 5.0], btype="band", fs=1.0 / np.median(np.diff(t)))
    band = scipy.signal.filtfilt(b, a, force, axis=0)
    hover = t >= 25.0
    return np.ptp(band[hover], axis=0), shares[t >= 54.0].mean(axis=0)


@pytest.mark.parametrize(
    ("n", "side_m", "mass_kg", "cable_m", "shares"),
    [
        (2, 4.0, 6.0, 4.0, [0.6, 0.4]),
        (3, 4.0, 8.0, 4.0, [0.45, 0.3, 0.25]),
        (3, 4.0, 2.0, 6.0, [0.45, 0.3, 0.25]),  # light: the static stiffness 10x below S_i
        (8, 3.2, 10.0, 6.0, [0.2, 0.1, 0.1, 0.1, 0.15, 0.1, 0.1, 0.15]),
        LIGHT_ON_LONG_CABLES,
    ],
)
def test_scheduled_law_holds_unequal_shares_without_oscillation(
    tmp_path, n, side_m, mass_kg, cable_m, shares
):
    peak_to_peak, measured = _band_peak_to_peak(_hover_case(tmp_path, n, side_m, mass_kg, cable_m, shares))
    assert peak_to_peak.max() < 0.5
    assert np.abs(measured - np.array(shares)).max() < 0.01


def test_unfiltered_h_dot_pumps_a_light_payload_on_long_cables(tmp_path):
    """``swing_rate_filter_s`` 0: (14)'s h-dot as printed moves the fleet with the payload's fast
    sideways mode and, lagging, feeds it (measured: 7 N peak to peak in the cable forces)."""
    peak_to_peak, _ = _band_peak_to_peak(
        _hover_case(tmp_path, *LIGHT_ON_LONG_CABLES), swing_rate_filter_s=0.0
    )
    assert peak_to_peak.max() > 2.0


def test_five_vehicles_hold_their_shares_where_the_printed_law_limit_cycles():
    scenario = SCENARIOS / "five_vehicles_unequal_shares.yaml"
    scheduled, measured = _band_peak_to_peak(scenario)
    assert scheduled.max() < 0.5
    assert np.abs(measured - np.array([0.3, 0.2, 0.2, 0.15, 0.15])).max() < 0.01
    printed, _ = _band_peak_to_peak(scenario, load_law="paper")
    assert printed.max() > 2.0  # issue 9: ~7 N peak to peak at ~1.7 Hz


def _hover_scan_inputs(testbed: Testbed) -> tuple:
    """``NsbController.update`` arguments at t = 0 for the hovering ``testbed``, with its scans."""
    n = len(testbed.position_enu())
    scans = [(s.range_m, s.azimuth_rad, s.elevation_rad) for s in testbed.scan()]
    return (
        0.0,
        testbed.position_enu(),
        np.zeros((n, 3)),
        testbed.yaw_enu(),
        testbed.payload_position_enu(),
        np.zeros(3),
        testbed.cable_force_norm_n(),
        scans,
    )


@pytest.mark.parametrize("kernel", [True, False])
def test_a_formation_wider_than_d_min_does_not_see_itself_as_an_obstacle(kernel):
    """Eight vehicles on a 5 m polygon (13 m across, D_min 7 m): every LiDAR sees teammates in
    [D_min, D_max]. Without the teammate filter they push each other and the path aside."""
    n = 8
    formation = Formation.regular_polygon(n, 5.0)
    start = np.column_stack((formation.offsets_m(0.0), np.full(n, 20.0)))
    cables = CableSystemParams(cable=CableParams(length_m=9.0))
    testbed = Testbed.hovering(start, cables=cables, lidar=LidarParams())
    inputs = _hover_scan_inputs(testbed)
    forces = {}
    for radius in (PARAMS.teammate_filter_radius_m, 0.0):
        params = dataclasses.replace(PARAMS, teammate_filter_radius_m=radius)
        controller = NsbController(params, n, _line(), formation, LoadShares.even(n), kernel=kernel)
        _, status = controller.update(*inputs)
        forces[radius] = np.abs(status.fictitious_force_world).max()
    assert forces[0.0] > 0.05
    assert forces[PARAMS.teammate_filter_radius_m] == 0.0


@pytest.mark.parametrize("kernel", [True, False])
def test_a_tower_inside_d_min_pushes_the_vehicle_beside_it_away(kernel):
    """Four vehicles on the 4 m square with a tower 3 m south of the two southern ones (inside
    D_min = 7 m) and nothing else within D_max but the ground far below. The paper's (9) ignores
    readings closer than D_min, so only the far vehicles see the tower, beyond the formation;
    with ``near_return_weight`` 1 the near ones see it at full weight and every vehicle's
    fictitious force points north, away from it."""
    n = 4
    formation = Formation.regular_polygon(n, 4.0, math.pi / 4)
    start = np.column_stack((formation.offsets_m(0.0), np.full(n, 30.0)))
    tower = Cylinder((0.0, -2.0 - 0.8 - 3.0 - 1.0), 1.0, height_m=60.0)
    testbed = Testbed.hovering(
        start,
        cables=CableSystemParams(cable=CableParams(length_m=6.0)),
        world=World((tower,)),
        lidar=LidarParams(),
    )
    inputs = _hover_scan_inputs(testbed)
    south = testbed.position_enu()[:, 1] < 0.0
    north_force = {}
    for weight in (1.0, 0.0):
        params = dataclasses.replace(PARAMS, near_return_weight=weight)
        controller = NsbController(params, n, _line(), formation, LoadShares.even(n), kernel=kernel)
        _, status = controller.update(*inputs)
        north_force[weight] = status.fictitious_force_world[:, 1]
    assert np.all(north_force[1.0] > 0.0)  # away from the tower, for every vehicle
    assert np.all(north_force[0.0][south] == 0.0)  # the near vehicles are blind to it in (9)
    assert north_force[1.0][south].min() > 2.0 * north_force[1.0][~south].max()


@pytest.mark.parametrize("kernel", [True, False])
def test_the_payload_slows_before_tight_turns_and_keeps_its_centripetal_acceleration(kernel):
    """Kinematic vehicles (q' = v_c) and a payload 6 m under their mean on a figure-eight of
    r = 28 m (turns of 3.3 m radius; the sweep's), nu*_max 2.5 m/s. Without the limit the turns
    are taken at 2.5 m/s (1.9 m/s^2); with a = 0.3 m/s^2 nu*^2 kappa stays within a wherever the
    path bends, the speed falls before the tightest turn, and on the straighter parts it is
    nu*_max again."""
    n, hang_m, dt = 4, 6.0, 1.0 / 60.0
    path = figure_eight_path(28.0, 10.0)
    formation = Formation.regular_polygon(n, 4.0, math.pi / 4)
    s_ahead = np.linspace(0.0, path.length_m, 4001)
    _, tangents = path.position_and_tangent(s_ahead)
    heading = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))
    curvature = np.abs(np.gradient(heading, s_ahead)) * np.hypot(tangents[:, 0], tangents[:, 1])
    tightest_s = s_ahead[np.argmax(curvature[s_ahead < 0.5 * path.length_m])]
    peak = {}
    for accel in (0.0, 0.3):
        params = dataclasses.replace(PARAMS, turn_acceleration_max_m_s2=accel, speed_max_m_s=2.5)
        controller = NsbController(params, n, path, formation, LoadShares.even(n), kernel=kernel)
        pos = np.column_stack((formation.offsets_m(0.0), np.zeros(n))) + path.position(0.0) + [0, 0, hang_m]
        arcs, speeds = [], []
        for k in range(int(120.0 / dt)):
            payload = pos.mean(axis=0) - np.array([0.0, 0.0, hang_m])
            v_c, status = controller.update(
                k * dt, pos, np.zeros((n, 3)), np.zeros(n), payload, np.zeros(3), np.full(n, 12.3), None
            )
            pos = pos + dt * v_c[:, :3]
            arcs.append(status.s_m)
            speeds.append(status.speed_m_s)
            if status.s_m > tightest_s + 5.0:
                break
        arcs, speeds = np.array(arcs), np.array(speeds)
        kappa = np.interp(arcs, s_ahead, curvature)
        peak[accel] = float(np.max(speeds**2 * kappa))
        if accel > 0.0:
            assert peak[accel] < accel * 1.05
            assert np.interp(tightest_s - 5.0, arcs, speeds) < 0.8 * 2.5  # braking before the turn
            straight = kappa < 0.3 / 2.5**2 / 2.0
            assert speeds[straight & (arcs > 5.0)].max() > 0.95 * 2.5
    assert peak[0.0] > 1.5  # the turns at full speed


def _two_vehicle_swing(
    tmp_path: Path, damping_gain_1_s: float, integral_gain: float = 0.05, tilt_gain: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Path error [m] over 0-70 s of two helicopters carrying 4.7 kg on 7.4 m cables along a
    calm line (issue 9's sweep sample 62 without its wind), and its times [s]."""
    text = f"""
name: two_vehicle_swing
duration: 70.0
vehicles: {{count: 2, yaw: path}}
formation: {{side: 3.56}}
rho: [0.566, 0.434]
payload: {{mass: 4.67}}
cable: {{length: 7.42}}
path: {{type: line, start: [0.0, 0.0, 14.3], end: [-73.3, 139.3, 18.8], nu_max: 1.93}}
controller:
  swing_damping_gain_1_s: {damping_gain_1_s}
  path_integral_gain_1_s2: {integral_gain}
"""
    if tilt_gain is not None:
        text += f"  share_tilt_gain_1_s: {tilt_gain}\n"
    scenario_path = tmp_path / f"swing_{damping_gain_1_s}.yaml"
    scenario_path.write_text(text)
    return _path_errors(scenario_path, 70.0)


def _path_errors(scenario_path: Path, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Times [s] and payload path errors [m] of each controller update of a run of the scenario
    file for ``duration_s``."""
    loop = build_loop(load_scenario(scenario_path))
    rows = []

    def observe(tick) -> None:
        if tick.status is not None:
            rows.append((tick.time_s, tick.status.path_error_m))

    loop.run(duration_s, observer=observe)
    table = np.array(rows)
    return table[:, 0], table[:, 1]


def test_two_vehicles_damp_the_payload_swing_that_the_printed_payload_task_pumps(tmp_path):
    """Two vehicles hold the payload as a pendulum about the line through their joints. Without
    the swing damping the payload task as printed (no integral term) pumps it (the swing grows
    every period, ~5.5 s); with it the path error settles within a few periods. The printed
    task is flown without the tilt term of (7) too, which damps the swing along the line a little
    (at b = 3 the growth over 10-70 s was 1.9x instead of 2.1x)."""
    t, undamped = _two_vehicle_swing(tmp_path, 0.0, integral_gain=0.0, tilt_gain=0.0)
    t_damped, damped = _two_vehicle_swing(tmp_path, 1.0)
    early, late = (t > 10.0) & (t < 25.0), t > 55.0
    assert undamped[late].max() > 2.0 * undamped[early].max()  # growing
    assert undamped[late].max() > 1.0
    assert damped[t_damped > 55.0].max() < 0.25


def test_traversal_time_follows_the_turn_limit():
    """The flying time the run's time bound is built from: L / nu*_max on a line, L / sqrt(a r)
    on a circle tighter than nu*_max^2 / a, and on the sweep's figure-eight more than L / nu*_max
    by what its slow lobes cost."""
    from nsb_transport.control.objectives import traversal_time_s
    from nsb_transport.paths import circle_path

    line = LinePath(np.array([0.0, 0.0, 10.0]), np.array([100.0, 0.0, 10.0]))
    assert traversal_time_s(line, 2.5, 0.3) == pytest.approx(40.0, rel=1e-9)
    circle = circle_path(np.array([0.0, 0.0, 10.0]), 10.0)
    assert traversal_time_s(circle, 2.5, 0.3) == pytest.approx(circle.length_m / math.sqrt(3.0), rel=1e-3)
    assert traversal_time_s(circle, 2.5, 0.0) == pytest.approx(circle.length_m / 2.5, rel=1e-9)
    eight = figure_eight_path(28.0, 10.0)
    slow = traversal_time_s(eight, 2.5, 0.3)
    assert 1.1 * eight.length_m / 2.5 < slow < eight.length_m / math.sqrt(0.3 * 28.0 * 0.119)


def test_end_of_path_time_bound_leaves_room_for_the_slow_turns(tmp_path):
    """The sweep's tight figure-eight at 2.5 m/s: flown with the turn limit it takes longer than
    L / nu*_max x 1.5 + 30 s, the old bound that stopped such runs before their end."""
    from nsb_transport.control.objectives import traversal_time_s

    bounds = {}
    for accel in (0.3, 0.0):
        scenario_path = tmp_path / f"eight_{accel}.yaml"
        scenario_path.write_text(
            "name: eight\nvehicles: {count: 4}\n"
            "path: {type: figure_eight, r: 28.0, base_height: 10.0, nu_max: 2.5}\n"
            f"controller: {{turn_acceleration_max_m_s2: {accel}}}\n"
        )
        scenario = load_scenario(scenario_path)
        bounds[accel] = scenario.duration_s
        flying_s = traversal_time_s(scenario.path, 2.5, accel, 36.0, True)
        assert scenario.duration_s == pytest.approx(flying_s * 1.5 + 30.0)
    assert bounds[0.3] > 1.08 * bounds[0.0]


@pytest.mark.parametrize("smooth", [True, False])
def test_traversal_time_includes_the_end_slowdown(smooth):
    """On a line the flying time is (L - D) / nu* plus the slowdown's integral of ds / nu*(s) to
    0.5 m from the end: D / nu* ln(D / 0.5) for nu* x, D / (2 nu*) ln((2 - x0) / x0) for
    x (2 - x), x0 = 0.5 / D; the smooth stop over 36 m takes longer than 12 m linear."""
    from nsb_transport.control.objectives import traversal_time_s

    line = LinePath(np.array([0.0, 0.0, 10.0]), np.array([100.0, 0.0, 10.0]))
    distance_m, speed = (36.0, 2.0) if smooth else (12.0, 2.0)
    x0 = 0.5 / distance_m
    stop_s = (
        distance_m / (2.0 * speed) * math.log((2.0 - x0) / x0)
        if smooth
        else distance_m / speed * math.log(1.0 / x0)
    )
    expected = (100.0 - distance_m) / speed + stop_s
    assert traversal_time_s(line, speed, 0.3, distance_m, smooth) == pytest.approx(expected, rel=5e-3)
    assert traversal_time_s(line, speed, 0.0, distance_m, smooth) == pytest.approx(expected, rel=5e-3)


def _stop_share_error_pp(tmp_path: Path, name: str, controller: str) -> float:
    """The load-share check's value [pp] of three vehicles stopping with 1.13 kg on 5 m cables at
    the end of an 80 m line at 1.9 m/s in a 9.8 m/s crosswind (issue 9's sample 131, whose shares
    left their targets in the stop)."""
    from nsb_transport.cli import main

    scenario_path = tmp_path / f"stop_{name}.yaml"
    scenario_path.write_text(
        f"""
name: light_stop
vehicles: {{count: 3, yaw: path}}
path: {{type: line, start: [0.0, 0.0, 11.0], end: [-80.0, 0.0, 11.0], nu_max: 1.9}}
formation: {{side: 5.0}}
rho: [0.33, 0.35, 0.32]
wind: {{toward: [0.0, 1.0, 0.0], speed: 9.8}}
payload: {{mass: 1.13}}
cable: {{length: 5.0}}
controller: {controller}
"""
    )
    out = tmp_path / f"run_{name}"
    assert main(["run", str(scenario_path), "--out", str(out), "--quiet", "--no-bag"]) in (0, 1)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"]
    return float(summary["checks"]["load_shares"]["value"])


LINEAR_STOP = "end_slowdown_profile: linear, end_slowdown_distance_m: 12.0"


def test_a_smooth_stop_keeps_a_light_payload_on_its_shares(tmp_path):
    """The default stop (x (2 - x) over 36 m) brakes from zero and at most 0.77 nu*^2 / D; the
    linear 12 m stop brakes at nu*^2 / D at once, swings the payload forward and moves its load
    between the cables faster than (7) follows (measured without the tilt term of (7): 3.2 pp
    against 6.1 pp)."""
    smooth = _stop_share_error_pp(tmp_path, "smooth", "{share_tilt_gain_1_s: 0.0}")
    linear = _stop_share_error_pp(tmp_path, "linear", f"{{{LINEAR_STOP}, share_tilt_gain_1_s: 0.0}}")
    assert smooth <= 5.0 < linear
    assert smooth < 0.7 * linear


def test_the_tilt_term_of_the_load_law_follows_the_payload_through_a_hard_stop(tmp_path):
    """A stop swings the payload forward in a 9.8 m/s crosswind: the tilt the shares ask for
    turns faster than (7)'s own term, sized for the stiff held-payload stiffness, moves the
    formation. Its tilt term follows it (measured: the linear stop 6.1 -> 3.9 pp, the smooth stop
    3.2 -> 1.1 pp)."""
    without = _stop_share_error_pp(tmp_path, "without", f"{{{LINEAR_STOP}, share_tilt_gain_1_s: 0.0}}")
    with_tilt = _stop_share_error_pp(tmp_path, "with", f"{{{LINEAR_STOP}}}")
    assert with_tilt < 5.0 < without
    assert with_tilt < 0.75 * without
    smooth = _stop_share_error_pp(tmp_path, "smooth", "{}")
    assert smooth < 0.5 * _stop_share_error_pp(tmp_path, "smooth_without", "{share_tilt_gain_1_s: 0.0}")


def test_a_light_load_raises_the_tilt_terms_gain_up_to_its_bound():
    """b times 3 kg / m for loads under 3 kg, at most 3 b; none without the load's mass."""
    square = Formation.regular_polygon(4, 4.0)

    def tilt_gain(load_mass_kg: float | None, **params: float) -> float:
        p = dataclasses.replace(PARAMS, **params)
        return NsbController(
            p, 4, _line(), square, LoadShares.even(4), load_mass_kg=load_mass_kg
        ).share_tilt_gain_1_s

    b = PARAMS.share_tilt_gain_1_s
    assert tilt_gain(None) == tilt_gain(6.0) == tilt_gain(3.0) == b
    assert tilt_gain(1.5) == pytest.approx(2.0 * b)
    assert tilt_gain(0.5) == pytest.approx(3.0 * b)
    assert tilt_gain(0.5, share_tilt_raise_max=4.0) == pytest.approx(4.0 * b)
    assert tilt_gain(1.5, share_tilt_light_load_kg=0.0) == b


def test_swing_damping_acts_only_where_the_payload_can_swing_about_a_line():
    """Two vehicles, or more on one line, leave the payload a pendulum; a polygon holds it..."""
    line = _line()
    gains = {}
    for name, formation in (
        ("pair", Formation.regular_polygon(2, 4.0)),
        ("row", Formation(np.array([[-5.25, 0.0], [-1.75, 0.0], [1.75, 0.0], [5.25, 0.0]]))),
        ("square", Formation.regular_polygon(4, 4.0)),
        ("triangle", Formation.regular_polygon(3, 4.0)),
    ):
        n = formation.n_vehicles
        controller = NsbController(PARAMS, n, line, formation, LoadShares.even(n))
        gains[name] = (controller.swing_damping_gain_1_s, controller.swing_rate_filter_s)
    # ... and h-dot of (14) is low-passed only where the cables make a web (three or more).
    assert gains == {"pair": (1.0, 0.0), "row": (1.0, 0.0), "square": (0.0, 0.2), "triangle": (0.0, 0.2)}


def _circle_path_errors(tmp_path: Path, integral_gain: float) -> tuple[np.ndarray, np.ndarray]:
    """Path error [m] over 80 s of two vehicles carrying 5 kg on 6 m cables around a calm 20 m
    circle at 2 m/s, and its times [s]."""
    scenario_path = tmp_path / f"circle_{integral_gain}.yaml"
    scenario_path.write_text(
        f"""
name: circle_integral
duration: 80.0
vehicles: {{count: 2, yaw: path}}
formation: {{side: 4.0}}
payload: {{mass: 5.0}}
cable: {{length: 6.0}}
path: {{type: circle, center: [0.0, 0.0, 12.0], radius: 20.0, nu_max: 2.0}}
controller: {{path_integral_gain_1_s2: {integral_gain}}}
"""
    )
    return _path_errors(scenario_path, 80.0)


def test_the_path_integral_removes_the_steady_error_of_a_turn(tmp_path):
    """(14) steers the payload by its error alone: in a steady turn the lagging fleet leaves it
    outside the circle for the whole lap. The integral across the path removes that error."""
    t, proportional = _circle_path_errors(tmp_path, 0.0)
    t_integral, integral = _circle_path_errors(tmp_path, ControllerParams().path_integral_gain_1_s2)
    late, late_integral = t > 50.0, t_integral > 50.0
    assert proportional[late].mean() > 0.2  # a steady error of ~0.3 m
    assert proportional[late].max() < 1.5 * proportional[late].mean()
    assert integral[late_integral].mean() < 0.25 * proportional[late].mean()


def test_path_integral_acts_across_the_path_holds_and_is_bounded():
    from nsb_transport.control.objectives import PathIntegral

    term = PathIntegral(0.05, 0.5, np.array([0.5, 0.5, 0.5]))
    heading = 0.5 * math.pi  # along +y: across is -x
    assert np.allclose(term.update(0.0, np.array([0.3, 0.0, 0.0]), heading, False), 0.0)
    one = term.update(1.0, np.array([0.3, 5.0, 0.0]), heading, False)  # the along-path 5 m is not integrated
    assert one == pytest.approx([0.05 * math.tanh(0.15) / 0.5, 0.0, 0.0], abs=1e-12)
    assert np.allclose(term.update(3.0, np.array([0.3, 0.0, 0.0]), heading, True), one)  # held
    for t_s in range(4, 400):
        bounded = term.update(float(t_s), np.array([10.0, 0.0, -10.0]), heading, False)
    assert bounded == pytest.approx([0.5, 0.0, -0.5])
    assert np.allclose(PathIntegral(0.0, 0.5, np.ones(3)).update(1.0, np.ones(3), 0.0, False), 0.0)


def _line_past_a_tower(tmp_path: Path, across: bool) -> dict:
    """Summary of a run of three vehicles along a 60 m line heading -75 deg past a tower 6.8 m
    beside it (issue 9's sweep sample 69, shortened)."""
    from nsb_transport.runner import run_scenario

    scenario_path = tmp_path / f"tower_{across}.yaml"
    scenario_path.write_text(
        f"""
name: line_past_a_tower
vehicles: {{count: 3, yaw: path}}
path: {{type: line, start: [0.0, 0.0, 9.0], end: [15.9, -57.8, 9.0], nu_max: 1.6}}
formation: {{side: 4.5}}
duration: end_of_path
payload: {{mass: 5.0}}
cable: {{length: 5.0}}
obstacles:
- cylinder: {{center: [0.07, -25.88], radius: 1.54, height: 27.0}}
controller:
  path_offset_across_path: {str(across).lower()}
  end_slowdown_profile: linear
  end_slowdown_distance_m: 12.0
"""
    )
    return run_scenario(load_scenario(scenario_path), tmp_path / f"run_{across}", record=False).summary


def test_the_path_offset_across_the_path_lets_the_fleet_pass_a_tower(tmp_path):
    """(10) as printed saturates the avoidance's lateral force per world axis: on a path off the
    axes part of the offset points back along the path, and the path task holds the fleet back
    at the tower (measured: arriving at 109 s, 34 s after the offset across the path only; the
    time bound of 86 s before it counted the end's slowdown stopped it short). Across the path
    only, it passes and arrives."""
    printed = _line_past_a_tower(tmp_path, across=False)
    across = _line_past_a_tower(tmp_path, across=True)
    assert across["checks"]["path_completed"]["status"] == "passed"
    assert across["contacts"]["count"] == 0
    held_back_s = printed["time_to_complete_s"] or math.inf
    assert held_back_s > 1.3 * across["time_to_complete_s"]


def test_offset_across_path_removes_only_the_along_path_part():
    from nsb_transport.control.avoidance import offset_across_path

    tangent = np.array([math.cos(-1.3), math.sin(-1.3), 0.0])
    offset = np.array([3.9, 2.3, -0.1])
    across = offset_across_path(offset, tangent)
    assert across @ tangent == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(offset - across, (offset @ tangent) * tangent)
