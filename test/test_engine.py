"""The loop engine (issue 10, item 1): its schedules, the per-period API the node graph drives
equal to the embedded run, the samples at the recording rates, the recorded filtered force,
the end of a run, and the one hold-then-hover fallback."""

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from nsb_ros.realtime import HOLD, OK, SAFE, CommandWatchdog
from nsb_transport.composition import build_loop, warm_up
from nsb_transport.engine import Schedule
from nsb_transport.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "hover_unequal_load.yaml"
RUN_S = 0.6


def _engine():
    engine = build_loop(load_scenario(SCENARIO))
    warm_up(engine)  # also takes the t = 0 scans, as every runner does
    return engine


def test_controller_schedule_is_the_first_period_at_or_after_each_tick():
    schedule = Schedule(1.0 / 60.0)
    due = [k * 0.002 for k in range(100) if schedule.due(k * 0.002)]
    assert np.allclose(due, [math.ceil(j / 60.0 / 0.002 - 1e-6) * 0.002 for j in range(12)], atol=1e-12)
    with pytest.raises(ValueError, match="period_s"):
        Schedule(0.0)


def test_period_by_period_as_the_graph_drives_it_equals_the_fused_embedded_run():
    fused = _engine()
    events = []
    fused.run(
        RUN_S, observer=lambda p: events.append((p.index, p.controller_due, p.state_sample, p.viewer_sample))
    )

    stepped = _engine()
    controller = copy.deepcopy(stepped.controller)  # as in the controller node's process
    stepped.start(RUN_S)
    periods, consumed, v_c = [], -math.inf, np.zeros((4, 4))
    while (period := stepped.begin_period()) is not None:
        periods.append(period)
        if period.controller_due:
            scans = stepped.testbed.latest_scans
            fresh = None
            if scans[0].stamp_s > consumed:
                consumed = scans[0].stamp_s
                fresh = [(s.range_m, s.azimuth_rad, s.elevation_rad) for s in scans]
            v_c, _ = controller.update(*stepped.controller_inputs(fresh))
        stepped.end_period(stepped.adapted_commands(v_c))
    periods.append(stepped.end_sample())  # the state the run ended in

    assert np.array_equal(fused.testbed.states, stepped.testbed.states)
    assert np.array_equal(fused.testbed.payload_position_enu(), stepped.testbed.payload_position_enu())
    assert len(periods) == round(RUN_S / 0.002) + 1 and stepped.testbed.time_s == pytest.approx(RUN_S)
    assert periods[-1].time_s == pytest.approx(RUN_S) and not periods[-1].controller_due
    # The fused run stops at every period where something is due, and only there (or at scans).
    due = [(p.index, p.controller_due, p.state_sample, p.viewer_sample) for p in periods]
    assert [e for e in due if any(e[1:])] == [e for e in events if any(e[1:])]


def test_samples_at_period_starts_of_each_rate_and_the_controllers_filtered_force():
    engine = _engine()
    rec = engine.record
    taken = {"state": [], "viewer": [], "marker": [], "scans": [], "controller": []}
    filtered = []

    def observe(p):
        for name in ("state", "viewer", "marker"):
            if getattr(p, f"{name}_sample"):
                taken[name].append(p.time_s)
        if p.record_scans:
            taken["scans"].append(p.scans[0].stamp_s)
        if p.status is not None:
            taken["controller"].append(p.time_s)
            assert np.array_equal(engine.cable_forces()[2], p.status.filtered_force_n)
            filtered.append(p.status.filtered_force_n)

    engine.run(RUN_S, observer=observe)
    for name, hz in (("state", rec.states_hz), ("viewer", rec.viewer_hz), ("marker", rec.markers_hz)):
        # From the start to the end, at the first period start at or after each multiple.
        expected = [
            math.ceil(j / hz / 0.002 - 1e-6) * 0.002 for j in range(math.floor(RUN_S * hz + 1e-9) + 1)
        ]
        assert np.allclose(taken[name], expected, atol=1e-12), name
    assert np.allclose(taken["scans"], np.arange(0.0, RUN_S + 1e-9, 1.0 / rec.scans_hz), atol=1e-12)
    assert len(taken["controller"]) == math.ceil(RUN_S * 60 - 1e-9)
    # The recorded filtered norm is the controller's moving average, not the raw reading.
    assert not np.array_equal(filtered[-1], engine.testbed.cable_force_norm_n())


def test_a_run_ends_one_period_after_the_update_that_ends_it():
    engine = _engine()
    engine.run(5.0, end_when=lambda status: status.t_s >= 0.1 - 1e-9)
    first_tick_after = math.ceil(6 - 1e-6) / 60.0  # 0.1 s is the 7th tick
    assert engine.testbed.time_s == pytest.approx(round(first_tick_after / 0.002) * 0.002 + 0.002, abs=1e-12)
    assert not engine.at_path_end(1e9, 0.0)  # a hover has no path end
    engine.path_length_m = 10.0
    assert (
        engine.at_path_end(9.6, 0.4) and not engine.at_path_end(9.6, 0.6) and not engine.at_path_end(9.4, 0.1)
    )


def test_the_fallback_holds_the_last_v_c_then_hovers_and_recovers():
    watchdog = CommandWatchdog(timeout_s=0.1, hold_s=1.0, start_s=0.0)
    last = np.array([1.0, -0.5, 0.2, 0.1])
    assert watchdog.update(0.05) is None and watchdog.mode == OK
    assert np.array_equal(watchdog.v_c(last), last)
    assert watchdog.update(0.102) == HOLD and np.array_equal(watchdog.v_c(last), last)
    assert watchdog.update(0.5) is None
    assert watchdog.update(1.11) == SAFE and np.array_equal(watchdog.v_c(last), np.zeros(4))
    watchdog.fresh(1.2)
    assert watchdog.update(1.21) == OK and np.array_equal(watchdog.v_c(last), last)
    with pytest.raises(ValueError, match="timeout_s"):
        CommandWatchdog(0.0, 1.0, 0.0)
