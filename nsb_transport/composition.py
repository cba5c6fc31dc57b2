"""Composition: a ``Scenario`` made into the parts of a run, the same for every runner.

The embedded runner (``runner``), the nodes of the graph (``sim_node``, ``controller_node``,
``adaptation_node``), the benchmark and the replay check build their testbed, controller,
adaptation stages, loop rates and metrics here, so a scenario means the same thing in each.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from nsb_transport.analysis.metrics import RunMetrics
from nsb_transport.cables.load_stiffness import load_stiffness
from nsb_transport.control import NsbController
from nsb_transport.engine import LoopEngine, stack_fused_arrays
from nsb_transport.scenario import Scenario
from nsb_transport.sim.testbed import Testbed
from nsb_transport.vehicles.kind import FusedAdapter


def run_metrics(scenario: Scenario) -> RunMetrics:
    """The metrics accumulator of a run of ``scenario`` (embedded or as a node graph)."""
    return RunMetrics(
        n_vehicles=len(scenario.vehicle_pos_enu),
        distance_min_m=scenario.controller.distance_min_m,
        world=scenario.world,
        vehicle_radius_m=scenario.lidar.vehicle_radius_m,
        payload_edge_m=scenario.cables.payload.edge_m,
        wind_onset_s=scenario.wind_onsets_s,
        transitions_s=scenario.transitions_s,
        path=scenario.path,
        command_speed_limit_m_s=scenario.controller.speed_limit_m_s,
        obstacle_names=scenario.obstacle_names,
    )


def build_loop(scenario: Scenario) -> LoopEngine:
    """The loop engine of a scenario: testbed at hover trim with the payload hanging, controller,
    adapters, rates, recording rates and the path end that ends the run."""
    testbed = Testbed.hovering(
        scenario.vehicle_pos_enu,
        scenario.vehicle_yaw_enu_rad,
        vehicles=scenario.vehicles,
        cables=scenario.cables,
        world=scenario.world,
        lidar=scenario.lidar,
        wind=scenario.wind,
        params=scenario.testbed,
    )
    adapters = [scenario_adapter(scenario, i, testbed.cable_force_enu[i]) for i in range(testbed.n_vehicles)]
    return LoopEngine(
        testbed,
        adapters,
        controller=scenario_controller(scenario),
        rates=scenario.rates,
        record=scenario.record,
        path_length_m=scenario.path.length_m if scenario.ends_at_path_end else None,
    )


def scenario_controller(scenario: Scenario) -> NsbController:
    """The NSB controller of ``scenario`` (embedded, in the controller node, in replay checks),
    its load stiffness S_i of (7) from the cables under the start positions and the mass they
    hold (the payload and a third of each cable, as a spring's own mass counts in its mode)."""
    cables = scenario.cables
    n = len(scenario.vehicle_pos_enu)
    cable_mass_kg = cables.cable.n_masses * cables.cable.link_mass_kg
    return NsbController(
        scenario.controller,
        n,
        scenario.path,
        scenario.formation,
        scenario.load_shares,
        load_stiffness_n_m=load_stiffness(scenario.vehicle_pos_enu, cables.cable, cables.payload, cables.env),
        load_mass_kg=cables.payload.mass_kg + n * cable_mass_kg / 3.0,
    )


def scenario_adapter(scenario: Scenario, i: int, cable_force_enu: np.ndarray) -> FusedAdapter:
    """The adaptation stage of vehicle ``i`` (from 0) of ``scenario``, its kind's, its
    feed-forward the hover trim under its start heading and the cable force
    ``cable_force_enu`` (3,) [N, ENU]."""
    vehicle = scenario.vehicles[i]
    return vehicle.spec.adapter(
        scenario.vehicle_adaptation[vehicle.kind],
        vehicle.params,
        float(scenario.vehicle_yaw_enu_rad[i]),
        np.asarray(cable_force_enu, dtype=float),
    )


def warm_up(loop: LoopEngine, metrics: RunMetrics | None = None) -> float:
    """Compile (or load from numba's cache) the kernels the loop (and ``metrics``) will call,
    without advancing or recording anything; returns the time it took [s]."""
    t0 = time.perf_counter()
    if metrics is not None:
        metrics.warm_up()
    tb = loop.testbed
    arrays = stack_fused_arrays([copy.deepcopy(a) for a in loop.adapters], tb)
    if arrays is not None:
        tb.step_adapted(loop.v_c.copy(), *arrays, 0, 1)
    scans = [(s.range_m, s.azimuth_rad, s.elevation_rad) for s in tb.scan()]
    if loop.controller is not None:
        # A throwaway copy: the run's controller keeps its state (filters, tracker, holds).
        copy.deepcopy(loop.controller).update(*loop.controller_inputs(scans))
    return time.perf_counter() - t0
