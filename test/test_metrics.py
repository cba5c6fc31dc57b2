"""Run metrics on synthetic streams whose answers are known by hand: RMS, zones from when the
avoidance acts, contact events, clearances to boxes and cylinders, load shares and cable-force
oscillation on steady segments, command speeds, time below d_min, path completion; every check
passing, failing and not applicable; and one short embedded run (the 24 m line of issue 9)."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from nsb_transport.analysis import metrics_kernel
from nsb_transport.analysis.metrics import (
    CHECK_STATUSES,
    ResultThresholds,
    RunMetrics,
    active_intervals,
    band_pass_sections,
    failed_checks,
    in_intervals,
    rms,
    segment_band_peak_to_peak,
    steady_mask,
    widen_and_merge,
)
from nsb_transport.control.controller import ControllerStatus
from nsb_transport.paths.paths import HelixPath, LinePath
from nsb_transport.world import Box, Cylinder, World

N = 4
DT = 1.0 / 60.0
RHO = np.full(N, 0.25)
SQUARE = np.array([[2.0, 2.0, 20.0], [-2.0, 2.0, 20.0], [-2.0, -2.0, 20.0], [2.0, -2.0, 20.0]])


def status(
    path_error: float = 0.0,
    formation: np.ndarray | float = 0.0,
    shares: np.ndarray = RHO,
    rho: np.ndarray = RHO,
    pair_distance: np.ndarray | None = None,
    force: np.ndarray | None = None,
    path_offset: np.ndarray | None = None,
) -> ControllerStatus:
    """A ControllerStatus (the controller's own type) with the fields the metrics read."""
    zeros3 = np.zeros(3)
    return ControllerStatus(
        t_s=0.0,
        s_m=0.0,
        path_point_m=zeros3,
        path_reference_m=zeros3,
        path_error_m=path_error,
        speed_m_s=0.0,
        heading_reference_rad=0.0,
        climb_reference_rad=0.0,
        formation_error_m=np.broadcast_to(np.asarray(formation, dtype=float), (N,)).copy(),
        altitude_error_m=np.zeros(N),
        heading_error_rad=np.zeros(N),
        pair_distance_m=np.full(6, 4.0) if pair_distance is None else pair_distance,
        distance_error_m=np.zeros(6),
        active_pairs=np.zeros((0, 2), dtype=int),
        load_shares=np.asarray(rho, dtype=float),
        filtered_force_n=12.0 * np.asarray(shares, dtype=float),
        measured_shares=np.asarray(shares, dtype=float),
        path_offset_m=zeros3 if path_offset is None else np.asarray(path_offset, dtype=float),
        fictitious_force_world=np.zeros((N, 3)) if force is None else force,
        flexed=np.zeros(N, dtype=bool),
    )


def metrics(world: World = World(), **kwargs) -> RunMetrics:  # noqa: B008
    options = {
        "wind_onset_s": None,
        "obstacle_margin_before_s": 0.5,
        "obstacle_margin_after_s": 0.5,
        "steady_after_change_s": 2.0,
        "start_settle_s": 2.0,
    }
    options.update(kwargs)
    return RunMetrics(N, 2.5, world, vehicle_radius_m=0.5, payload_edge_m=1.0, **options)


def times(duration_s: float) -> np.ndarray:
    return np.arange(round(duration_s / DT)) * DT


def summarise(m: RunMetrics, sim_time_s: float, **kwargs) -> dict:
    options = {"complete": True, "wall_time_s": 1.0, "path_progress": 1.0}
    options.update(kwargs)
    return m.summary(sim_time_s=sim_time_s, **options)


def active_force(vehicle: int) -> np.ndarray:
    force = np.zeros((N, 3))
    force[vehicle, 1] = 0.3
    return force


# -- pure functions -------------------------------------------------------------------------------


def test_rms_matches_hand_values():
    assert rms(np.array([3.0, 4.0])) == pytest.approx(math.sqrt(12.5))
    np.testing.assert_allclose(rms(np.array([[1.0, 2.0], [1.0, -2.0]]), axis=0), [1.0, 2.0])
    assert math.isnan(rms(np.array([])))


def test_intervals_widen_merge_and_membership():
    t = np.arange(10.0)
    active = np.array([0, 1, 1, 0, 0, 1, 0, 0, 0, 1], dtype=bool)
    np.testing.assert_array_equal(active_intervals(t, active), [[1, 2], [5, 5], [9, 9]])
    # Margin 1.5: [-0.5, 3.5] clipped to 0 and [3.5, 6.5] touch and merge; [7.5, 10] clipped at 9.
    merged = widen_and_merge(active_intervals(t, active), 1.5, 1.5, 0.0, 9.0)
    np.testing.assert_allclose(merged, [[0.0, 6.5], [7.5, 9.0]])
    np.testing.assert_array_equal(in_intervals(np.array([6.5, 7.0, 7.5]), merged), [True, False, True])
    # 0.5 before, 2 after: [0.5, 4], [4.5, 7] and [8.5, 11] clipped at 9 stay apart.
    np.testing.assert_allclose(
        widen_and_merge(active_intervals(t, active), 0.5, 2.0, 0.0, 9.0), [[0.5, 4.0], [4.5, 7.0], [8.5, 9.0]]
    )


def test_steady_mask_skips_start_and_each_change():
    t = np.arange(0.0, 10.0, 1.0)
    rho = np.tile([0.5, 0.5], (10, 1))
    rho[4:] = [0.6, 0.4]
    # Start at 0 and change at 4, settle 2 s: steady at t = 2, 3 and from 6 on.
    np.testing.assert_array_equal(steady_mask(t, rho, 2.0), [0, 0, 1, 1, 0, 0, 1, 1, 1, 1])


# -- the accumulator ------------------------------------------------------------------------------


def test_path_error_rms_whole_run_and_outside_the_zones():
    m = metrics(wind_onset_s=40.0, wind_settle_s=5.0)
    t_all = times(60.0)
    for t in t_all:
        active = 10.0 <= t <= 12.0
        wind = 40.0 <= t <= 45.0
        error = 7.0 if active else (5.0 if wind else (3.0 if round(t / DT) % 2 == 0 else 4.0))
        m.on_controller(t, status(path_error=error, force=active_force(1) if active else None))
    out = summarise(m, 60.0)
    obstacle_zone = [z for z in out["zones"] if z["kind"] == "obstacle"]
    wind_zone = [z for z in out["zones"] if z["kind"] == "wind"]
    assert len(obstacle_zone) == 1 and len(wind_zone) == 1
    assert obstacle_zone[0]["start_s"] == pytest.approx(9.5, abs=DT)
    assert obstacle_zone[0]["end_s"] == pytest.approx(12.5, abs=DT)
    assert (wind_zone[0]["start_s"], wind_zone[0]["end_s"]) == (40.0, 45.0)
    assert obstacle_zone[0]["path_error_max_m"] == 7.0
    assert wind_zone[0]["path_error_max_m"] == 5.0
    # Outside the zones the error alternates 3, 4 (the margins add 3 and 4 samples alike).
    assert out["path_error_m"]["rms_outside_zones"] == pytest.approx(math.sqrt(12.5), rel=2e-3)
    assert out["path_error_m"]["max_outside_zones"] == 4.0
    assert out["path_error_m"]["max"] == 7.0
    errors = np.array([7.0 if 10 <= t <= 12 else 5.0 if 40 <= t <= 45 else 0.0 for t in t_all])
    alternating = np.where(np.arange(t_all.size) % 2 == 0, 3.0, 4.0)
    expected = math.sqrt(np.mean(np.where(errors > 0, errors, alternating) ** 2))
    assert out["path_error_m"]["rms"] == pytest.approx(expected)


def test_obstacle_zones_from_an_activity_pattern():
    m = metrics(obstacle_margin_before_s=1.0, obstacle_margin_after_s=1.0)
    # Vehicle 1 sees an obstacle 10-12 s, vehicle 3 13-14 s (gap 1 s < 2 margins: one zone),
    # vehicle 2 30-31 s.
    for t in times(40.0):
        force = np.zeros((N, 3))
        force[0, 0] = 1.0 if 10.0 <= t < 12.0 else 0.0
        force[2, 2] = -0.2 if 13.0 <= t < 14.0 else 0.0
        force[1, 1] = 0.5 if 30.0 <= t < 31.0 else 0.0
        m.on_controller(t, status(force=force))
    zones = [(z["kind"], z["start_s"], z["end_s"]) for z in summarise(m, 40.0)["zones"]]
    assert len(zones) == 2
    np.testing.assert_allclose([zones[0][1:], zones[1][1:]], [[9.0, 15.0], [29.0, 32.0]], atol=1.5 * DT)
    assert {kind for kind, _, _ in zones} == {"obstacle"}


def test_zones_count_the_path_offset_with_their_own_margins_and_not_a_mere_view():
    m = metrics(obstacle_margin_before_s=0.5, obstacle_margin_after_s=3.0)
    for t in times(40.0):
        # 10-12 s: the path offset (10) alone, with no fictitious force.
        offset = [0.0, 0.4, 0.0] if 10.0 <= t < 12.0 else None
        m.on_controller(t, status(path_offset=offset))
    zones = summarise(m, 40.0)["zones"]
    assert len(zones) == 1
    assert zones[0]["start_s"] == pytest.approx(9.5, abs=1.5 * DT)
    assert zones[0]["end_s"] == pytest.approx(15.0, abs=1.5 * DT)


def test_every_wind_onset_opens_a_wind_zone_and_overlapping_ones_merge():
    m = metrics(wind_onset_s=(30.0, 5.0, 12.0), wind_settle_s=10.0)
    for t in times(60.0):
        m.on_controller(t, status())
    out = summarise(m, 60.0)
    assert [(z["kind"], z["start_s"], z["end_s"]) for z in out["zones"]] == [
        ("wind", 5.0, 22.0),
        ("wind", 30.0, 40.0),
    ]
    assert out["wind_onset_s"] == 5.0 and out["wind_onsets_s"] == [5.0, 12.0, 30.0]


def test_formation_rms_per_vehicle_and_overall():
    m = metrics()
    per_vehicle = np.array([0.1, 0.2, 0.3, 0.4])
    for k, t in enumerate(times(10.0)):
        m.on_controller(t, status(formation=per_vehicle * (1.0 if k % 2 else -1.0)))
    out = summarise(m, 10.0)["formation_error_m"]
    np.testing.assert_allclose(out["rms_per_vehicle"], per_vehicle)
    assert out["rms"] == pytest.approx(math.sqrt(np.mean(per_vehicle**2)))


def test_load_share_error_on_steady_segments_skips_the_transients():
    m = metrics(steady_after_change_s=3.0)
    rho_late = np.array([0.4, 0.2, 0.2, 0.2])
    steady_offset = np.array([0.01, -0.02, 0.005, 0.005])
    for t in times(20.0):
        rho = RHO if t < 10.0 else rho_late
        # Large errors in the 3 s after the start and after the change, small known ones after.
        transient = (t < 3.0) or (10.0 <= t < 13.0)
        shares = rho + (np.array([0.2, -0.1, -0.05, -0.05]) if transient else steady_offset)
        m.on_controller(t, status(shares=shares, rho=rho))
    out = summarise(m, 20.0)["load_share_error_pp"]
    np.testing.assert_allclose(out["max_per_vehicle"], 100.0 * np.abs(steady_offset), rtol=1e-9)
    np.testing.assert_allclose(out["mean_per_vehicle"], 100.0 * np.abs(steady_offset), rtol=1e-9)
    assert out["max"] == pytest.approx(2.0)
    assert out["steady_time_s"] == pytest.approx(14.0, abs=2 * DT)


def test_a_formation_change_is_not_steady_until_it_settled():
    m = metrics(steady_after_change_s=3.0, transitions_s=[(10.0, 12.0)])
    for t in times(20.0):
        # The shares wander while the formation changes and settles (10-15 s); rho stays put.
        m.on_controller(t, status(shares=RHO + (0.1 if 10.0 <= t < 15.0 else 0.01)))
    out = summarise(m, 20.0)["load_share_error_pp"]
    assert out["max"] == pytest.approx(1.0)
    assert out["steady_time_s"] == pytest.approx(20.0 - 3.0 - 5.0, abs=2 * DT)


def test_clearance_against_hand_computed_box_and_cylinder_distances():
    world = World((Box((1.0, 1.0, 1.0), (2.0, 2.0, 2.0)), Cylinder((10.0, 0.0), 1.0, height_m=5.0)))
    m = metrics(world)
    far = SQUARE + [0.0, 50.0, 0.0]
    vehicles = far.copy()
    vehicles[0] = [5.0, 1.0, 1.0]  # 3 m from the box face, 3.0 - 0.5 with the radius
    vehicles[1] = [13.0, 0.0, 7.0]  # 2 m out radially and 2 m above the cap: rim distance
    cables = np.tile(far[:, None, :], (1, 5, 1))
    cables[2, 3] = [1.0, 1.0, 4.0]  # 2 m above the box top
    m.on_physics(0.0, vehicles, cables, np.array([1.0, -3.0, 1.0]))  # 3 m off the box, edge 1 m
    vehicles[0] = [3.0, 3.0, 3.0]  # 1 m past the corner on every axis
    m.on_physics(0.01, vehicles, cables, np.array([1.0, -3.0, 1.0]))
    box, cylinder = summarise(m, 0.01)["clearance_m"]["obstacles"]
    assert (box["kind"], cylinder["kind"]) == ("box", "cylinder")
    assert box["vehicles"] == pytest.approx(math.sqrt(3.0) - 0.5)
    assert box["cables"] == pytest.approx(2.0)
    assert box["payload"] == pytest.approx(2.5)
    assert cylinder["vehicles"] == pytest.approx(math.sqrt(8.0) - 0.5)
    assert cylinder["payload"] == pytest.approx(math.hypot(9.0, 3.0) - 1.0 - 0.5)


def test_a_contact_entering_and_leaving_counts_once_per_entry():
    world = World((Box((0.0, 0.0, 5.0), (2.0, 2.0, 10.0)),))
    m = metrics(world)
    t = 0.0
    # Vehicle 1 flies through the box along x (radius 0.5: contact for |x| <= 1.5), leaves,
    # comes back once more; the cables and the payload stay clear.
    for x in [*np.linspace(-5.0, 5.0, 41), *np.linspace(5.0, 0.0, 21)]:
        vehicles = SQUARE + [0.0, 30.0, 0.0]
        vehicles[0] = [x, 0.0, 5.0]
        m.on_physics(t, vehicles, None, np.array([0.0, 30.0, 12.0]))
        t += 0.01
    out = summarise(m, t)
    assert out["contacts"]["count"] == 2
    assert out["contacts"]["by_obstacle"][0] == {
        "name": "obstacle 1",
        "vehicles": 2,
        "cables": 0,
        "payload": 0,
    }
    assert out["clearance_m"]["min"]["vehicles"] == pytest.approx(-1.5)


def test_payload_ground_contacts_are_reported_apart_from_obstacle_contacts():
    m = metrics(World((Box((50.0, 0.0, 5.0), (2.0, 2.0, 10.0)),)))
    heights = [0.5, 0.5, 2.0, 3.0, 0.4, 2.0, 0.3, 0.2, 4.0]  # on the ground at start, 2 touchdowns
    for k, z in enumerate(heights):
        m.on_physics(0.01 * k, SQUARE, None, np.array([0.0, 0.0, z]))
    contacts = summarise(m, 0.1)["contacts"]
    assert contacts["count"] == 0
    assert contacts["payload_ground"] == 2
    assert contacts["payload_on_ground_at_start"] is True


def test_minimum_distance_uses_the_xy_distance_at_the_physics_rate():
    m = metrics()
    wide = SQUARE * [5.0, 5.0, 1.0]  # 20 m square
    vehicles = wide.copy()
    vehicles[1] = [10.0 - 1.2, 10.0, 25.0]  # 1.2 m from vehicle 1 in x-y, 5 m above it
    m.on_physics(0.01, vehicles, None, None)
    m.on_physics(0.02, wide, None, None)
    out = summarise(m, 0.02)
    assert out["distance"]["min_xy_m"] == pytest.approx(1.2)
    assert out["distance"]["min_xy_t_s"] == pytest.approx(0.01)
    assert out["distance"]["min_3d_m"] == pytest.approx(math.hypot(1.2, 5.0))
    assert out["distance"]["respected"] is False


LINE = LinePath(np.array([0.0, 0.0, 10.0]), np.array([24.0, 0.0, 10.0]))  # issue 9's 24 m line
PHYSICS_DT = 0.02  # 50 Hz, the default record.states_hz


def run_checks(
    path_error: float = 0.3,
    formation: float = 0.3,
    share_offset: float = 0.03,
    gap: float = 3.0,
    inside_box: bool = False,
    end_lag: float = 0.5,
    force_amplitude: float = 0.2,
    command_speed: float = 5.0,
) -> dict:
    """Checks of a 30 s constant run with the given levels: the payload ends ``end_lag`` short
    of the line's end, the cable forces carry a 1.75 Hz oscillation of ``force_amplitude``, the
    commands reach ``command_speed`` (limit 6 m/s)."""
    world = World((Box((20.0, 0.0, 50.0), (10.0, 2.0, 2.0)),))  # above the line's end
    m = metrics(world, path=LINE, command_speed_limit_m_s=6.0)
    shares = RHO + share_offset * np.array([1.0, -1.0, 1.0, -1.0])
    vehicles = np.array([[0.0, 0.0, 20.0], [gap, 0.0, 20.0], [0.0, 10.0, 20.0], [10.0, 10.0, 20.0]])
    command = np.zeros((N, 4))
    command[:, 0] = command_speed
    for t in times(30.0):
        m.on_controller(t, status(path_error=path_error, formation=formation, shares=shares))
        m.on_command(t, command)
    for k, t in enumerate(np.arange(0.0, 30.0, PHYSICS_DT)):
        payload = np.array([24.0 - end_lag, 0.0, 50.0 if inside_box and k == 600 else 10.0])
        forces = 12.0 + force_amplitude * np.sin(2.0 * np.pi * 1.75 * t + np.arange(N))
        m.on_physics(t, vehicles, None, payload, forces)
    out = summarise(m, 30.0, path_progress=(24.0 - end_lag) / 24.0)
    json.dumps(out, allow_nan=False)  # strict JSON
    return {name: check["passed"] for name, check in out["checks"].items()} | {"all": out["passed"]}


@pytest.mark.parametrize(
    ("levels", "failing"),
    [
        ({}, None),
        ({"path_error": 0.51}, "path_rms_outside_zones"),
        ({"formation": 0.51}, "formation_rms"),
        ({"share_offset": 0.051}, "load_shares"),
        ({"gap": 2.49}, "distance_respected"),
        ({"inside_box": True}, "zero_contacts"),
        ({"end_lag": 1.01}, "path_completed"),
        ({"force_amplitude": 0.6}, "cable_force_oscillation"),
        ({"command_speed": 6.01}, "command_speed_within_limit"),
    ],
)
def test_checks_flip_when_a_threshold_is_crossed(levels, failing):
    checks = run_checks(**levels)
    # A gap of 2.49 m all run is also 30 s below d_min.
    also = ["time_below_distance_min"] if failing == "distance_respected" else []
    assert checks["all"] is (failing is None)
    assert [name for name, passed in checks.items() if not passed and name != "all"] == (
        [] if failing is None else [failing, *also]
    )


def test_every_check_has_one_form_and_not_applicable_ones_say_why():
    m = metrics()  # no path, no speed limit, no physics sample: only controller updates
    for t in times(5.0):
        m.on_controller(t, status())
    out = summarise(m, 5.0)
    assert list(out["checks"]) == [
        "path_completed",
        "zero_contacts",
        "distance_respected",
        "time_below_distance_min",
        "path_rms_outside_zones",
        "formation_rms",
        "load_shares",
        "cable_force_oscillation",
        "command_speed_within_limit",
    ]
    for name, check in out["checks"].items():
        assert set(check) == {"status", "passed", "value", "threshold", "reason"}, name
        assert check["status"] in CHECK_STATUSES
        if check["status"] == "not_applicable":
            assert check["passed"] is None and check["value"] is None, name
            assert isinstance(check["reason"], str) and check["reason"], name
        else:
            assert check["passed"] is (check["status"] == "passed"), name
    applicable = {name for name, c in out["checks"].items() if c["status"] != "not_applicable"}
    # The pair distances of the status count; a contact or a time below d_min needs physics.
    assert applicable == {"distance_respected", "path_rms_outside_zones", "formation_rms", "load_shares"}
    assert out["passed"] is True and failed_checks(out) == []


def test_a_run_that_recorded_nothing_judges_nothing():
    out = metrics(path=LINE, command_speed_limit_m_s=6.0).summary(False, 0.0, 0.1, 0.0)
    reasons = {name: check["reason"] for name, check in out["checks"].items()}
    assert {check["status"] for check in out["checks"].values()} == {"not_applicable"}
    assert (
        reasons["formation_rms"] == reasons["path_rms_outside_zones"] == "no controller update was recorded"
    )
    assert reasons["command_speed_within_limit"] == "no velocity command was recorded"
    assert reasons["zero_contacts"] == "no physics sample was taken"


def test_avoidance_acting_all_run_leaves_nothing_to_judge_and_the_run_passes():
    # Issue 9: a wide obstacle keeps the avoidance acting the whole run (path errors of metres):
    # the "outside the zones" checks have no sample and are not applicable, not failed.
    m = metrics(path=LINE)
    for t in times(30.0):
        m.on_controller(t, status(path_error=3.0, shares=RHO + 0.2, force=active_force(2)))
    for t in np.arange(0.0, 30.0, PHYSICS_DT):
        m.on_physics(t, SQUARE, None, np.array([24.0, 0.0, 10.0]), 12.0 + 3.0 * np.sin(11.0 * t) * np.ones(N))
    out = summarise(m, 30.0)
    checks = out["checks"]
    for name in ("path_rms_outside_zones", "load_shares", "cable_force_oscillation"):
        assert checks[name]["status"] == "not_applicable", name
    assert "cover the whole run" in checks["path_rms_outside_zones"]["reason"]
    assert "no steady segment" in checks["load_shares"]["reason"]
    assert out["zones"] == [
        {
            "kind": "obstacle",
            "start_s": 0.0,
            "end_s": 30.0,
            "path_error_max_m": 3.0,
            "formation_error_max_m": 0.0,
        }
    ]
    assert out["passed"] is True and failed_checks(out) == []


def test_wind_from_the_first_seconds_leaves_the_shares_unjudged_not_failed():
    m = metrics(wind_onset_s=1.0, wind_settle_s=20.0)
    for t in times(15.0):
        m.on_controller(t, status(path_error=2.0, shares=RHO + 0.1))
    checks = summarise(m, 15.0)["checks"]
    assert checks["load_shares"]["status"] == "not_applicable"
    # 0-1 s is outside the wind zone: the path RMS is judged on it, and fails.
    assert checks["path_rms_outside_zones"]["status"] == "failed"


def test_path_completed_is_the_payload_distance_to_the_end_of_an_open_path():
    def completed(
        payload_end: list[float] | None, progress: float = 1.0, acting: bool = False, offset=None
    ) -> dict:
        m = metrics(path=LINE)
        m.on_controller(1.0, status(force=active_force(0) if acting else None, path_offset=offset))
        m.on_physics(0.0, SQUARE, None, np.array([0.0, 0.0, 10.0]) if payload_end else None)
        if payload_end is not None:
            m.on_physics(1.0, SQUARE, None, np.array(payload_end))
        out = summarise(m, 1.0, path_progress=progress)
        if offset is None:  # the summary's distance is to the path's own end
            expected = None if payload_end is None else pytest.approx(out_value(out))
            assert out["path_end_distance_m"] == expected
        return out["checks"]["path_completed"] | {"time": out["time_to_complete_s"]}

    def out_value(out: dict) -> float:
        return out["checks"]["path_completed"]["value"]

    # Issue 9's 24 m line: the run stops 0.5 m before the end, progress 0.979 < the old 0.99.
    lag = completed([23.5, 0.0, 10.0], progress=23.5 / 24.0)
    assert (lag["status"], lag["value"], lag["threshold"]) == ("passed", pytest.approx(0.5), 1.0)
    assert lag["time"] == 1.0
    off = completed([23.5, 1.0, 10.0])  # progress 1, but 1.1 m beside the end
    assert off["status"] == "failed" and off["value"] == pytest.approx(math.hypot(0.5, 1.0))
    assert off["time"] is None and off["reason"] is None
    assert "avoidance still acts" in completed([23.5, 3.0, 10.0], acting=True)["reason"]
    # An obstacle by the end: the controller holds the payload at the end moved by (10).
    shifted = completed([24.0, 2.6, 10.0], acting=True, offset=np.array([0.0, 3.0, 0.0]))
    assert shifted["status"] == "passed" and shifted["value"] == pytest.approx(0.4)
    unshifted = completed([24.0, 2.6, 10.0], acting=False)
    assert unshifted["status"] == "failed"
    assert completed(None)["status"] == "not_applicable"
    assert metrics().summary(True, 1.0, 1.0, 1.0)["checks"]["path_completed"]["status"] == "not_applicable"


def test_path_completed_on_a_closed_path_is_one_lap_of_s():
    circle = HelixPath(np.array([0.0, 0.0, 10.0]), 10.0, turns=None)  # 62.8 m, starts at (10, 0)

    def completed(progress: float, payload: list[float]) -> dict:
        m = metrics(path=circle)
        m.on_physics(0.0, SQUARE, None, np.array(payload))
        return summarise(m, 1.0, path_progress=progress)["checks"]["path_completed"]

    # At the start point after a lap, and half-way round the second lap: both completed.
    assert completed(1.0, [10.0, 0.0, 10.0])["status"] == "passed"
    assert completed(1.5, [-10.0, 0.0, 10.0])["status"] == "passed"
    # Back near the start point without having gone round: not completed.
    short = completed(0.02, [10.0, 0.5, 10.0])
    assert short["status"] == "failed" and short["value"] == pytest.approx(0.98 * circle.length_m)
    assert "closed path" in short["reason"]


def test_time_below_distance_min_from_the_physics_samples():
    def below(seconds: float, n_vehicles: int = N) -> dict:
        m = RunMetrics(n_vehicles, 2.5, World(), 0.5, 1.0, None)
        close = SQUARE.copy()
        close[1] = [2.0 - 2.2, 2.0, 20.0]  # 2.2 m from vehicle 1 in x-y
        for t in np.arange(0.0, 10.0, PHYSICS_DT):
            vehicles = close if 5.0 < t <= 5.0 + seconds + 1e-9 else SQUARE
            m.on_physics(t, vehicles[:n_vehicles], None, None)
        out = summarise(m, 10.0)
        return out["checks"]["time_below_distance_min"] | {"summary": out}

    brief = below(0.3)  # a dip: d_min is crossed, but only for 0.3 s
    assert brief["status"] == "passed" and brief["value"] == pytest.approx(0.3, abs=PHYSICS_DT)
    assert brief["summary"]["checks"]["distance_respected"]["status"] == "failed"
    assert brief["summary"]["distance"]["time_below_min_s"] == brief["value"]
    long = below(1.0)
    assert long["status"] == "failed" and long["value"] == pytest.approx(1.0, abs=PHYSICS_DT)
    alone = below(1.0, n_vehicles=1)
    assert alone["status"] == "not_applicable" and "single vehicle" in alone["reason"]
    assert alone["summary"]["checks"]["distance_respected"]["status"] == "not_applicable"


def test_command_speed_against_the_limit_from_either_feed():
    def speed_check(limit: float | None, per_vehicle: bool, peak: float) -> dict:
        m = metrics(command_speed_limit_m_s=limit)
        for t in times(2.0):
            v_c = np.tile([3.0, 0.0, 0.0, 0.5], (N, 1))
            if abs(t - 1.0) < 0.5 * DT:
                v_c[2, :3] = [0.0, peak * 0.6, peak * 0.8]  # |(x', y', z')| = peak; psi' not counted
                v_c[2, 3] = 50.0
            if per_vehicle:  # the node graph's cmd_vel messages, in any order
                for i in reversed(range(N)):
                    m.on_command(t, v_c[i], vehicle=i)
            else:
                m.on_command(t, v_c)
        out = summarise(m, 2.0)
        return out["checks"]["command_speed_within_limit"] | {"speed": out["command_speed_m_s"]}

    for per_vehicle in (False, True):
        ok = speed_check(6.0, per_vehicle, 5.5)
        assert ok["status"] == "passed" and ok["value"] == pytest.approx(5.5)
        np.testing.assert_allclose(ok["speed"]["max_per_vehicle"], [3.0, 3.0, 5.5, 3.0])
        assert ok["speed"]["max_t_s"] == pytest.approx(1.0, abs=DT)
        assert speed_check(6.0, per_vehicle, 6.2)["status"] == "failed"
    unlimited = speed_check(None, False, 40.0)
    assert unlimited["status"] == "not_applicable" and "speed_limit_m_s" in unlimited["reason"]
    assert unlimited["speed"]["max"] == pytest.approx(40.0)


def oscillation_summary(
    force: Callable[[float], np.ndarray] | None, rate_hz: float = 50.0, duration_s: float = 40.0, **kwargs
) -> dict:
    """Summary of a calm run whose cable-force norms are ``force(t)`` (n,) [N], sampled at
    ``rate_hz``."""
    m = metrics(**kwargs)
    for t in times(duration_s):
        m.on_controller(t, status())
    for t in np.arange(0.0, duration_s, 1.0 / rate_hz):
        m.on_physics(t, SQUARE, None, None, None if force is None else force(t))
    return summarise(m, duration_s)


def test_cable_force_oscillation_is_the_band_peak_to_peak_on_steady_segments():
    def limit_cycle(t: float) -> np.ndarray:
        # 1.75 Hz, amplitude 0.8 N on vehicle 2, on top of a slow 3 N swing of every vehicle.
        slow = 12.0 + 3.0 * np.sin(2.0 * np.pi * 0.05 * t) * np.ones(N)
        return slow + np.array([0.0, 0.8, 0.0, 0.0]) * np.sin(2.0 * np.pi * 1.75 * t)

    out = oscillation_summary(limit_cycle)
    oscillation = out["cable_force_oscillation_n"]
    assert oscillation["band_hz"] == [0.5, 5.0] and oscillation["segments"] == 1
    per_vehicle = np.array(oscillation["peak_to_peak_per_vehicle"])
    assert per_vehicle[1] == pytest.approx(1.6, rel=0.05)  # the band passes 1.75 Hz almost whole
    assert np.all(per_vehicle[[0, 2, 3]] < 0.05)  # and the 0.05 Hz swing hardly at all
    check = out["checks"]["cable_force_oscillation"]
    assert check["status"] == "failed" and check["value"] == pytest.approx(per_vehicle[1])
    calm = oscillation_summary(lambda t: 12.0 + 0.2 * np.sin(2.0 * np.pi * 1.75 * t) * np.ones(N))
    assert calm["checks"]["cable_force_oscillation"]["status"] == "passed"
    # The oscillation only during a load-share change's settling is not judged.
    settling = oscillation_summary(
        lambda t: 12.0 + (2.0 if t < 6.0 else 0.0) * np.sin(2.0 * np.pi * 1.75 * t) * np.ones(N),
        steady_after_change_s=8.0,
    )
    assert settling["checks"]["cable_force_oscillation"]["status"] == "passed"


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"force": None}, "no cable-force norms"),
        ({"rate_hz": 8.0}, "cannot resolve"),
        ({"duration_s": 5.0}, "no steady segment of at least 4 s"),
        ({"duration_s": 1.5}, "no steady segment: every controller update"),
    ],
)
def test_cable_force_oscillation_not_applicable_and_why(kwargs, words):
    options = {"force": lambda t: np.full(N, 12.0)} | kwargs
    check = oscillation_summary(**options)["checks"]["cable_force_oscillation"]
    assert check["status"] == "not_applicable" and words in check["reason"]


def test_band_pass_is_scipys_butterworth_and_the_kernel_its_plain_form():
    signal = pytest.importorskip("scipy.signal")
    sections = band_pass_sections(0.5, 5.0, 50.0)
    expected = np.vstack(
        (
            signal.butter(2, 0.5, "highpass", fs=50.0, output="sos"),
            signal.butter(2, 5.0, "lowpass", fs=50.0, output="sos"),
        )
    )
    np.testing.assert_allclose(sections, expected, rtol=1e-12, atol=1e-15)
    rng = np.random.default_rng(9)
    x = rng.normal(size=(500, 3)) + 10.0
    one_pass = x - x[0]
    metrics_kernel._sections_pass(one_pass, sections, False)
    np.testing.assert_allclose(one_pass, signal.sosfilt(sections, x - x[0], axis=0), atol=1e-12)
    np.testing.assert_allclose(
        metrics_kernel.zero_phase_filter(x, sections, 100),
        metrics_kernel.zero_phase_filter.py_func(x, sections, 100),
        atol=1e-12,
    )
    with pytest.raises(ValueError, match="sample_rate_hz / 2"):
        band_pass_sections(0.5, 5.0, 9.0)


def test_segment_band_peak_to_peak_is_taken_segment_by_segment_on_its_own_samples():
    rate_hz = 50.0
    sections = band_pass_sections(0.5, 5.0, rate_hz)
    pad = int(2.0 * rate_hz / 0.5)
    t = np.arange(0.0, 30.0, 1.0 / rate_hz)
    # Flat until a step at 10 s rings at 1.5 Hz (a wind onset); a 0.4 N, 1.75 Hz oscillation
    # from 20 s on.
    after = np.maximum(t - 10.0, 0.0)
    ringing = np.where(t >= 10.0, 8.0 * np.exp(-after / 1.5) * np.sin(2.0 * np.pi * 1.5 * after), 0.0)
    force = 12.0 + ringing + np.where(t >= 20.0, 0.2 * np.sin(2.0 * np.pi * 1.75 * t), 0.0)
    values = force[:, None]
    before = np.array([[0.0, 9.98]])
    # Filtered over the whole series, the step leaks backwards into the flat segment before it.
    whole = metrics_kernel.zero_phase_filter(values, sections, pad)
    assert np.ptp(whole[t <= 9.98]) > 0.5
    assert segment_band_peak_to_peak(t, values, before, sections, pad)[0] < 1e-9
    both = np.array([[0.0, 9.98], [22.0, 30.0]])
    assert segment_band_peak_to_peak(t, values, both, sections, pad)[0] == pytest.approx(0.4, rel=0.05)
    assert np.isnan(segment_band_peak_to_peak(t, values, np.empty((0, 2)), sections, pad)[0])


def test_thresholds_are_parameters():
    m = metrics(thresholds=ResultThresholds(path_rms_max_m=1.0))
    for t in times(5.0):
        m.on_controller(t, status(path_error=0.8))
    check = summarise(m, 5.0)["checks"]["path_rms_outside_zones"]
    assert check == {
        "status": "passed",
        "passed": True,
        "value": pytest.approx(0.8),
        "threshold": 1.0,
        "reason": None,
    }


def test_interrupted_run_far_from_the_end_is_not_completed_and_real_time_factors():
    m = metrics(path=LINE)
    for t in times(2.0):
        m.on_controller(t, status())
        m.on_physics(t, SQUARE, None, np.array([2.0 * t, 0.0, 10.0]))
    out = summarise(m, 2.0, complete=False, wall_time_s=0.5, compile_time_s=0.25, path_progress=4.0 / 24.0)
    assert out["checks"]["path_completed"]["status"] == "failed"
    assert out["time_to_complete_s"] is None
    assert out["real_time_factor"] == pytest.approx(4.0)
    assert out["real_time_factor_excluding_compile"] == pytest.approx(8.0)


def test_exit_status_and_printout_count_only_the_applicable_checks(capsys):
    from nsb_transport.cli import _print_summary

    m = metrics()
    for t in times(3.0):
        m.on_controller(t, status(path_error=0.9))
    out = summarise(m, 3.0)
    assert failed_checks(out) == ["path_rms_outside_zones"] and out["passed"] is False
    _print_summary(out, Path("run"))
    printed = capsys.readouterr().out
    assert "[FAIL] path_rms_outside_zones: 0.9" in printed
    assert "[n/a ] command_speed_within_limit: the controller has no speed limit" in printed
    assert "[ok  ] formation_rms: 0.0 (threshold 0.5)" in printed
    # `info` on a run directory written before the checks had a status.
    _print_summary(
        {"checks": {"load_shares": {"passed": False, "value": 7.0, "threshold": 5.0}}}, Path("old")
    )
    assert "[FAIL] load_shares: 7.0 (threshold 5.0)" in capsys.readouterr().out


def test_the_node_graphs_status_messages_give_the_same_zones():
    cv = pytest.importorskip("nsb_ros.convert")
    library, graph = metrics(), metrics()
    for t in times(20.0):
        force = active_force(2) if 5.0 <= t < 8.0 else None
        s = dataclasses.replace(status(force=force), pair_distance_m=np.array([4.0, 3.5, 4.0, 4.0, 5.0, 4.0]))
        library.on_controller(t, s)
        graph.on_controller(t, cv.status_metrics_view(cv.status_msg(round(t * 1e9), s), N))
    a, b = summarise(library, 20.0), summarise(graph, 20.0)
    assert a["zones"] == b["zones"] and len(a["zones"]) == 1
    assert a["distance"]["min_xy_m"] == b["distance"]["min_xy_m"] == 3.5


# Issue 9's short open path (24 m there): the payload lags 0.5 m at the end. 40 m at 1.5 m/s
# lasts past the metrics' 30 s start settle, so its end is also a steady segment.
SHORT_LINE = """
name: line_40m
duration: end_of_path
vehicles:
  count: 3
payload:
  mass: 2.0
path:
  type: line
  start: [0.0, 0.0, 10.0]
  end: [40.0, 0.0, 10.0]
  nu_max: 1.5
record:
  states_hz: 50
  viewer_hz: 5
  scans_hz: 2
  markers_hz: 1
"""


@pytest.fixture(scope="module")
def line_run(tmp_path_factory):
    from nsb_transport.cli import main

    tmp = tmp_path_factory.mktemp("line")
    scenario = tmp / "line.yaml"
    scenario.write_text(SHORT_LINE)
    code = main(["run", str(scenario), "--out", str(tmp / "out"), "--quiet", "--no-plot"])
    return code, json.loads((tmp / "out" / "summary.json").read_text())


def test_a_short_line_completes_though_the_run_stops_half_a_metre_short(line_run):
    code, summary = line_run
    assert summary["complete"] is True
    assert summary["path_progress"] < 0.99  # what failed the old progress check
    completed = summary["checks"]["path_completed"]
    assert completed["status"] == "passed" and 0.4 < completed["value"] <= 1.0
    assert summary["path_end_distance_m"] == completed["value"]
    # The exit status is that of the applicable checks.
    assert code == (1 if failed_checks(summary) else 0)


def test_the_embedded_runner_feeds_commands_forces_and_distances(line_run):
    _, summary = line_run
    checks = summary["checks"]
    assert summary["samples"]["commands"] == 3 * summary["samples"]["controller"] > 0
    assert 0.5 < summary["command_speed_m_s"]["max"] < 10.0
    assert checks["time_below_distance_min"] == {
        "status": "passed", "passed": True, "value": 0.0, "threshold": 0.5, "reason": None
    }  # fmt: skip
    # The end of the line is steady (30 s after the start, no zone): the band is judged there.
    oscillation = summary["cable_force_oscillation_n"]
    assert checks["cable_force_oscillation"]["status"] in ("passed", "failed")
    assert oscillation["segments"] == 1
    assert checks["cable_force_oscillation"]["value"] == max(oscillation["peak_to_peak_per_vehicle"])
    assert checks["command_speed_within_limit"]["status"] == "passed"  # the 6 m/s default limit
    assert checks["command_speed_within_limit"]["threshold"] == pytest.approx(6.0)


def test_bad_parameters_raise_one_clear_error():
    with pytest.raises(ValueError, match="distance_min_m"):
        RunMetrics(N, -1.0, World(), 0.5, 1.0, None)
    with pytest.raises(ValueError, match="payload_edge_m"):
        RunMetrics(N, 2.5, World(), 0.5, 0.0, None)
    with pytest.raises(ValueError, match="share_error_max_pp"):
        ResultThresholds(share_error_max_pp=-1.0)
    with pytest.raises(ValueError, match="time_below_distance_min_max_s"):
        ResultThresholds(time_below_distance_min_max_s=math.inf)
    with pytest.raises(ValueError, match="oscillation_band_hz"):
        RunMetrics(N, 2.5, World(), 0.5, 1.0, None, oscillation_band_hz=(5.0, 0.5))
    m = metrics()
    m.on_controller(1.0, status())
    with pytest.raises(ValueError, match="t_s must increase"):
        m.on_controller(1.0, status())
    with pytest.raises(ValueError, match="formation_error_m"):
        m.on_controller(2.0, dataclasses.replace(status(), formation_error_m=np.zeros(N - 1)))


def test_physics_sample_kernel_equals_the_world_queries():
    from nsb_transport.analysis import metrics_kernel as mk

    world = World((Box((10.0, 0.0, 5.0), (2.0, 30.0, 10.0)), Cylinder((-5.0, 3.0), 1.5, height_m=20.0)))
    rng = np.random.default_rng(4)
    vehicles = rng.uniform(-12.0, 12.0, size=(5, 3))
    cables = rng.uniform(-12.0, 12.0, size=(5 * 7, 3))
    payload = rng.uniform(-12.0, 12.0, size=3)
    out = np.empty((2, 3))
    xy, pair, d3 = mk.physics_sample(vehicles, cables, payload, 0.8, 0.2, world.boxes, world.cylinders, out)
    per_obstacle = world.clearance_per_obstacle  # (k, obstacle) in the world's order
    expected = np.column_stack(
        (
            per_obstacle(vehicles).min(axis=0) - 0.8,
            per_obstacle(cables).min(axis=0),
            per_obstacle(payload[None]).min(axis=0) - 0.2,
        )
    )
    np.testing.assert_array_equal(out[world.obstacle_columns], expected)
    i, j = np.triu_indices(5, 1)
    delta = vehicles[i] - vehicles[j]
    squared_xy = delta[:, 0] ** 2 + delta[:, 1] ** 2
    assert (xy, pair) == (squared_xy.min(), int(squared_xy.argmin()))
    assert d3 == (squared_xy + delta[:, 2] ** 2).min()
    # Absent classes stay at inf; one vehicle has no pair.
    mk.physics_sample(
        vehicles[:1], np.empty((0, 3)), np.empty(0), 0.8, 0.2, world.boxes, world.cylinders, out
    )
    assert np.all(np.isinf(out[:, 1:])) and np.all(np.isfinite(out[:, 0]))
    assert (
        mk.physics_sample(vehicles[:1], cables, payload, 0.8, 0.2, world.boxes, world.cylinders, out)[1] == -1
    )
