"""Closed-loop obstacle avoidance (IV-E, eqs. 9-11) on the physics testbed: four helicopters with
the Table I payload fly a straight line at the paper's speed into a low wall (passed by
climbing) and past a tall tower (passed by a lateral detour), with the library defaults."""

import numpy as np
import pytest

from nsb_transport.analysis.metrics import RunMetrics
from nsb_transport.composition import build_loop
from nsb_transport.scenario import load_scenario

LINE_Z_M = 10.0
WALL_TOP_M = 11.5
TOWER_X_M, TOWER_Y_M, TOWER_RADIUS_M = 55.0, 2.5, 1.5

SCENARIO = """
name: segment
duration: end_of_path
vehicles: {{count: 4}}
formation: {{side: 4.0, orientation: 45}}
path: {{type: line, start: [0.0, 0.0, {z}], end: [100.0, 0.0, {z}], nu_max: 2.5}}
obstacles:
  - {obstacle}
"""
# A 4 m thick wall across the line, 1.5 m above the payload's path: the vehicles, 5.5 m above the
# payload, clear it by themselves, the payload only if the path reference rises.
WALL = f"box: {{center: [50.0, 0.0, {WALL_TOP_M / 2}], size: [4.0, 30.0, {WALL_TOP_M}]}}"
# A 60 m tower whose surface is 1 m left (+y) of the line: the left vehicles (y = +2 m) would hit it.
TOWER = f"cylinder: {{center: [{TOWER_X_M}, {TOWER_Y_M}], radius: {TOWER_RADIUS_M}, height: 60.0}}"


def _fly(tmp_path, obstacle: str):
    file = tmp_path / "segment.yaml"
    file.write_text(SCENARIO.format(z=LINE_Z_M, obstacle=obstacle))
    scenario = load_scenario(file)
    loop = build_loop(scenario)
    tb = loop.testbed
    metrics = RunMetrics(
        n_vehicles=4,
        distance_min_m=scenario.controller.distance_min_m,
        world=scenario.world,
        vehicle_radius_m=scenario.lidar.vehicle_radius_m,
        payload_edge_m=scenario.cables.payload.edge_m,
        wind_onset_s=None,
    )
    log = {"payload": [], "vehicles": []}
    state = {"done": False}

    def observe(tick):
        if tick.status is not None:
            metrics.on_controller(tick.time_s, tick.status)
            state["done"] = scenario.path.length_m - tick.status.s_m < 0.5
        metrics.on_physics(tb.time_s, tb.position_enu(), tb.cables.mass_pos_enu, tb.payload_position_enu())
        log["payload"].append(tb.payload_position_enu())
        log["vehicles"].append(tb.position_enu())

    loop.run(
        scenario.duration_s,
        observer=observe,
        end_when=lambda status: scenario.path.length_m - status.s_m < 0.5,
        sample_period_s=0.02,
    )
    return state["done"], metrics, np.array(log["payload"]), np.array(log["vehicles"])


@pytest.mark.parametrize("obstacle", ["wall", "tower"])
def test_formation_passes_the_obstacle_without_contact(tmp_path, obstacle):
    done, metrics, payload, vehicles = _fly(tmp_path, WALL if obstacle == "wall" else TOWER)
    assert done  # reached the end of the line
    summary = metrics.summary(complete=True, sim_time_s=1.0, wall_time_s=1.0, path_progress=1.0)
    assert summary["contacts"]["count"] == 0
    clearance = summary["clearance_m"]["min"]
    assert min(clearance["vehicles"], clearance["cables"], clearance["payload"]) > 0.2
    assert summary["distance"]["min_xy_m"] > 2.5
    if obstacle == "wall":
        over = np.abs(payload[:, 0] - 50.0) < 2.0
        assert payload[over, 2].min() > WALL_TOP_M + 0.2  # the payload climbed over it
        assert payload[-1, 2] == pytest.approx(LINE_Z_M, abs=0.5)  # and came back to the path
    else:
        beside = np.abs(vehicles[:, :, 0].mean(axis=1) - TOWER_X_M) < 2.0
        # the formation stepped aside, away from the tower (-y), by more than the 1 m it lacked
        assert vehicles[beside, :, 1].mean(axis=1).max() < -1.0
        assert abs(payload[-1, 1]) < 0.5
