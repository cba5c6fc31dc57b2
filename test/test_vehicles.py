"""The vehicle interface (issue 10, items 3 and 6): kinds behind one interface, mixed fleets in
one testbed with the fused loop of their kinds, and scenarios that choose the kind."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from nsb_transport import frames
from nsb_transport.analysis.metrics import CHECK_FAILED, CHECK_PASSED
from nsb_transport.cables.cable_params import CableSystemParams, PayloadParams
from nsb_transport.composition import build_loop
from nsb_transport.engine import LoopEngine
from nsb_transport.runner import run_scenario
from nsb_transport.scenario import ScenarioError, load_scenario
from nsb_transport.sim.fused import fused_loop, kinds_in_order
from nsb_transport.sim.testbed import Testbed
from nsb_transport.sweep.family import load_family
from nsb_transport.sweep.sampling import build_sample
from nsb_transport.vehicles.fleet import Vehicle
from nsb_transport.vehicles.kind import FusedAdapter, VehicleKind
from nsb_transport.vehicles.quadrotor import dynamics_kernel as qk
from nsb_transport.vehicles.quadrotor.adaptation import QuadrotorAdaptationParams
from nsb_transport.vehicles.quadrotor.params import QuadrotorParams
from nsb_transport.vehicles.registry import KIND_MODULES, vehicle_kind
from nsb_transport.vehicles.xcell60 import dynamics_kernel as xk

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
ACTUATOR_MSG = (
    Path(__file__).resolve().parents[1] / "msg_defs" / "nsb_transport_msgs" / "msg" / "ActuatorCommand.msg"
).read_text()
MIXED = [Vehicle("xcell60"), Vehicle("xcell60"), Vehicle("quadrotor"), Vehicle("quadrotor")]
SQUARE = np.array([[2.0, 2.0, 15.0], [-2.0, 2.0, 15.0], [-2.0, -2.0, 15.0], [2.0, -2.0, 15.0]])
# The X500s' joints hang 0.1 m under their c.g., the X-Cells' 0.2 m: all four joints level.
MIXED_SQUARE = SQUARE - np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.1]])
LIGHT_PAYLOAD = CableSystemParams(payload=PayloadParams(mass_kg=2.0))


def test_every_registered_kind_implements_the_interface():
    for name in KIND_MODULES:
        kind = vehicle_kind(name)
        assert isinstance(kind, VehicleKind) and kind.name == name
        params = kind.params_type()
        state, cmd = kind.hover(params, np.array([1.0, 2.0, 10.0]), 0.3, np.array([0.0, 0.0, -5.0]))
        assert state.shape == (kind.state_size,) and cmd.shape == (kind.command_size,)
        # Its actuator commands are named, one name a command, each named in ActuatorCommand.msg.
        assert len(kind.command_names) == kind.command_size == len(set(kind.command_names))
        assert all(name in ACTUATOR_MSG for name in (kind.name, *kind.command_names))
        adapter = kind.adapter(kind.adaptation_params_type(), params, 0.3, np.array([0.0, 0.0, -5.0]))
        assert isinstance(adapter, FusedAdapter) and adapter.kind == name
        observed = kind.vehicle_state(state)
        assert observed.position_m == pytest.approx((1.0, 2.0, 10.0), abs=1e-12)
        assert observed.yaw_rad == pytest.approx(0.3, abs=1e-9)
    with pytest.raises(ValueError, match="unknown vehicle type 'blimp'"):
        vehicle_kind("blimp")


def test_the_fused_loop_is_chosen_for_the_kinds_of_the_fleet():
    assert kinds_in_order(["quadrotor", "xcell60", "quadrotor"]) == ("xcell60", "quadrotor")
    xcells = Testbed.hovering(SQUARE[:2], carry_payload=False, lidar=None)
    mixed = Testbed.hovering(SQUARE[1:3], vehicles=MIXED[1:3], carry_payload=False, lidar=None)
    assert xcells.fleet.loop.KINDS == ("xcell60",) and mixed.fleet.loop.KINDS == ("xcell60", "quadrotor")
    assert mixed.fleet.kind_index.tolist() == [0, 1]
    assert xcells.fleet.loop is fused_loop(("xcell60",))  # one module per kind set and process


def _thrust_n(testbed: Testbed) -> np.ndarray:
    """Each vehicle's rotor thrust [N] at its state and commands (the X-Cell's main rotor, the
    quadrotor's four rotors), from its own kernel's outputs."""
    thrust = []
    for i, vehicle in enumerate(testbed.vehicles):
        load_ned = frames.enu_to_ned(testbed.cable_force_enu[i])
        p = vehicle.params.kernel()
        if vehicle.kind == "xcell60":
            out = xk.outputs(testbed.states[i], testbed.servo_cmd[i], np.zeros(3), load_ned, p)
            thrust.append(out[xk.O_THRUST_N])
        else:
            state = testbed.states[i, : qk.STATE_SIZE]
            out = qk.outputs(state, testbed.servo_cmd[i, : qk.CMD_SIZE], np.zeros(3), load_ned, p)
            thrust.append(out[qk.O_ROTOR_THRUST_N : qk.O_ROTOR_THRUST_N + 4].sum())
    return np.array(thrust)


def test_a_mixed_fleet_hovers_each_thrust_carrying_its_share():
    """Two X-Cells and two X500s hold a 2 kg payload for 2 s, each with its own adaptation stage
    inside the fused loop: every vehicle stays put, and each one's thrust is its weight plus the
    pull of its cable (within the tilt's cosine and the X-Cell's tail and fuselage forces)."""
    testbed = Testbed.hovering(MIXED_SQUARE, vehicles=MIXED, cables=LIGHT_PAYLOAD, lidar=None)
    start = testbed.position_enu()
    assert testbed.states.shape == (4, xk.STATE_SIZE) and testbed.servo_cmd.shape == (4, xk.CMD_SIZE)
    assert not testbed.states[2:, qk.STATE_SIZE :].any()  # a quadrotor's row is zero past its state
    adapters = [
        v.spec.adapter(v.spec.adaptation_params_type(), v.params, 0.0, testbed.cable_force_enu[i])
        for i, v in enumerate(MIXED)
    ]
    loop = LoopEngine(testbed, adapters, velocity_source=lambda t, tb: np.zeros((4, 4)))
    loop.run(2.0)
    assert np.max(np.linalg.norm(testbed.position_enu() - start, axis=1)) < 0.02
    weight_n = np.array([v.params.mass_kg * v.params.gravity_m_s2 for v in MIXED])
    pull_n = -testbed.cable_force_enu[:, 2]  # the cable pulls each joint down
    # The thrust holds the weight and the whole cable force (inward as well as down).
    held_n = np.linalg.norm(testbed.cable_force_enu - np.column_stack((np.zeros((4, 2)), weight_n)), axis=1)
    share = pull_n / pull_n.sum()
    carried = (payload := LIGHT_PAYLOAD.payload.mass_kg + 4 * LIGHT_PAYLOAD.cable.mass_kg) * 9.7917
    assert pull_n.sum() == pytest.approx(carried, rel=0.01), payload
    assert share == pytest.approx(np.full(4, 0.25), abs=0.002)  # level joints on a square share alike
    thrust = _thrust_n(testbed)
    assert thrust[2:] == pytest.approx(held_n[2:], rel=0.002)
    assert thrust[:2] == pytest.approx(held_n[:2], rel=0.03)
    # The X-Cell needs ~4x the quadrotor's thrust: each kind's own model is flown.
    assert thrust[0] > 3.0 * thrust[2]


def test_the_fused_loop_and_per_period_adapters_agree_on_a_mixed_fleet():
    """The fused run (adaptation inside the generated kernel) and the per-period path (each
    adapter called from Python, then ``Testbed.step``) give the same states bit for bit."""
    runs = []
    v_c = np.tile([0.5, -0.3, 0.2, 0.1], (4, 1))
    for fused in (True, False):
        testbed = Testbed.hovering(SQUARE, vehicles=MIXED, cables=LIGHT_PAYLOAD, lidar=None)
        adapters = [
            v.spec.adapter(v.spec.adaptation_params_type(), v.params, 0.0, testbed.cable_force_enu[i])
            for i, v in enumerate(MIXED)
        ]
        loop = LoopEngine(testbed, adapters, velocity_source=lambda t, tb: v_c)
        if fused:
            loop.run(0.5)
        else:
            loop.start(0.5)
            while loop.begin_period() is not None:
                loop.end_period(loop.adapted_commands(v_c))
        runs.append(testbed.states.copy())
    assert np.array_equal(runs[0], runs[1])


def _scenario_file(tmp_path: Path, name: str, **changes) -> Path:
    data = yaml.safe_load((SCENARIOS / "paper_quadrotors.yaml").read_text())
    data.update(changes)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_vehicles_type_sets_each_vehicles_kind_and_rejects_what_is_wrong(tmp_path):
    mixed = load_scenario(
        _scenario_file(tmp_path, "mixed", vehicles={"count": 4, "type": ["xcell60", "quadrotor"] * 2})
    )
    assert [v.kind for v in mixed.vehicles] == ["xcell60", "quadrotor", "xcell60", "quadrotor"]
    # Each c.g. its own joint offset above the cable's reach (X-Cell 0.2 m, X500 0.1 m).
    assert mixed.vehicle_pos_enu[0, 2] - mixed.vehicle_pos_enu[1, 2] == pytest.approx(0.1)
    cases = {
        "blimp": ({"count": 4, "type": "blimp"}, "vehicles.type", "must be one of xcell60, quadrotor"),
        "three": ({"count": 4, "type": ["quadrotor"] * 3}, "vehicles.type", "3 types for count 4"),
        "item": ({"count": 4, "type": ["quadrotor"] * 3 + [7]}, "vehicles.type[3]", "got 7"),
    }
    for name, (vehicles, key, problem) in cases.items():
        with pytest.raises(ScenarioError) as info:
            load_scenario(_scenario_file(tmp_path, name, vehicles=vehicles))
        assert info.value.key == key and problem in info.value.problem
    with pytest.raises(ScenarioError) as info:  # a section that would change nothing
        load_scenario(_scenario_file(tmp_path, "unused", helicopter={"mass_kg": 9.0}))
    assert info.value.key == "helicopter" and "has none" in info.value.problem
    with pytest.raises(ScenarioError) as info:  # the X-Cells' payload is beyond four X500s
        load_scenario(_scenario_file(tmp_path, "heavy", payload={"mass": 4.5, "edge": 0.25}))
    assert info.value.key == "payload.mass" and "26.3 N its kind (quadrotor) may use" in info.value.problem


def test_a_quadrotor_section_changes_the_quadrotors_it_sets(tmp_path):
    lighter = load_scenario(_scenario_file(tmp_path, "lighter", quadrotor={"base_mass_kg": 1.9}))
    loop = build_loop(lighter)
    assert all(v.params.base_mass_kg == 1.9 for v in lighter.vehicles)
    assert loop.testbed.vehicles[0].params.mass_kg == pytest.approx(1.9 + 4 * 0.016077)
    from nsb_transport.vehicles.quadrotor import adaptation_kernel as qak

    assert loop.adapters[0].constants[qak.K_MASS] == pytest.approx(1.9 + 4 * 0.016077)


def _checks(summary: dict) -> dict[str, str]:
    return {name: check["status"] for name, check in summary["checks"].items()}


def test_a_mixed_fleet_carries_a_payload_along_a_line(tmp_path):
    """Two X-Cells and two X500s carry 3 kg 30 m along a line; the X500s take the smaller shares
    their thrust allows. Every check the run has something to judge passes."""
    scenario = {
        "name": "mixed_line",
        "vehicles": {"count": 4, "type": ["xcell60", "xcell60", "quadrotor", "quadrotor"], "yaw": 0.0},
        "formation": {"side": 4.0, "orientation": 45.0},
        "rho": [0.35, 0.35, 0.15, 0.15],
        "payload": {"mass": 3.0},
        "cable": {"length": 6.0, "masses": 10},
        "path": {"type": "line", "start": [0.0, 0.0, 8.0], "end": [30.0, 0.0, 8.0], "nu_max": 1.5},
        "lidar": {"vehicle_radius_m": 0.8},
    }
    path = tmp_path / "mixed_line.yaml"
    path.write_text(yaml.safe_dump(scenario))
    result = run_scenario(load_scenario(path), tmp_path / "run", plot=False, record=False)
    checks = _checks(result.summary)
    assert result.complete and result.error is None
    assert checks["path_completed"] == CHECK_PASSED
    assert CHECK_FAILED not in checks.values(), checks


def test_the_quadrotor_fleet_flies_the_paper_path_and_its_checks_hold(tmp_path):
    """paper_quadrotors.yaml over its first 60 s (the start and the first lobe, up to the wall):
    every check that judges the flight passes; the path is not finished in 60 s, so
    ``path_completed`` alone fails, and the payload has come as far as nu_max allows."""
    path = _scenario_file(tmp_path, "paper_quadrotors_60s", duration=60.0)
    result = run_scenario(load_scenario(path), tmp_path / "run", plot=False, record=False)
    checks = _checks(result.summary)
    assert result.error is None and result.complete
    assert [name for name, status in checks.items() if status == CHECK_FAILED] == ["path_completed"]
    assert checks["path_rms_outside_zones"] == CHECK_PASSED
    assert checks["formation_rms"] == CHECK_PASSED
    assert checks["zero_contacts"] == CHECK_PASSED and checks["distance_respected"] == CHECK_PASSED
    length_m = load_scenario(path).path.length_m
    assert result.summary["path_progress"] * length_m > 0.8 * 2.5 * 50.0  # nu_max after ~10 s


def test_a_sweep_family_draws_quadrotor_fleets_and_scales_their_gains(tmp_path):
    """A family on a quadrotor base keeps the kind through its fleet generator, and
    ``generate.gains`` scales the quadrotor sections' fields."""
    family = {
        "name": "quads",
        "seed": 3,
        "samples": 2,
        "base": {
            "vehicles": {"count": 3, "type": "quadrotor"},
            "payload": {"mass": 1.0},
            "cable": {"length": 5.0, "masses": 10},
            "path": {"type": "line", "start": [0.0, 0.0, 10.0], "end": [20.0, 0.0, 10.0]},
        },
        "generate": {
            "fleet": {"count": {"choice": [3, 4]}},
            "gains": {"quadrotor_adaptation.speed_kp_per_s": 1.5, "quadrotor.motor_time_constant_up_s": 0.8},
        },
    }
    path = tmp_path / "family.yaml"
    path.write_text(yaml.safe_dump(family))
    for k in range(2):
        sample = build_sample(load_family(path), k)
        sample_file = tmp_path / f"s{k}.yaml"
        sample_file.write_text(yaml.safe_dump(sample.scenario))
        loaded = load_scenario(sample_file)
        assert {v.kind for v in loaded.vehicles} == {"quadrotor"}
        gain = loaded.vehicle_adaptation["quadrotor"].speed_kp_per_s
        tau = loaded.vehicles[0].params.motor_time_constant_up_s
        assert gain == pytest.approx(1.5 * QuadrotorAdaptationParams().speed_kp_per_s)
        assert tau == pytest.approx(0.8 * QuadrotorParams().motor_time_constant_up_s)
        assert sample.parameters["gains.quadrotor.motor_time_constant_up_s"] == 0.8


def test_the_set_up_warm_step_compiles_every_kind():
    from nsb_transport.warm import WARM_SCENARIOS

    root = SCENARIOS.parent
    warmed = {v.kind for path in WARM_SCENARIOS for v in load_scenario(root / path).vehicles}
    assert warmed == set(KIND_MODULES)


def test_the_fused_loop_changes_with_any_kernel_it_compiles_in(tmp_path):
    import shutil

    from nsb_transport.sim.fused import (
        KERNEL_SOURCE_FOLDERS,
        PACKAGE_DIR,
        fused_source,
        kernel_sources_digest,
    )

    assert kernel_sources_digest() in fused_source(("xcell60",))
    copy = tmp_path / "nsb_transport"
    copy.mkdir()
    shutil.copy(PACKAGE_DIR / "frames.py", copy)
    for folder in KERNEL_SOURCE_FOLDERS:
        shutil.copytree(PACKAGE_DIR / folder, copy / folder, ignore=shutil.ignore_patterns("__pycache__"))
    assert kernel_sources_digest(copy) == kernel_sources_digest()
    kernel = copy / "cables" / "cable_kernel.py"
    kernel.write_text(kernel.read_text() + "\n# changed\n")
    assert kernel_sources_digest(copy) != kernel_sources_digest()
