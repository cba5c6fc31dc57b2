"""Run metrics: the numbers that say whether a run holds the paper's Section VII result, on any
scenario.

``RunMetrics`` is an online accumulator the runner feeds while the run goes, at the rates of the
loops (controller and its commands e.g. 60 Hz, physics samples e.g. 50 Hz), so that minima and
contact events are not limited by what the bag records. ``summary()`` turns what it saw into a
JSON-ready dict, with the result as ``checks`` against named thresholds (``ResultThresholds``).

The pure functions (``rms``, ``active_intervals``, ``widen_and_merge``, ``in_intervals``,
``steady_mask``, ``share_error_pp``, ``band_pass_sections``, ``segment_band_peak_to_peak``,
``failed_checks``) work on arrays and are what the accumulator uses.

All times are sim times [s], positions ENU world [m] (see ``nsb_transport.world``).

Summary keys (all numbers plain floats, inf/nan written as null):

- ``complete``, ``sim_time_s``, ``wall_time_s``, ``real_time_factor``,
  ``real_time_factor_excluding_compile`` (null unless ``compile_time_s`` given), ``path_progress``,
  ``path_end_distance_m`` (the payload's last sampled distance to the path's end point; null
  without path or payload), ``time_to_complete_s`` (null unless the path was completed),
  ``n_vehicles``, ``samples`` (``controller``, ``physics``, ``commands``: per-vehicle v_c).
- ``path_error_m``: ``rms``, ``max`` (whole run), ``rms_outside_zones``, ``max_outside_zones``.
- ``formation_error_m``: ``rms_per_vehicle``, ``max_per_vehicle``, ``rms`` (all vehicles),
  ``rms_outside_zones``.
- ``load_share_error_pp``: ``mean_per_vehicle``, ``max_per_vehicle``, ``mean``, ``max``
  (percentage points |f_i / sum f - rho_i| x 100 on steady samples), ``steady_time_s``.
- ``cable_force_oscillation_n``: ``band_hz`` [low, high], ``peak_to_peak_per_vehicle``, ``max``
  (largest peak to peak of the band-passed cable-force norm within one steady segment [N]),
  ``segments`` (steady segments long enough to judge).
- ``command_speed_m_s``: ``max_per_vehicle``, ``max``, ``max_t_s`` (translational |v_c|),
  ``limit_m_s`` (null without a limit).
- ``distance``: ``min_xy_m`` (the paper's d_ij, Section III-C), ``min_xy_t_s``, ``min_3d_m``,
  ``distance_min_m``, ``respected``, ``time_below_min_s`` (physics-sample time with some pair
  closer than d_min in x-y).
- ``clearance_m``: ``obstacles`` (one dict per obstacle of ``world.obstacles``: ``name``,
  ``kind``, ``vehicles``, ``cables``, ``payload``), ``min`` (per class over all obstacles).
- ``contacts``: ``count`` (obstacle contact events), ``by_obstacle`` (per obstacle and class),
  ``payload_ground``, ``payload_on_ground_at_start``.
- ``zones``: list of ``{kind: 'obstacle' | 'wind', start_s, end_s, path_error_max_m,
  formation_error_max_m}`` in time order.
- ``wind_onset_s`` (the first, or null), ``wind_onsets_s``; ``scene`` (``boxes``, ``cylinders``
  packed rows, ``ground_height_m``, ``payload_edge_m``, ``vehicle_radius_m``, ``distance_min_m``,
  ``path_points_m``).
- ``thresholds``; ``checks``: name -> ``{status, passed, value, threshold, reason}`` with
  ``status`` one of ``CHECK_STATUSES``; ``passed`` true/false for an evaluated check, null for
  ``not_applicable`` (a check the run gives nothing to judge: then ``value`` is null and
  ``reason`` says why; otherwise ``reason`` is null or a note on the value). ``passed`` (top
  level): every applicable check passed. The checks, in order: ``path_completed``,
  ``zero_contacts``, ``distance_respected``, ``time_below_distance_min``,
  ``path_rms_outside_zones``, ``formation_rms``, ``load_shares``, ``cable_force_oscillation``,
  ``command_speed_within_limit``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

from nsb_transport.analysis import metrics_kernel
from nsb_transport.paths.paths import Path
from nsb_transport.world import Box, World

BODY_CLASSES = ("vehicles", "cables", "payload")
ZONE_OBSTACLE, ZONE_WIND = "obstacle", "wind"
CHECK_PASSED, CHECK_FAILED, CHECK_NOT_APPLICABLE = "passed", "failed", "not_applicable"
CHECK_STATUSES = (CHECK_PASSED, CHECK_FAILED, CHECK_NOT_APPLICABLE)
_RHO_CHANGE_TOL = 1e-9  # a load-share target that moves by more than this is a change
# The band-pass's start-up transients die out within this many periods of its low edge, and a
# steady segment must span as many to show a peak to peak of the band.
_BAND_PERIODS = 2.0


class StatusLike(Protocol):
    """What ``RunMetrics.on_controller`` reads from a controller update
    (``nsb_transport.control.controller.ControllerStatus`` has it all), read only."""

    @property
    def path_error_m(self) -> float: ...

    @property
    def formation_error_m(self) -> np.ndarray: ...

    @property
    def measured_shares(self) -> np.ndarray: ...

    @property
    def load_shares(self) -> np.ndarray: ...

    @property
    def pair_distance_m(self) -> np.ndarray: ...

    @property
    def path_offset_m(self) -> np.ndarray: ...

    @property
    def fictitious_force_world(self) -> np.ndarray: ...


@dataclass(frozen=True)
class ResultThresholds:
    """The pass/fail thresholds of the checks (issue 4: the paper's Section VII result; issue 9:
    checks that hold on any scenario).

    path_end_tolerance_m: the payload must end this close [m] to the path's end point (open
        paths), or its arc length s this close to the path length (closed paths, one lap);
        default 1.0: the runner stops an open path 0.5 m before its end (``END_OF_PATH_TOLERANCE_M``,
        the end slow-down of (8) makes the last metres asymptotic), leaving ~0.85 m for a path
        error at the end.
    contacts_max: obstacle contact events allowed; default 0.
    distance_tolerance_m: how far [m] the smallest x-y vehicle distance may dip below d_min;
        default 0.0 (the paper's result: d_ij >= d_min throughout).
    time_below_distance_min_max_s: time [s] some pair may spend closer than d_min in x-y;
        default 0.5 (issue 9: task 1 of (15) repels a pair inside d_min within a fraction of a
        second, so more means it did not).
    path_rms_max_m: payload path error RMS [m] outside the obstacle and wind zones; default 0.5.
    formation_rms_max_m: formation error RMS over the whole run and all vehicles [m]; default 0.5.
    share_error_max_pp: largest |f_i / sum f - rho_i| on steady segments [percentage points];
        default 5.0.
    cable_force_oscillation_max_n: largest peak to peak [N] of a vehicle's band-passed cable-force
        norm within a steady segment (``RunMetrics.oscillation_band_hz``); default 1.0. The limit
        cycle of (7) seen in issue 9 reaches 4-6.7 N at 1.75 Hz; a healthy run's cable forces in
        that band are wind and turn residue of a few tenths of a newton (0.24-0.46 N per vehicle
        in the paper's run, 0.02 N in a calm hover): 1 N is twice the paper's worst and a sixth of
        the limit cycle, under 10 % of a share of its 4.5 kg payload. Issue 9's stricter 0.5 N
        over 30 s is for a hover, with no flight disturbance at all.
    command_speed_tolerance_m_s: how far [m/s] a translational |v_c| may exceed the controller's
        speed limit; default 1e-6 (the saturation scales v_c onto the limit, so only rounding).
    """

    path_end_tolerance_m: float = 1.0
    contacts_max: int = 0
    distance_tolerance_m: float = 0.0
    time_below_distance_min_max_s: float = 0.5
    path_rms_max_m: float = 0.5
    formation_rms_max_m: float = 0.5
    share_error_max_pp: float = 5.0
    cable_force_oscillation_max_n: float = 1.0
    command_speed_tolerance_m_s: float = 1e-6

    def __post_init__(self) -> None:
        if int(self.contacts_max) != self.contacts_max or self.contacts_max < 0:
            raise ValueError(
                f"ResultThresholds.contacts_max must be an integer >= 0, got {self.contacts_max}"
            )
        for name, value in asdict(self).items():
            if name != "contacts_max" and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ResultThresholds.{name} must be finite and >= 0, got {value}")


# -- pure functions on arrays ---------------------------------------------------------------------


def rms(values: np.ndarray, axis: int | None = None) -> float | np.ndarray:
    """Root mean square of ``values`` (over ``axis``, or all); nan for no values."""
    array = np.asarray(values, dtype=float)
    if array.size == 0 or (axis is not None and array.shape[axis] == 0):
        return math.nan if axis is None else np.full(np.delete(array.shape, axis), math.nan)
    return np.sqrt(np.mean(np.square(array), axis=axis))


def active_intervals(t_s: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Maximal runs of consecutive ``active`` samples as intervals (k, 2) [s]: from the first
    active sample time to the last one of each run. ``t_s`` (m,) increasing, ``active`` (m,)."""
    t = np.asarray(t_s, dtype=float)
    flags = np.asarray(active, dtype=bool)
    if t.shape != flags.shape or t.ndim != 1:
        raise ValueError(f"t_s and active must be (m,) arrays of one length, got {t.shape} and {flags.shape}")
    edges = np.diff(np.concatenate(([False], flags, [False])).astype(np.int8))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return np.column_stack((t[starts], t[ends])).reshape(-1, 2)


def widen_and_merge(
    intervals_s: np.ndarray,
    before_s: float,
    after_s: float,
    t_min_s: float = -math.inf,
    t_max_s: float = math.inf,
) -> np.ndarray:
    """Intervals (k, 2) [s] widened by ``before_s`` before their start and ``after_s`` after
    their end, clipped to [t_min_s, t_max_s] and merged where they overlap or touch; sorted
    (j, 2), j <= k."""
    if before_s < 0.0 or after_s < 0.0:
        raise ValueError(f"before_s and after_s must be >= 0 [s], got {before_s} and {after_s}")
    spans = np.asarray(intervals_s, dtype=float).reshape(-1, 2)
    if spans.size == 0:
        return np.empty((0, 2))
    spans = spans[np.argsort(spans[:, 0])]
    low = np.clip(spans[:, 0] - before_s, t_min_s, t_max_s)
    high = np.clip(spans[:, 1] + after_s, t_min_s, t_max_s)
    merged = [[low[0], high[0]]]
    for start, end in zip(low[1:], high[1:], strict=True):
        if start <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], end)
        else:
            merged.append([start, end])
    return np.array(merged)


def in_intervals(t_s: np.ndarray, intervals_s: np.ndarray) -> np.ndarray:
    """Boolean (m,): sample time t_s (m,) [s] lies in one of the closed intervals (k, 2) [s]."""
    t = np.asarray(t_s, dtype=float)
    spans = np.asarray(intervals_s, dtype=float).reshape(-1, 2)
    if spans.size == 0:
        return np.zeros(t.shape, dtype=bool)
    return np.any((t[:, None] >= spans[None, :, 0]) & (t[:, None] <= spans[None, :, 1]), axis=1)


def steady_mask(t_s: np.ndarray, rho: np.ndarray, settle_s: float) -> np.ndarray:
    """Boolean (m,): at least ``settle_s`` [s] have passed since the load-share target rho
    (m, n) last changed. The first sample counts as a change (the shares start from a transient:
    the force filter of Section IV-B fills up)."""
    t = np.asarray(t_s, dtype=float)
    targets = np.asarray(rho, dtype=float)
    if targets.ndim != 2 or targets.shape[0] != t.shape[0]:
        raise ValueError(f"rho must have shape ({t.shape[0]}, n), got {targets.shape}")
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    changed = np.concatenate(([True], np.any(np.abs(np.diff(targets, axis=0)) > _RHO_CHANGE_TOL, axis=1)))
    last_change = np.maximum.accumulate(np.where(changed, t, -math.inf))
    return t >= last_change + settle_s


def share_error_pp(measured_shares: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """|f_i / sum f - rho_i| in percentage points, elementwise on (m, n) arrays."""
    return 100.0 * np.abs(np.asarray(measured_shares, dtype=float) - np.asarray(rho, dtype=float))


def band_pass_sections(low_hz: float, high_hz: float, sample_rate_hz: float) -> np.ndarray:
    """A band-pass as two biquads (2, 6) in scipy's sos form: a second-order Butterworth
    high-pass at ``low_hz`` and low-pass at ``high_hz`` (bilinear transform, prewarped at each
    corner; the same coefficients as ``scipy.signal.butter(2, ...)``). Needs
    0 < low_hz < high_hz < sample_rate_hz / 2."""
    if not 0.0 < low_hz < high_hz < 0.5 * sample_rate_hz:
        raise ValueError(
            f"band_pass_sections: need 0 < low_hz < high_hz < sample_rate_hz / 2, got {low_hz}, "
            f"{high_hz}, {sample_rate_hz}"
        )
    rows = []
    for corner_hz, high_pass in ((low_hz, True), (high_hz, False)):
        w0 = 2.0 * math.pi * corner_hz / sample_rate_hz
        alpha = math.sin(w0) / math.sqrt(2.0)  # sin(w0) / (2 Q), Q = 1/sqrt(2): Butterworth
        c = math.cos(w0)
        b = (
            np.array([1.0, -2.0, 1.0]) * (1.0 + c) / 2.0
            if high_pass
            else np.array([1.0, 2.0, 1.0]) * (1.0 - c) / 2.0
        )
        a = np.array([1.0 + alpha, -2.0 * c, 1.0 - alpha])
        rows.append(np.concatenate((b, a)) / a[0])
    return np.array(rows)


def segment_band_peak_to_peak(
    t_s: np.ndarray, values: np.ndarray, segments_s: np.ndarray, sections: np.ndarray, pad: int
) -> np.ndarray:
    """Largest peak to peak (c,) of each column of ``values`` (m, c), band-passed through the
    biquad cascade ``sections`` (``metrics_kernel.zero_phase_filter``, ``pad`` samples of odd
    extension), over the samples at ``t_s`` (m,) [s] inside each segment (k, 2) [s]; nan for a
    column no segment holds a sample of. Each segment is filtered on its own samples only: a
    zero-phase filter run over the whole series spreads a step just outside a segment (a wind
    onset, a share change) into it, backwards as well as forwards, by about 1 / low corner."""
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    best = np.full(v.shape[1], -math.inf)
    for start, end in np.asarray(segments_s, dtype=float).reshape(-1, 2):
        lo, hi = np.searchsorted(t, start, "left"), np.searchsorted(t, end, "right")
        if hi - lo > 1:
            filtered = metrics_kernel.zero_phase_filter(np.ascontiguousarray(v[lo:hi]), sections, pad)
            best = np.maximum(best, np.ptp(filtered, axis=0))
    return np.where(np.isfinite(best), best, math.nan)


def failed_checks(summary: Mapping[str, Any]) -> list[str]:
    """Names of the checks in ``summary["checks"]`` that were evaluated and failed (a
    not-applicable check never fails a run)."""
    return [name for name, check in summary.get("checks", {}).items() if check.get("status") == CHECK_FAILED]


def _check(passed: bool, value: Any, threshold: Any, reason: str | None = None) -> dict[str, Any]:
    return {
        "status": CHECK_PASSED if passed else CHECK_FAILED,
        "passed": bool(passed),
        "value": value,
        "threshold": threshold,
        "reason": reason,
    }


def _not_applicable(threshold: Any, reason: str) -> dict[str, Any]:
    return {
        "status": CHECK_NOT_APPLICABLE,
        "passed": None,
        "value": None,
        "threshold": threshold,
        "reason": reason,
    }


def _json_value(value: Any) -> Any:
    """Plain-Python, strict-JSON version of numbers, arrays, lists and dicts (inf/nan -> None)."""
    if isinstance(value, dict):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _json_value(value.tolist())
    if isinstance(value, list | tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


def _positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    value = float(value)
    ok = value >= 0.0 if allow_zero else value > 0.0
    if not (math.isfinite(value) and ok):
        raise ValueError(
            f"RunMetrics: {name} must be finite and {'>=' if allow_zero else '>'} 0, got {value}"
        )
    return value


# -- the accumulator ------------------------------------------------------------------------------


class RunMetrics:
    """Online metrics of one run of ``n_vehicles`` vehicles.

    distance_min_m: d_min of task 1 (15) [m], compared with the x-y vehicle distances.
    world: ground and obstacles; clearances and contacts are per obstacle of ``world.obstacles``.
    vehicle_radius_m: a vehicle is a sphere of this radius [m] (rotor disc radius is a fair
        choice) for clearance and contact.
    payload_edge_m: payload cube edge [m]; the payload counts as a sphere of half this edge.
    wind_onset_s: wind start [s], or the starts of the constant wind and of each gust, or None
        without wind.
    wind_settle_s: each window [onset, onset + wind_settle_s] [s] is a wind zone, excluded from
        the "outside zones" statistics and the steady segments; default 20.0 (issue 4).
    obstacle_margin_before_s, obstacle_margin_after_s: the intervals where the avoidance acts
        (``on_controller``) are widened by these [s] before and after to form the obstacle zones
        (the errors build up as the reference moves and decay after it is back); default 5.0
        each.
    steady_after_change_s: load shares count as steady this long [s] after each rho change;
        default 10.0 (about ten time constants of the altitude loop of (7)).
    start_settle_s: nothing is steady in the first start_settle_s [s] of a run: the fleet
        accelerates from hover to nu*_max and the payload, hanging at rest, swings behind it;
        default 30.0 (a 9.5 kg payload on three 7.7 m cables: 13 N of 0.5-5 Hz cable-force
        swing in the first 10 s, 5 N in the next, 2 N in the third, 0.1 N after).
    transitions_s: (start, end) [s] of the formation and load-share changes
        (``Scenario.transitions_s``): not steady from each start until steady_after_change_s
        after its end (a formation change moves the cables, and so the forces, without rho
        moving).
    path: the reference path, for the completion check (None: not applicable).
    command_speed_limit_m_s: the controller's per-vehicle translational |v_c| limit [m/s]
        (None: the controller has none, the check is not applicable).
    oscillation_band_hz: (low, high) [Hz] of the band-pass the cable-force norms go through
        before their peak to peak on steady segments; default (0.5, 5.0): around the 1-2 Hz limit
        cycle of the load distribution (7) (issue 9), above the payload's pendulum swing (~0.2 Hz
        on 6 m cables) and the turns, below the cables' own modes.
    thresholds: the pass/fail thresholds of ``checks``.
    obstacle_names: a label per obstacle of ``world.obstacles`` for the summary (default
        "obstacle k").

    Feed ``on_controller`` at the controller rate, ``on_command`` with each new v_c, and
    ``on_physics`` at the physics-sampling rate, each in increasing time; call ``summary`` at
    the end (also after an interruption).
    """

    def __init__(
        self,
        n_vehicles: int,
        distance_min_m: float,
        world: World,
        vehicle_radius_m: float,
        payload_edge_m: float,
        wind_onset_s: float | Sequence[float] | None,
        wind_settle_s: float = 20.0,
        obstacle_margin_before_s: float = 5.0,
        obstacle_margin_after_s: float = 5.0,
        steady_after_change_s: float = 10.0,
        start_settle_s: float = 30.0,
        transitions_s: Sequence[tuple[float, float]] = (),
        path: Path | None = None,
        command_speed_limit_m_s: float | None = None,
        oscillation_band_hz: tuple[float, float] = (0.5, 5.0),
        thresholds: ResultThresholds = ResultThresholds(),  # noqa: B008  (frozen, immutable)
        obstacle_names: tuple[str, ...] | None = None,
    ) -> None:
        if int(n_vehicles) != n_vehicles or n_vehicles < 1:
            raise ValueError(f"RunMetrics: n_vehicles must be an integer >= 1, got {n_vehicles!r}")
        if not isinstance(world, World):
            raise ValueError(f"RunMetrics: world must be a nsb_transport.world.World, got {world!r}")
        onsets = () if wind_onset_s is None else np.atleast_1d(np.asarray(wind_onset_s, dtype=float))
        self.wind_onsets_s = tuple(sorted(_positive(v, "wind_onset_s", allow_zero=True) for v in onsets))
        self.n_vehicles = int(n_vehicles)
        self.distance_min_m = _positive(distance_min_m, "distance_min_m")
        self.world = world
        self.vehicle_radius_m = _positive(vehicle_radius_m, "vehicle_radius_m", allow_zero=True)
        self.payload_edge_m = _positive(payload_edge_m, "payload_edge_m")
        self.wind_settle_s = _positive(wind_settle_s, "wind_settle_s", allow_zero=True)
        self.obstacle_margin_before_s = _positive(
            obstacle_margin_before_s, "obstacle_margin_before_s", allow_zero=True
        )
        self.obstacle_margin_after_s = _positive(
            obstacle_margin_after_s, "obstacle_margin_after_s", allow_zero=True
        )
        self.steady_after_change_s = _positive(
            steady_after_change_s, "steady_after_change_s", allow_zero=True
        )
        self.start_settle_s = _positive(start_settle_s, "start_settle_s", allow_zero=True)
        self.transitions_s = np.asarray(transitions_s, dtype=float).reshape(-1, 2)
        self.path = path
        self.command_speed_limit_m_s = (
            None
            if command_speed_limit_m_s is None
            else _positive(command_speed_limit_m_s, "command_speed_limit_m_s")
        )
        low, high = (float(f) for f in oscillation_band_hz)
        if not (math.isfinite(high) and 0.0 < low < high):
            raise ValueError(
                "RunMetrics: oscillation_band_hz must be (low, high) [Hz] with 0 < low < high, "
                f"got {oscillation_band_hz}"
            )
        self.oscillation_band_hz = (low, high)
        self.thresholds = thresholds
        if obstacle_names is not None and len(obstacle_names) != len(world.obstacles):
            raise ValueError(
                f"obstacle_names: {len(obstacle_names)} names for {len(world.obstacles)} obstacles"
            )
        self.obstacle_names = obstacle_names

        # Controller-rate samples (kept: a 300 s run at 60 Hz is 18000 rows).
        self._t: list[float] = []
        self._path_error: list[float] = []
        self._formation_error: list[np.ndarray] = []
        self._shares: list[np.ndarray] = []
        self._rho: list[np.ndarray] = []
        self._avoidance_acts: list[bool] = []
        self._offset_last = np.zeros(3)  # path offset (10) of the last controller update [m]

        # Commands (counted per vehicle): running per-vehicle maxima of the translational |v_c|.
        self._commands = 0
        self._command_t_last = -math.inf
        self._speed_max = [0.0] * self.n_vehicles
        self._speed_max_t = math.nan

        # Physics-rate running extremes and contact states; the cable-force norms are kept for
        # the band-pass at summary time.
        n_obstacles = len(world.obstacles)
        self._physics_t: list[float] = []
        self._force_norm: list[np.ndarray] = []
        self._clearance = np.full((n_obstacles, len(BODY_CLASSES)), math.inf)
        self._in_contact = np.zeros((n_obstacles, len(BODY_CLASSES)), dtype=bool)
        self._contacts = np.zeros((n_obstacles, len(BODY_CLASSES)), dtype=np.int64)
        self._payload_on_ground: bool | None = None
        self._payload_on_ground_at_start = False
        self._payload_ground_contacts = 0
        self._payload_last: np.ndarray | None = None
        self._min_xy = math.inf
        self._min_xy_t = math.nan
        self._min_3d = math.inf
        self._below_min_s = 0.0
        self._sample_clearance = np.empty((n_obstacles, len(BODY_CLASSES)))
        self._no_points = np.empty((0, 3))
        self._no_payload = np.empty(0)

    # -- feeding ----------------------------------------------------------------------------------

    def _vector(self, value: object, name: str) -> np.ndarray:
        array = np.asarray(value, dtype=float).reshape(-1)
        if array.shape != (self.n_vehicles,):
            raise ValueError(f"RunMetrics: {name} must have shape ({self.n_vehicles},), got {array.shape}")
        return array

    def _pair_distances(self, t_s: float, distance_xy_m: np.ndarray) -> None:
        if distance_xy_m.size:
            k = int(np.argmin(distance_xy_m))
            if distance_xy_m[k] < self._min_xy:
                self._min_xy, self._min_xy_t = float(distance_xy_m[k]), float(t_s)

    def _obstacle_name(self, k: int) -> str:
        return self.obstacle_names[k] if self.obstacle_names else f"obstacle {k + 1}"

    def on_controller(self, t_s: float, status: StatusLike) -> None:
        """One controller update at sim time ``t_s`` [s]: path error [m], formation error (n,)
        [m], measured shares (from the filtered forces) and targets rho (n,) [-], x-y pair
        distances [m], and whether the obstacle avoidance acts: some vehicle's held fictitious
        force varsigma_i (9) or the path offset (10) is non-zero (the offset (10), the formation
        flex (11) and the nu* reduction all vanish with the forces; a reading outside
        [D_min, D_max] gives none, so an obstacle merely in LiDAR view does not count)."""
        if self._t and t_s <= self._t[-1]:
            raise ValueError(f"RunMetrics.on_controller: t_s must increase, got {t_s} after {self._t[-1]}")
        force = np.asarray(status.fictitious_force_world, dtype=float).reshape(self.n_vehicles, 3)
        offset = np.asarray(status.path_offset_m, dtype=float)
        self._t.append(float(t_s))
        self._path_error.append(float(status.path_error_m))
        self._formation_error.append(self._vector(status.formation_error_m, "status.formation_error_m"))
        self._shares.append(self._vector(status.measured_shares, "status.measured_shares"))
        self._rho.append(self._vector(status.load_shares, "status.load_shares"))
        self._avoidance_acts.append(bool(force.any() or offset.any()))
        self._offset_last = offset.copy()
        self._pair_distances(t_s, np.asarray(status.pair_distance_m, dtype=float).reshape(-1))

    def on_command(self, t_s: float, v_c: np.ndarray, vehicle: int | None = None) -> None:
        """A new velocity command at ``t_s`` [s]: v_c (n, 4) of all vehicles, or (4,) of vehicle
        ``vehicle`` (from 0) [m/s, m/s, m/s, rad/s]; keeps the largest translational |v_c| of each
        vehicle. Per-vehicle commands (the node graph's cmd_vel topics) may come in any order."""
        if vehicle is None:
            if t_s <= self._command_t_last:
                raise ValueError(
                    f"RunMetrics.on_command: t_s must increase, got {t_s} after {self._command_t_last}"
                )
            self._command_t_last = float(t_s)
            rows, first = np.asarray(v_c, dtype=float).reshape(self.n_vehicles, 4).tolist(), 0
        elif 0 <= vehicle < self.n_vehicles:
            rows, first = [np.asarray(v_c, dtype=float).reshape(4).tolist()], vehicle
        else:
            raise ValueError(
                f"RunMetrics.on_command: vehicle must be in 0..{self.n_vehicles - 1}, got {vehicle}"
            )
        self._commands += len(rows)
        # Plain floats: a few vehicles per controller tick cost less than numpy calls.
        for i, (x, y, z, _) in enumerate(rows, first):
            speed = math.sqrt(x * x + y * y + z * z)
            if speed > self._speed_max[i]:
                if speed > max(self._speed_max):
                    self._speed_max_t = float(t_s)
                self._speed_max[i] = speed

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels without recording anything."""
        metrics_kernel.physics_sample(
            np.zeros((self.n_vehicles, 3)), self._no_points, np.zeros(3), 0.0, 0.0,
            self.world.boxes, self.world.cylinders, self._sample_clearance,
        )  # fmt: skip
        metrics_kernel.zero_phase_filter(np.zeros((2, 1)), np.zeros((0, 6)), 1)

    def on_physics(
        self,
        t_s: float,
        vehicle_pos: np.ndarray,
        cable_mass_pos: np.ndarray | None,
        payload_pos: np.ndarray | None,
        cable_force_n: np.ndarray | None = None,
    ) -> None:
        """One physics sample at ``t_s`` [s]: vehicle positions (n, 3), cable point masses
        (n, M, 3) or None, payload position (3,) or None [m, ENU], cable-force norms f_i (n,) [N]
        or None. Updates the smallest vehicle distances, the time some pair is closer than d_min
        in x-y (the interval since the previous sample counts), the payload's last position and,
        per obstacle and body class, the smallest clearance (vehicles minus
        ``vehicle_radius_m``, payload minus half its edge) and the contact events (a class
        entering contact with an obstacle; a contact already there at the first sample counts);
        keeps the force norms."""
        t_last = self._physics_t[-1] if self._physics_t else -math.inf
        if t_s <= t_last:
            raise ValueError(f"RunMetrics.on_physics: t_s must increase, got {t_s} after {t_last}")
        self._physics_t.append(float(t_s))
        if cable_force_n is not None:  # a copy: the caller may reuse its array
            self._force_norm.append(self._vector(cable_force_n, "cable_force_n").copy())
        vehicles = np.ascontiguousarray(vehicle_pos, dtype=float).reshape(self.n_vehicles, 3)
        cables = (
            self._no_points if cable_mass_pos is None else np.ascontiguousarray(cable_mass_pos, dtype=float)
        )
        payload = self._no_payload if payload_pos is None else np.ascontiguousarray(payload_pos, dtype=float)
        half_edge = 0.5 * self.payload_edge_m
        if payload_pos is not None:
            self._payload_last = payload.copy()
            on_ground = float(payload[2]) - self.world.ground_height_m <= half_edge
            if self._payload_on_ground is None:
                self._payload_on_ground_at_start = on_ground
            elif on_ground and not self._payload_on_ground:
                self._payload_ground_contacts += 1
            self._payload_on_ground = on_ground
        squared_xy, _, squared_3d = metrics_kernel.physics_sample(
            vehicles, cables.reshape(-1, 3), payload.reshape(-1), self.vehicle_radius_m, half_edge,
            self.world.boxes, self.world.cylinders, self._sample_clearance,
        )  # fmt: skip
        if squared_xy < self.distance_min_m**2 and math.isfinite(t_last):
            self._below_min_s += t_s - t_last
        if squared_xy < self._min_xy**2:
            self._min_xy, self._min_xy_t = math.sqrt(squared_xy), float(t_s)
        self._min_3d = min(self._min_3d, math.sqrt(squared_3d))
        if not self.world.obstacles:
            return
        # Per obstacle (in the world's order) and body class: the smallest clearance and the
        # contacts begun.
        now = self._sample_clearance[self.world.obstacle_columns]
        self._clearance = np.minimum(self._clearance, now)
        contact = now <= 0.0
        self._contacts += contact & ~self._in_contact
        self._in_contact = contact

    # -- results ----------------------------------------------------------------------------------

    def zones(self, t_end_s: float | None = None) -> list[tuple[str, float, float]]:
        """(kind, start [s], end [s]) of the obstacle zones (the intervals where the avoidance
        acts, widened by ``obstacle_margin_before_s`` / ``obstacle_margin_after_s`` and merged)
        and the wind-settle windows (merged), clipped to the run [first controller sample,
        ``t_end_s`` or the last sample], in time order."""
        if not self._t:
            return []
        t = np.asarray(self._t)
        t_end = float(t[-1] if t_end_s is None else max(t_end_s, t[-1]))
        spans = widen_and_merge(
            active_intervals(t, np.asarray(self._avoidance_acts)),
            self.obstacle_margin_before_s, self.obstacle_margin_after_s, float(t[0]), t_end,
        )  # fmt: skip
        zones = [(ZONE_OBSTACLE, float(a), float(b)) for a, b in spans]
        onsets = np.array([onset for onset in self.wind_onsets_s if onset <= t_end])
        wind = widen_and_merge(np.column_stack((onsets, onsets)), 0.0, self.wind_settle_s, -math.inf, t_end)
        zones += [(ZONE_WIND, float(a), float(b)) for a, b in wind]
        return sorted(zones, key=lambda zone: zone[1])

    def _cable_force_oscillation(self, steady_segments_s: np.ndarray) -> tuple[np.ndarray, int, str | None]:
        """Per vehicle (n,) the largest peak to peak [N] of the band-passed cable-force norm within
        one steady segment, the number of segments judged, and why none could be (else None)."""
        nan = np.full(self.n_vehicles, math.nan)
        low, high = self.oscillation_band_hz
        if len(self._force_norm) != len(self._physics_t) or not self._force_norm:
            return nan, 0, "no cable-force norms were sampled"
        t = np.asarray(self._physics_t)
        rate_hz = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 0.0
        if high >= 0.5 * rate_hz:
            return nan, 0, f"physics samples at {rate_hz:.3g} Hz cannot resolve the {low:g}-{high:g} Hz band"
        long_enough = np.diff(steady_segments_s, axis=1).ravel() >= _BAND_PERIODS / low
        segments = steady_segments_s[long_enough]
        if not segments.size:
            return nan, 0, f"no steady segment of at least {_BAND_PERIODS / low:g} s"
        oscillation = segment_band_peak_to_peak(
            t,
            np.asarray(self._force_norm),
            segments,
            band_pass_sections(low, high, rate_hz),
            math.ceil(_BAND_PERIODS * rate_hz / low),
        )
        return oscillation, len(segments), None

    def summary(
        self,
        complete: bool,
        sim_time_s: float,
        wall_time_s: float,
        path_progress: float,
        *,
        compile_time_s: float | None = None,
        path_points_m: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """The run's metrics as a JSON-ready dict (keys in the module docstring).

        complete: the run ended normally (not interrupted). sim_time_s / wall_time_s: simulated
        and elapsed time [s]; compile_time_s: the part of wall_time_s spent compiling [s], for a
        second real-time factor. path_progress: s / L of the payload's closest path point [-]
        (s unwrapped on closed paths). path_points_m: samples of the reference path (k, 3) [m]
        stored in ``scene`` for the figures (``nsb_transport.figures``).
        """
        th = self.thresholds
        n = self.n_vehicles
        t = np.asarray(self._t)
        path_error = np.asarray(self._path_error)
        formation = np.asarray(self._formation_error).reshape(-1, n)
        shares = np.asarray(self._shares).reshape(-1, n)
        rho = np.asarray(self._rho).reshape(-1, n)

        zones = self.zones(sim_time_s)
        inside = in_intervals(t, np.array([[a, b] for _, a, b in zones]).reshape(-1, 2))
        outside = ~inside
        zone_rows = []
        for kind, start, end in zones:
            mask = (t >= start) & (t <= end)
            zone_rows.append(
                {
                    "kind": kind,
                    "start_s": start,
                    "end_s": end,
                    "path_error_max_m": float(path_error[mask].max()) if mask.any() else None,
                    "formation_error_max_m": float(formation[mask].max()) if mask.any() else None,
                }
            )

        changing = widen_and_merge(self.transitions_s, 0.0, self.steady_after_change_s)
        calm = outside & steady_mask(t, rho, self.steady_after_change_s) & ~in_intervals(t, changing)
        if t.size:
            calm &= t >= t[0] + self.start_settle_s
        steady = calm & (shares.sum(axis=1) > 0.0)
        share_error = share_error_pp(shares[steady], rho[steady])
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        oscillation, oscillation_segments, oscillation_none = self._cable_force_oscillation(
            active_intervals(t, steady)
        )

        path_rms_outside = rms(path_error[outside])
        formation_rms = rms(formation)
        share_max = float(share_error.max()) if share_error.size else math.nan
        contacts = int(self._contacts.sum())
        distance_floor = self.distance_min_m - th.distance_tolerance_m
        distance_ok = bool(self._min_xy >= distance_floor)
        speed_limit = self.command_speed_limit_m_s

        checks: dict[str, dict[str, Any]] = {}
        end_distance = math.nan
        if self.path is None:
            checks["path_completed"] = _not_applicable(th.path_end_tolerance_m, "no reference path was given")
        elif self._payload_last is None:
            checks["path_completed"] = _not_applicable(
                th.path_end_tolerance_m, "no payload position was sampled"
            )
        else:
            end_distance = float(np.linalg.norm(self._payload_last - self.path.position(self.path.length_m)))
            if self.path.closed:
                # A closed path ends where it starts: one lap of s, the distance to the end point
                # says nothing (the run lasts its duration, and may go round again).
                to_go = max(0.0, (1.0 - path_progress) * self.path.length_m)
                checks["path_completed"] = _check(
                    to_go <= th.path_end_tolerance_m, to_go, th.path_end_tolerance_m,
                    "closed path: arc length [m] the payload's s(t) still had to go for one lap",
                )  # fmt: skip
            else:
                arrived = end_distance <= th.path_end_tolerance_m
                # An obstacle by the end point keeps the reference offset (10) from it: the
                # payload has arrived when it is at the offset end, where the controller holds it.
                acting = not arrived and bool(self._avoidance_acts) and self._avoidance_acts[-1]
                if acting:
                    shifted = self.path.position(self.path.length_m) + self._offset_last
                    shifted_distance = float(np.linalg.norm(self._payload_last - shifted))
                    checks["path_completed"] = _check(
                        shifted_distance <= th.path_end_tolerance_m,
                        shifted_distance,
                        th.path_end_tolerance_m,
                        f"the obstacle avoidance still acts at the end: distance [m] to the end moved by "
                        f"its offset (10), {end_distance:.3g} m from the path's own end",
                    )
                else:
                    checks["path_completed"] = _check(arrived, end_distance, th.path_end_tolerance_m, None)
        completed = checks["path_completed"]["status"] == CHECK_PASSED
        if not self._physics_t:
            checks["zero_contacts"] = _not_applicable(th.contacts_max, "no physics sample was taken")
        else:
            checks["zero_contacts"] = _check(contacts <= th.contacts_max, contacts, th.contacts_max)
        if not math.isfinite(self._min_xy):
            reason = "a single vehicle has no pair" if n < 2 else "no vehicle distance was sampled"
            checks["distance_respected"] = _not_applicable(distance_floor, reason)
            checks["time_below_distance_min"] = _not_applicable(th.time_below_distance_min_max_s, reason)
        else:
            checks["distance_respected"] = _check(distance_ok, self._min_xy, distance_floor)
            below_max = th.time_below_distance_min_max_s
            checks["time_below_distance_min"] = (
                _check(self._below_min_s <= below_max, self._below_min_s, below_max)
                if self._physics_t
                else _not_applicable(below_max, "no physics sample was taken")
            )
        if outside.any():
            checks["path_rms_outside_zones"] = _check(
                bool(path_rms_outside <= th.path_rms_max_m), path_rms_outside, th.path_rms_max_m
            )
        else:
            checks["path_rms_outside_zones"] = _not_applicable(
                th.path_rms_max_m,
                "the obstacle and wind zones cover the whole run"
                if t.size
                else "no controller update was recorded",
            )
        if t.size:
            checks["formation_rms"] = _check(
                bool(formation_rms <= th.formation_rms_max_m), formation_rms, th.formation_rms_max_m
            )
        else:
            checks["formation_rms"] = _not_applicable(
                th.formation_rms_max_m, "no controller update was recorded"
            )
        no_steady = (
            "no cable force was measured on the steady segments"
            if calm.any()
            else f"no steady segment: every controller update is inside a zone, within "
            f"{self.start_settle_s:g} s of the start or within {self.steady_after_change_s:g} s of a "
            "formation or load-share change"
        )
        if share_error.size:
            checks["load_shares"] = _check(
                share_max <= th.share_error_max_pp, share_max, th.share_error_max_pp
            )
        else:
            checks["load_shares"] = _not_applicable(th.share_error_max_pp, no_steady)
        oscillation_max = float(np.nanmax(oscillation)) if oscillation_segments else math.nan
        if oscillation_segments:
            checks["cable_force_oscillation"] = _check(
                oscillation_max <= th.cable_force_oscillation_max_n,
                oscillation_max,
                th.cable_force_oscillation_max_n,
            )
        else:
            assert oscillation_none is not None  # no segment was judged: it says why
            checks["cable_force_oscillation"] = _not_applicable(
                th.cable_force_oscillation_max_n, no_steady if not steady.any() else oscillation_none
            )
        speed_max = max(self._speed_max) if self._commands else math.nan
        if speed_limit is None:
            checks["command_speed_within_limit"] = _not_applicable(
                None, "the controller has no speed limit (ControllerParams.speed_limit_m_s)"
            )
        elif not self._commands:
            checks["command_speed_within_limit"] = _not_applicable(
                speed_limit + th.command_speed_tolerance_m_s, "no velocity command was recorded"
            )
        else:
            ceiling = speed_limit + th.command_speed_tolerance_m_s
            checks["command_speed_within_limit"] = _check(speed_max <= ceiling, speed_max, ceiling)

        obstacles = [
            {
                "name": self._obstacle_name(k),
                "kind": "box" if isinstance(obstacle, Box) else "cylinder",
                **{cls: self._clearance[k, c] for c, cls in enumerate(BODY_CLASSES)},
            }
            for k, obstacle in enumerate(self.world.obstacles)
        ]
        no_commands = np.full(n, math.nan)
        result = {
            "complete": bool(complete),
            "sim_time_s": float(sim_time_s),
            "wall_time_s": float(wall_time_s),
            "real_time_factor": sim_time_s / wall_time_s if wall_time_s > 0.0 else math.nan,
            "real_time_factor_excluding_compile": (
                sim_time_s / (wall_time_s - compile_time_s)
                if compile_time_s is not None and wall_time_s > compile_time_s
                else math.nan
            ),
            "path_progress": float(path_progress),
            "path_end_distance_m": end_distance,
            "time_to_complete_s": float(sim_time_s) if completed else math.nan,
            "n_vehicles": n,
            "samples": {
                "controller": int(t.size),
                "physics": len(self._physics_t),
                "commands": self._commands,
            },
            "path_error_m": {
                "rms": rms(path_error),
                "max": path_error.max() if path_error.size else math.nan,
                "rms_outside_zones": path_rms_outside,
                "max_outside_zones": path_error[outside].max() if outside.any() else math.nan,
            },
            "formation_error_m": {
                "rms_per_vehicle": rms(formation, axis=0),
                "max_per_vehicle": formation.max(axis=0) if formation.size else np.full(n, math.nan),
                "rms": formation_rms,
                "rms_outside_zones": rms(formation[outside]),
            },
            "load_share_error_pp": {
                "mean_per_vehicle": share_error.mean(axis=0) if share_error.size else np.full(n, math.nan),
                "max_per_vehicle": share_error.max(axis=0) if share_error.size else np.full(n, math.nan),
                "mean": share_error.mean() if share_error.size else math.nan,
                "max": share_max,
                "steady_time_s": int(steady.sum()) * dt,
            },
            "cable_force_oscillation_n": {
                "band_hz": list(self.oscillation_band_hz),
                "peak_to_peak_per_vehicle": oscillation,
                "max": oscillation_max,
                "segments": oscillation_segments,
            },
            "command_speed_m_s": {
                "max_per_vehicle": self._speed_max if self._commands else no_commands,
                "max": speed_max,
                "max_t_s": self._speed_max_t,
                "limit_m_s": speed_limit,
            },
            "distance": {
                "min_xy_m": self._min_xy,
                "min_xy_t_s": self._min_xy_t,
                "min_3d_m": self._min_3d,
                "distance_min_m": self.distance_min_m,
                "respected": distance_ok,
                "time_below_min_s": self._below_min_s,
            },
            "clearance_m": {
                "obstacles": obstacles,
                "min": {
                    cls: self._clearance[:, c].min(initial=math.inf) for c, cls in enumerate(BODY_CLASSES)
                },
            },
            "contacts": {
                "count": contacts,
                "by_obstacle": [
                    {
                        "name": o["name"],
                        **{cls: int(self._contacts[k, c]) for c, cls in enumerate(BODY_CLASSES)},
                    }
                    for k, o in enumerate(obstacles)
                ],
                "payload_ground": self._payload_ground_contacts,
                "payload_on_ground_at_start": self._payload_on_ground_at_start,
            },
            "zones": zone_rows,
            "wind_onset_s": self.wind_onsets_s[0] if self.wind_onsets_s else None,
            "wind_onsets_s": list(self.wind_onsets_s),
            "scene": {
                "boxes": np.asarray(self.world.boxes),
                "cylinders": np.asarray(self.world.cylinders),
                "ground_height_m": self.world.ground_height_m,
                "payload_edge_m": self.payload_edge_m,
                "vehicle_radius_m": self.vehicle_radius_m,
                "distance_min_m": self.distance_min_m,
                "path_points_m": np.empty((0, 3)) if path_points_m is None else _path_points(path_points_m),
            },
            "thresholds": asdict(th),
            "checks": checks,
            "passed": all(c["status"] != CHECK_FAILED for c in checks.values()),
        }
        return _json_value(result)


def _path_points(points: Sequence | np.ndarray) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"RunMetrics.summary: path_points_m must have shape (k, 3) [m], got {array.shape}")
    return array
