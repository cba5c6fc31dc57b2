"""The scenario schema: what a loaded scenario file gives the runner.

A scenario file (YAML, reference in ``scenarios/README.md``) is turned by
``nsb_transport.scenario.loader.load_scenario`` into a frozen ``Scenario``: ready library objects
(paths, formation, load shares, parameter sets, world, wind) plus the few things that are not
library objects (recording rates, the times the objectives change). World frame ENU [m],
headings from +x counter-clockwise [rad], times [s]. Angles in the YAML file are in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nsb_transport.cables.cable_params import CableSystemParams
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.control.objectives import Formation, LoadShares
from nsb_transport.paths.paths import Path
from nsb_transport.sensors.lidar import LidarParams
from nsb_transport.sim.closed_loop import LoopRates
from nsb_transport.sim.testbed import TestbedParams
from nsb_transport.vehicles.fleet import Vehicle
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.wind.wind import WindModel
from nsb_transport.world.obstacles import World

END_OF_PATH_TIME_FACTOR = 1.5
"""``duration: end_of_path`` bounds the run at path length / nu_max times this factor [-] ..."""
END_OF_PATH_MARGIN_S = 30.0
"""... plus this margin [s]; the run itself ends when the payload reaches the end of the path."""
FORMATION_RAMP_S = 10.0
"""Default blend time of a formation change [s] (a step would demand an unbounded rate)."""
RHO_RAMP_S = 0.0
"""Default blend time of a load-share change [s] (0: a step, which (7) takes through a tanh)."""
HOVER_LINE_LENGTH_M = 0.01
"""A ``hover`` path is a line this long [m] from the hover point along the heading: the line gives
the heading, and the controller's end slow-down holds the payload at its end."""


def blend_weight(t_s: float, start_s: float, ramp_s: float) -> tuple[float, float]:
    """Smooth step from 0 to 1 over [start_s, start_s + ramp_s] [s]: (w, dw/dt [1/s]),
    w = (1 - cos(pi u)) / 2 with u the elapsed fraction; ramp_s = 0 gives a step at start_s."""
    if t_s < start_s:
        return 0.0, 0.0
    if ramp_s <= 0.0 or t_s >= start_s + ramp_s:
        return 1.0, 0.0
    u = (t_s - start_s) / ramp_s
    return 0.5 * (1.0 - math.cos(math.pi * u)), 0.5 * math.pi * math.sin(math.pi * u) / ramp_s


@dataclass(frozen=True, eq=False)
class TimedChange:
    """A value that becomes ``value`` from ``at_s`` [s], blended over ``ramp_s`` [s]."""

    at_s: float
    ramp_s: float
    value: np.ndarray


class TimedValue:
    """Piecewise-constant array with smooth blends: ``initial`` until the first change, then each
    change of ``changes`` (sorted, non-overlapping ramps) in turn. Linear blends keep zero means
    (formation offsets) and unit sums (load shares). Picklable, unlike a closure."""

    def __init__(self, initial: np.ndarray, changes: tuple[TimedChange, ...] = ()) -> None:
        self.initial = np.array(initial, dtype=float)
        self.changes = changes

    def value_and_rate(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The value and its time derivative [unit/s] at t_s [s]."""
        value = self.initial
        rate = np.zeros_like(self.initial)
        for change in self.changes:
            w, dw = blend_weight(t_s, change.at_s, change.ramp_s)
            if w == 0.0:
                break
            rate = dw * (change.value - value) + (1.0 - w) * rate
            value = value + w * (change.value - value)
        return value, rate

    def __call__(self, t_s: float) -> np.ndarray:
        return self.value_and_rate(t_s)[0].copy()

    def rate(self, t_s: float) -> np.ndarray:
        """Time derivative of the value at t_s [s] (unit/s)."""
        return self.value_and_rate(t_s)[1]

    def transitions_s(self) -> tuple[tuple[float, float], ...]:
        """(start, end) [s] of every change (end = start for a step)."""
        return tuple((c.at_s, c.at_s + c.ramp_s) for c in self.changes)


@dataclass(frozen=True)
class RecordRates:
    """What the bag records, and how often [Hz]: compact vehicle states, the payload state,
    cable-force readings and servo commands at ``states_hz``; the standard nav_msgs/Odometry and
    geometry_msgs/WrenchStamped copies for viewers (Foxglove, RViz) at ``viewer_hz``; LiDAR
    scans (at most the LiDAR rate); visualisation markers of cables and payload at ``markers_hz``;
    the static scene (path, obstacles, vehicle bodies, /tf_static) again at the first marker
    sample at or after each multiple of 1 / ``scene_hz`` (default every 2 s), so that a viewer
    seeking in the bag finds it. The transforms (/tf) go with the viewer copies and every new
    scan. v_c and the controller status are recorded at every controller update
    (``controller.rate_hz``)."""

    states_hz: float = 50.0
    viewer_hz: float = 20.0
    scans_hz: float = 10.0
    markers_hz: float = 5.0
    scene_hz: float = 0.5

    def __post_init__(self) -> None:
        for name in ("states_hz", "viewer_hz", "scans_hz", "markers_hz", "scene_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0 [Hz], got {value!r}")


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario, ready to run.

    name: scenario name (the file's ``name``, default its stem). source: the file it came from.
    duration_s: run length bound [s]; with ``ends_at_path_end`` the run
        stops earlier, when the payload reaches the end of the (open) path.
    vehicle_pos_enu (n, 3) [m, ENU]: initial helicopter centres of gravity.
    vehicle_yaw_enu_rad (n,) [rad]: initial headings.
    payload_start_enu (3,) [m, ENU]: nominal initial payload position (the path start for a
        ``start_formation``); the testbed's hanging equilibrium sets the exact one.
    cables: cable, payload and air/ground parameters. heli: X-Cell parameters (every X-Cell).
    world: ground and obstacles; obstacle_names (len = obstacles): labels for figures/metrics.
    lidar: LiDAR parameters. wind: wind model (``velocity_enu(t)``); wind_onsets_s: start
        times [s] of the constant wind and of each gust, for marking wind zones.
    path: reference path xi*(s); path_type: its YAML ``type``.
    formation: desired x-y offsets (n, 2) [m] (time-varying when the file has changes).
    load_shares: desired rho (n,) (time-varying likewise).
    transitions_s: (start, end) [s] of every formation and load-share change, sorted, so
        metrics can skip them when judging steady segments.
    controller: controller parameters, ``speed_max_m_s`` = the path's nu_max [m/s].
    adaptation: the X-Cell adaptation-stage parameters (``XCellAdaptationParams``).
    testbed: integration and safety settings (its ``physics_step_s`` is the physics rate).
    rates: adaptation and controller rates [Hz] (``adaptation.rate_hz``, ``controller.rate_hz``).
    record: recording rates.
    raw: the file's mapping as loaded (for summary.json).
    vehicles: the fleet (``vehicles.type``): each vehicle's kind and model parameters (default:
        n X-Cells with ``heli``).
    vehicle_adaptation: kind name -> its adaptation-stage parameters (default: the X-Cell's
        ``adaptation``), for every kind of the fleet.
    """

    name: str
    source: str
    duration_s: float
    ends_at_path_end: bool
    vehicle_pos_enu: np.ndarray
    vehicle_yaw_enu_rad: np.ndarray
    payload_start_enu: np.ndarray
    cables: CableSystemParams
    heli: XCellParams
    world: World
    obstacle_names: tuple[str, ...]
    lidar: LidarParams
    wind: WindModel
    wind_onsets_s: tuple[float, ...]
    path: Path
    path_type: str
    formation: Formation
    load_shares: LoadShares
    transitions_s: tuple[tuple[float, float], ...]
    controller: ControllerParams
    adaptation: Any
    testbed: TestbedParams
    rates: LoopRates
    record: RecordRates
    raw: dict
    vehicles: tuple[Vehicle, ...] = ()
    vehicle_adaptation: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.vehicles:
            n = len(self.vehicle_pos_enu)
            object.__setattr__(self, "vehicles", tuple(Vehicle("xcell60", self.heli) for _ in range(n)))
        if not self.vehicle_adaptation:
            object.__setattr__(self, "vehicle_adaptation", {"xcell60": self.adaptation})
        for name in ("vehicle_pos_enu", "vehicle_yaw_enu_rad", "payload_start_enu"):
            array = np.array(getattr(self, name), dtype=float)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def n_vehicles(self) -> int:
        """Number of vehicles."""
        return self.vehicle_pos_enu.shape[0]

    @property
    def nu_max_m_s(self) -> float:
        """Desired payload speed along the path nu*_max [m/s]."""
        return self.controller.speed_max_m_s
