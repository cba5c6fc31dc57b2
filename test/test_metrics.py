"""Run metrics on synthetic streams whose answers are known by hand: RMS, zones from an activity
pattern, contact events, clearances to boxes and cylinders, load shares on steady segments, and
the paper's checks flipping at their thresholds."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from nsb_transport.analysis.metrics import (
    ResultThresholds,
    RunMetrics,
    active_intervals,
    in_intervals,
    rms,
    steady_mask,
    widen_and_merge,
)
from nsb_transport.control.controller import ControllerStatus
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
        path_offset_m=zeros3,
        fictitious_force_world=np.zeros((N, 3)) if force is None else force,
        flexed=np.zeros(N, dtype=bool),
    )


def metrics(world: World = World(), **kwargs) -> RunMetrics:  # noqa: B008
    options = {"wind_onset_s": None, "obstacle_margin_s": 0.5, "steady_after_change_s": 2.0}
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
    merged = widen_and_merge(active_intervals(t, active), 1.5, 0.0, 9.0)
    np.testing.assert_allclose(merged, [[0.0, 6.5], [7.5, 9.0]])
    np.testing.assert_array_equal(in_intervals(np.array([6.5, 7.0, 7.5]), merged), [True, False, True])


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
    m = metrics(obstacle_margin_s=1.0)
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


def run_checks(
    path_error: float = 0.3,
    formation: float = 0.3,
    share_offset: float = 0.03,
    gap: float = 3.0,
    inside_box: bool = False,
    progress: float = 1.0,
) -> dict:
    """Checks of a 30 s constant run with the given levels."""
    world = World((Box((0.0, 0.0, 50.0), (2.0, 2.0, 2.0)),))
    m = metrics(world)
    shares = RHO + share_offset * np.array([1.0, -1.0, 1.0, -1.0])
    vehicles = np.array([[0.0, 0.0, 20.0], [gap, 0.0, 20.0], [0.0, 10.0, 20.0], [10.0, 10.0, 20.0]])
    for k, t in enumerate(times(30.0)):
        m.on_controller(t, status(path_error=path_error, formation=formation, shares=shares))
        if k % 2 == 0:
            payload = np.array([0.0, 0.0, 50.0 if inside_box and k == 600 else 10.0])
            m.on_physics(t, vehicles, None, payload)
    out = summarise(m, 30.0, path_progress=progress)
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
        ({"progress": 0.98}, "path_completed"),
    ],
)
def test_checks_flip_when_a_threshold_is_crossed(levels, failing):
    checks = run_checks(**levels)
    assert checks["all"] is (failing is None)
    assert [name for name, passed in checks.items() if not passed and name != "all"] == (
        [] if failing is None else [failing]
    )


def test_thresholds_are_parameters():
    m = metrics(thresholds=ResultThresholds(path_rms_max_m=1.0))
    for t in times(5.0):
        m.on_controller(t, status(path_error=0.8))
    check = summarise(m, 5.0)["checks"]["path_rms_outside_zones"]
    assert check == {"passed": True, "value": pytest.approx(0.8), "threshold": 1.0}


def test_interrupted_run_is_not_completed_and_real_time_factors():
    m = metrics()
    for t in times(2.0):
        m.on_controller(t, status())
    out = summarise(m, 2.0, complete=False, wall_time_s=0.5, compile_time_s=0.25)
    assert out["checks"]["path_completed"]["passed"] is False
    assert out["time_to_complete_s"] is None
    assert out["real_time_factor"] == pytest.approx(4.0)
    assert out["real_time_factor_excluding_compile"] == pytest.approx(8.0)


def test_bad_parameters_raise_one_clear_error():
    with pytest.raises(ValueError, match="distance_min_m"):
        RunMetrics(N, -1.0, World(), 0.5, 1.0, None)
    with pytest.raises(ValueError, match="payload_edge_m"):
        RunMetrics(N, 2.5, World(), 0.5, 0.0, None)
    with pytest.raises(ValueError, match="share_error_max_pp"):
        ResultThresholds(share_error_max_pp=-1.0)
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
