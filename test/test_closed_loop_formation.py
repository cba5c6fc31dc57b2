"""Closed loop on the physics testbed: four X-Cell helicopters carrying the Table I payload,
commanded by the null-space controller through their adaptation stages (issue: controller)."""

import math

import numpy as np
import pytest

from nsb_transport import frames
from nsb_transport.cables.load_stiffness import load_stiffness
from nsb_transport.control import ControllerParams, Formation, LoadShares, NsbController
from nsb_transport.engine import LoopEngine
from nsb_transport.paths import LinePath
from nsb_transport.sim.testbed import Testbed
from nsb_transport.vehicles.xcell60.adaptation import XCellAdaptation
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.vehicles.xcell60.trim import hover_trim

RHO_CHANGE_S = 25.0
RUN_S = 60.0
UNEQUAL = np.array([0.4, 0.2, 0.2, 0.2])


def _shares(t_s: float) -> np.ndarray:
    return np.full(4, 0.25) if t_s < RHO_CHANGE_S else UNEQUAL


@pytest.fixture(scope="module")
def hover_run():
    formation = Formation.regular_polygon(4, 4.0, math.pi / 4)
    start = np.column_stack((formation.offsets_m(0.0), np.full(4, 14.0)))
    start[:, 2] += np.array([0.03, -0.02, 0.0, -0.01])  # start off the even share
    testbed = Testbed.hovering(start)
    payload = testbed.payload_position_enu()
    # A 1 m line: the payload creeps to its end and the formation then hovers there.
    path = LinePath(payload, payload + np.array([1.0, 0.0, 0.0]))
    params = ControllerParams()
    stiffness = load_stiffness(start)  # S_i of (7), as the composition gives it
    controller = NsbController(
        params, 4, path, formation, LoadShares(_shares, 4), load_stiffness_n_m=stiffness
    )
    adapters = [
        XCellAdaptation(trim=hover_trim(XCellParams(), load_force_ned=frames.enu_to_ned(f)))
        for f in testbed.cable_force_enu
    ]
    loop = LoopEngine(testbed, adapters, controller=controller)
    log = {"t": [], "shares": [], "formation": [], "distance": []}

    def observe(tick):
        if tick.status is not None:
            log["t"].append(tick.time_s)
            log["shares"].append(tick.status.measured_shares)
            log["formation"].append(tick.status.formation_error_m)
            log["distance"].append(tick.status.pair_distance_m.min())

    loop.run(RUN_S, observer=observe)
    return params, {k: np.array(v) for k, v in log.items()}


def _window(log, start_s, end_s):
    return (log["t"] >= start_s) & (log["t"] < end_s)


def test_load_shares_converge_to_even_split(hover_run):
    _, log = hover_run
    steady = _window(log, 15.0, RHO_CHANGE_S)
    assert np.abs(log["shares"][steady] - 0.25).max() < 0.02


def test_load_shares_follow_an_unequal_split(hover_run):
    _, log = hover_run
    steady = _window(log, RHO_CHANGE_S + 20.0, RUN_S)
    assert np.abs(log["shares"][steady] - UNEQUAL).max() < 0.02


def test_formation_holds_its_square_and_distance_stays_above_d_min(hover_run):
    params, log = hover_run
    assert log["formation"][_window(log, 10.0, RUN_S)].max() < 0.1
    assert log["distance"].min() > params.distance_min_m


class _PlainAdapter:
    """Delegates to an XCellAdaptation but is not one, so the loop takes its per-tick path."""

    command_size = 5

    def __init__(self, inner: XCellAdaptation) -> None:
        self.inner = inner

    def reset(self, state) -> None:
        self.inner.reset(state)

    def update(self, v_c, state, dt_s):
        return self.inner.update(v_c, state, dt_s)


def test_fused_adaptation_kernel_equals_the_per_vehicle_adapters():
    """The embedded fast path (adaptation inside the physics kernel) and one adapter object per
    vehicle (as the adaptation nodes run it) give the same numbers."""
    formation = Formation.regular_polygon(4, 4.0, math.pi / 4)
    start = np.column_stack((formation.offsets_m(0.0), np.full(4, 14.0)))
    runs = []
    for wrap in (False, True):
        testbed = Testbed.hovering(start)
        payload = testbed.payload_position_enu()
        path = LinePath(payload, payload + np.array([5.0, 1.0, 0.5]))
        controller = NsbController(ControllerParams(), 4, path, formation, LoadShares.even(4))
        adapters = [
            XCellAdaptation(trim=hover_trim(XCellParams(), load_force_ned=frames.enu_to_ned(f)))
            for f in testbed.cable_force_enu
        ]
        if wrap:
            adapters = [_PlainAdapter(a) for a in adapters]
        # Ended by a controller status (as at the end of a path): one adaptation period after
        # the update at t = 1 s (a controller tick: 60/60 s), in both forms.
        loop = LoopEngine(testbed, adapters, controller=controller)
        loop.run(1.5, sample_period_s=0.01, end_when=lambda status: status.t_s >= 1.0 - 1e-9)
        assert testbed.time_s == pytest.approx(1.002, abs=1e-12)
        runs.append((testbed.states.copy(), testbed.payload_position_enu()))
    assert np.abs(runs[0][0] - runs[1][0]).max() < 1e-9
    assert np.abs(runs[0][1] - runs[1][1]).max() < 1e-9


def test_segments_end_at_the_controller_tick_despite_accumulated_rounding():
    from nsb_transport.sim.closed_loop import ticks_until

    # After ~8000 controller periods of 1/60 s the accumulated next tick is ~3e-10 s late.
    next_tick = 0.0
    for _ in range(8283):
        next_tick += 1.0 / 60.0
    assert 0.0 < next_tick - 138.05 < 1e-9
    assert ticks_until(138.04, next_tick, 0.002) == 5  # to 138.05, not 138.052
    assert ticks_until(138.04, 138.05, 0.002) == 5
    assert ticks_until(138.04, 138.0509, 0.002) == 6
    assert ticks_until(1.0, 1.0, 0.002) == 1
