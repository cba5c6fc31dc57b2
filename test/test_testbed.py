"""The coupled testbed: helicopters, cables, payload, wind and LiDAR stepped together."""

import math

import numpy as np
import pytest

from nsb_transport.bench import BENCH_PAYLOAD_KG, bench_testbed, regular_polygon
from nsb_transport.cables.cable_params import CableParams, CableSystemParams
from nsb_transport.sensors.lidar import LidarParams
from nsb_transport.sim.testbed import SimulationDivergedError, Testbed, TestbedParams, max_link_stretch
from nsb_transport.vehicles.xcell60 import dynamics_kernel as xk
from nsb_transport.wind import ConstantWind
from nsb_transport.world import Box, World

G = 9.7917


@pytest.fixture(scope="module")
def square_testbed():
    return Testbed.hovering(regular_polygon(4, 4.0, 15.0))


def test_trimmed_formation_shares_the_weight_evenly(square_testbed):
    tb = square_testbed
    weight_n = tb.total_mass_kg() * G
    forces = tb.cable_force_enu
    # Every vehicle carries a quarter of payload + cables (vertical part of F_i) within 1 %.
    assert np.allclose(-forces[:, 2], weight_n / 4.0, rtol=0.01)
    # The readings add up to the whole weight, pointing straight down.
    total = forces.sum(axis=0)
    assert math.isclose(-total[2], weight_n, rel_tol=1e-3)
    assert np.hypot(total[0], total[1]) < 1e-3 * weight_n
    # The payload hangs under the formation's centre, about a cable length below the joints.
    payload = tb.payload_position_enu()
    assert np.hypot(payload[0], payload[1]) < 0.05
    depth = tb.joint_position_enu()[:, 2].mean() - payload[2]
    radius = 2.0 * math.sqrt(2.0)
    # 40 links stretched by the tension / 10000 N/m each (the first link's tension, the largest).
    length = 6.0 + 40 * np.linalg.norm(forces, axis=1).mean() / 10000.0
    assert math.isclose(depth, math.sqrt(length**2 - radius**2), rel_tol=2e-3)


def test_coupled_hover_at_trim_stays_put_for_two_seconds():
    tb = Testbed.hovering(regular_polygon(4, 4.0, 15.0))
    start = tb.position_enu().copy()
    payload_start = tb.payload_position_enu()
    tb.step(n_steps=2000)
    assert math.isclose(tb.time_s, 2.0, abs_tol=1e-12)
    # Trim + static equilibrium: nothing moves by more than a few centimetres.
    assert np.abs(tb.position_enu() - start).max() < 0.05
    assert np.linalg.norm(tb.payload_position_enu() - payload_start) < 0.05
    assert np.allclose(tb.rotor_speed_rad_s(), 167.0, atol=0.5)
    assert max_link_stretch(tb) < 1.01


@pytest.mark.parametrize("kind", ["xcell60", "quadrotor"])
def test_benchmark_fleet_of_each_kind_hovers_with_its_payload(kind):
    tb = bench_testbed(4, 10, kind)
    assert {v.kind for v in tb.vehicles} == {kind}
    assert tb.cables.params.payload.mass_kg == BENCH_PAYLOAD_KG[kind]
    start, payload_start = tb.position_enu(), tb.payload_position_enu()
    tb.step(n_steps=500)
    # Each kind's trim carries its payload: after 0.5 s nothing has moved by a centimetre.
    assert np.abs(tb.position_enu() - start).max() < 0.01
    assert np.linalg.norm(tb.payload_position_enu() - payload_start) < 0.01


def test_world_frame_accessors_agree_with_the_model_state():
    tb = Testbed.hovering(np.array([[3.0, -2.0, 10.0]]), np.array([0.7]), carry_payload=False)
    assert np.allclose(tb.position_enu(), [[3.0, -2.0, 10.0]])
    assert np.allclose(tb.yaw_enu(), [0.7], atol=1e-9)
    # Joint 0.2 m below the c.g. (level within the few degrees of trim roll).
    joint = tb.joint_position_enu()[0]
    assert math.isclose(np.linalg.norm(joint - tb.position_enu()[0]), 0.2, rel_tol=1e-9)
    assert joint[2] < 10.0 - 0.19
    # The ENU attitude quaternion has the same heading.
    q = tb.attitude_enu()[0]
    yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    assert math.isclose(yaw, 0.7, abs_tol=1e-9)


def test_wind_drags_the_payload_downwind():
    wind = ConstantWind.toward((-1.0, -1.0, 0.0), 8.5, start_s=0.0)
    tb = Testbed.hovering(regular_polygon(4, 4.0, 15.0), wind=wind)
    payload_start = tb.payload_position_enu()
    tb.step(n_steps=1500)
    moved = tb.payload_position_enu() - payload_start
    assert moved[0] < -0.05 and moved[1] < -0.05
    # The helicopters feel the wind too: they drift downwind at held trim commands.
    assert np.all(tb.velocity_enu()[:, 0] < 0.0) and np.all(tb.velocity_enu()[:, 1] < 0.0)


def test_lidar_scans_at_its_rate_and_sees_an_obstacle():
    world = World((Box((12.0, 0.0, 15.0), (2.0, 20.0, 30.0)),))
    tb = Testbed.hovering(regular_polygon(4, 4.0, 15.0), world=world, lidar=LidarParams(rate_hz=10.0))
    stamps = []
    for _ in range(150):  # 0.3 s in 2 ms steps
        tb.step(n_steps=2)
        if tb.latest_scans and (not stamps or tb.latest_scans[0].stamp_s != stamps[-1]):
            stamps.append(tb.latest_scans[0].stamp_s)
    assert np.allclose(np.diff(stamps), 0.1, atol=0.0021)
    scan = tb.latest_scans[0]
    hits = scan.points_enu()[scan.target == 1]
    # The wall's near face is at x = 11 m.
    assert hits.shape[0] > 0 and np.allclose(hits[:, 0], 11.0, atol=1e-6)


def test_runaway_stops_with_the_vehicle_named():
    tb = Testbed.hovering(regular_polygon(2, 4.0, 15.0), carry_payload=False)
    cmd = tb.servo_cmd.copy()
    cmd[1, xk.C_LAT_CYCLIC] = 0.096  # full lateral cyclic on vehicle 2: it rolls over
    with pytest.raises(SimulationDivergedError) as err:
        tb.step(cmd, n_steps=20000)
    assert err.value.vehicle == 2
    assert "vehicle 2" in str(err.value)
    assert err.value.time_s < 20.0


def test_non_finite_command_is_rejected():
    tb = Testbed.hovering(regular_polygon(2, 4.0, 15.0), carry_payload=False)
    cmd = tb.servo_cmd.copy()
    cmd[0, 0] = math.nan
    with pytest.raises(ValueError, match="servo_cmd"):
        tb.step(cmd)


def test_any_number_of_vehicles_and_masses():
    for n, masses in ((1, 10), (3, 5), (8, 39)):
        radius = 2.0 * math.sqrt(2.0)
        side = 2.0 * radius * math.sin(math.pi / n) if n > 1 else 0.0
        tb = Testbed.hovering(
            regular_polygon(n, side, 15.0), cables=CableSystemParams(cable=CableParams(n_masses=masses))
        )
        tb.step(n_steps=200)
        weight = tb.total_mass_kg() * G
        assert math.isclose(-tb.cable_force_enu[:, 2].sum(), weight, rel_tol=0.02)


def test_bad_testbed_parameters_are_rejected():
    with pytest.raises(ValueError, match="physics_step_s"):
        TestbedParams(physics_step_s=0.0)
    with pytest.raises(ValueError, match="vehicle_pos_enu"):
        Testbed.hovering(np.zeros((2, 2)))


def test_cable_health_names_the_cause_and_the_cable():
    from nsb_transport.sim import testbed_kernel as tk

    anchors = np.array([[0.0, 0.0, 10.0], [2.0, 0.0, 10.0], [4.0, 0.0, 10.0]])
    masses = np.array([[[a[0], 0.0, 10.0 - 0.15 * (m + 1)] for m in range(4)] for a in anchors])
    payload = np.array([2.0, 0.0, 9.0])

    def health(mass_pos=masses, payload_pos=payload):
        # links of 0.15 m, up to 10 x their rest length (the payload link is long but allowed)
        return tk.cable_health(anchors, mass_pos, payload_pos, 0.15, 20.0)

    assert health() == (tk.HEALTH_OK, -1)
    stretched = masses.copy()
    stretched[2, 1, 2] -= 4.0
    assert health(stretched) == (tk.HEALTH_CABLE_STRETCH, 2)
    for bad in (math.nan, math.inf):
        broken = masses.copy()
        broken[1, 3, 0] = bad
        assert health(broken) == (tk.HEALTH_CABLE_NOT_FINITE, 1)
        assert health(masses, np.array([2.0, bad, 9.0])) == (tk.HEALTH_PAYLOAD_NOT_FINITE, -1)
