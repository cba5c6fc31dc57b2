"""Run metrics: the numbers that say whether a run reproduces the paper's Section VII result.

``RunMetrics`` is an online accumulator the runner feeds while the run goes, at the rates of the
loops (controller 60 Hz, physics e.g. 100 Hz), so that minima and contact events are not limited
by what the bag records. ``summary()`` turns what it saw into a JSON-ready dict, with the paper's
result as ``checks`` against named thresholds (``ResultThresholds``).

The pure functions (``rms``, ``active_intervals``, ``widen_and_merge``, ``in_intervals``,
``steady_mask``, ``share_error_pp``) work on arrays and are what the accumulator uses.

All times are sim times [s], positions ENU world [m] (see ``nsb_transport.world``).

Summary keys (all numbers plain floats, inf/nan written as null):

- ``complete``, ``sim_time_s``, ``wall_time_s``, ``real_time_factor``,
  ``real_time_factor_excluding_compile`` (null unless ``compile_time_s`` given), ``path_progress``,
  ``time_to_complete_s`` (null unless the path was completed), ``n_vehicles``, ``samples``.
- ``path_error_m``: ``rms``, ``max`` (whole run), ``rms_outside_zones``, ``max_outside_zones``.
- ``formation_error_m``: ``rms_per_vehicle``, ``max_per_vehicle``, ``rms`` (all vehicles),
  ``rms_outside_zones``.
- ``load_share_error_pp``: ``mean_per_vehicle``, ``max_per_vehicle``, ``mean``, ``max``
  (percentage points |f_i / sum f - rho_i| x 100 on steady samples), ``steady_time_s``.
- ``distance``: ``min_xy_m`` (the paper's d_ij, Section III-C), ``min_xy_t_s``, ``min_3d_m``,
  ``distance_min_m``, ``respected``.
- ``clearance_m``: ``obstacles`` (one dict per obstacle of ``world.obstacles``: ``name``,
  ``kind``, ``vehicles``, ``cables``, ``payload``), ``min`` (per class over all obstacles).
- ``contacts``: ``count`` (obstacle contact events), ``by_obstacle`` (per obstacle and class),
  ``payload_ground``, ``payload_on_ground_at_start``.
- ``zones``: list of ``{kind: 'obstacle' | 'wind', start_s, end_s, path_error_max_m,
  formation_error_max_m}`` in time order.
- ``wind_onset_s``; ``scene`` (``boxes``, ``cylinders`` packed rows, ``ground_height_m``,
  ``payload_edge_m``, ``vehicle_radius_m``, ``distance_min_m``, ``path_points_m``).
- ``thresholds``; ``checks`` (name -> ``{passed, value, threshold}``); ``passed`` (all checks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

from nsb_transport.analysis import metrics_kernel
from nsb_transport.world import Box, World

BODY_CLASSES = ("vehicles", "cables", "payload")
ZONE_OBSTACLE, ZONE_WIND = "obstacle", "wind"
_RHO_CHANGE_TOL = 1e-9  # a load-share target that moves by more than this is a change


class StatusLike(Protocol):
    """What ``RunMetrics.on_controller`` reads from a controller update
    (``nsb_transport.control.controller.ControllerStatus`` has it all)."""

    path_error_m: float
    formation_error_m: np.ndarray
    measured_shares: np.ndarray
    load_shares: np.ndarray
    pair_distance_m: np.ndarray
    fictitious_force_world: np.ndarray


@dataclass(frozen=True)
class ResultThresholds:
    """The paper's Section VII result as pass/fail thresholds (issue 4).

    path_progress_min: fraction of the path [-] the payload's closest point must reach; default
        0.99 (the end slow-down of (8) makes the last metres asymptotic).
    contacts_max: obstacle contact events allowed; default 0.
    distance_tolerance_m: how far [m] the smallest x-y vehicle distance may dip below d_min;
        default 0.0 (task 1 of (15) acts only once d_ij < d_min, so any dip is visible).
    path_rms_max_m: payload path error RMS [m] outside the obstacle and wind zones; default 0.5.
    formation_rms_max_m: formation error RMS over the whole run and all vehicles [m]; default 0.5.
    share_error_max_pp: largest |f_i / sum f - rho_i| on steady segments [percentage points];
        default 5.0.
    """

    path_progress_min: float = 0.99
    contacts_max: int = 0
    distance_tolerance_m: float = 0.0
    path_rms_max_m: float = 0.5
    formation_rms_max_m: float = 0.5
    share_error_max_pp: float = 5.0

    def __post_init__(self) -> None:
        if not 0.0 < self.path_progress_min <= 1.0:
            raise ValueError(
                f"ResultThresholds.path_progress_min must be in (0, 1], got {self.path_progress_min}"
            )
        if int(self.contacts_max) != self.contacts_max or self.contacts_max < 0:
            raise ValueError(
                f"ResultThresholds.contacts_max must be an integer >= 0, got {self.contacts_max}"
            )
        for name in ("distance_tolerance_m", "path_rms_max_m", "formation_rms_max_m", "share_error_max_pp"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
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
    intervals_s: np.ndarray, margin_s: float, t_min_s: float = -math.inf, t_max_s: float = math.inf
) -> np.ndarray:
    """Intervals (k, 2) [s] widened by ``margin_s`` on both sides, clipped to
    [t_min_s, t_max_s] and merged where they overlap or touch; sorted (j, 2), j <= k."""
    if margin_s < 0.0:
        raise ValueError(f"margin_s must be >= 0 [s], got {margin_s}")
    spans = np.asarray(intervals_s, dtype=float).reshape(-1, 2)
    if spans.size == 0:
        return np.empty((0, 2))
    spans = spans[np.argsort(spans[:, 0])]
    low = np.clip(spans[:, 0] - margin_s, t_min_s, t_max_s)
    high = np.clip(spans[:, 1] + margin_s, t_min_s, t_max_s)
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

    distance_min_m: d_min of task 1 (15) [m], compared with the smallest x-y vehicle distance.
    world: ground and obstacles; clearances and contacts are per obstacle of ``world.obstacles``.
    vehicle_radius_m: a vehicle is a sphere of this radius [m] (rotor disc radius is a fair
        choice) for clearance and contact.
    payload_edge_m: payload cube edge [m]; the payload counts as a sphere of half this edge.
    wind_onset_s: wind start [s], or None without wind.
    wind_settle_s: the window [onset, onset + wind_settle_s] [s] is excluded from the
        "outside zones" statistics; default 20.0 (issue 4).
    obstacle_margin_s: obstacle-activity intervals are widened by this on both sides [s] to form
        the obstacle zones (the errors build up and decay around the LiDAR activity); default 5.0.
    steady_after_change_s: load shares count as steady this long [s] after each rho change (and
        after the start); default 10.0 (about ten time constants of the altitude loop of (7)).
    thresholds: the pass/fail thresholds of ``checks``.
    obstacle_names: a label per obstacle of ``world.obstacles`` for the summary (default
        "obstacle k").

    Feed ``on_controller`` at the controller rate and ``on_physics`` at the physics-sampling rate,
    in increasing time; call ``summary`` at the end (also after an interruption).
    """

    def __init__(
        self,
        n_vehicles: int,
        distance_min_m: float,
        world: World,
        vehicle_radius_m: float,
        payload_edge_m: float,
        wind_onset_s: float | None,
        wind_settle_s: float = 20.0,
        obstacle_margin_s: float = 5.0,
        steady_after_change_s: float = 10.0,
        thresholds: ResultThresholds = ResultThresholds(),  # noqa: B008  (frozen, immutable)
        obstacle_names: tuple[str, ...] | None = None,
    ) -> None:
        if int(n_vehicles) != n_vehicles or n_vehicles < 1:
            raise ValueError(f"RunMetrics: n_vehicles must be an integer >= 1, got {n_vehicles!r}")
        if not isinstance(world, World):
            raise ValueError(f"RunMetrics: world must be a nsb_transport.world.World, got {world!r}")
        if wind_onset_s is not None:
            _positive(wind_onset_s, "wind_onset_s", allow_zero=True)
        self.n_vehicles = int(n_vehicles)
        self.distance_min_m = _positive(distance_min_m, "distance_min_m")
        self.world = world
        self.vehicle_radius_m = _positive(vehicle_radius_m, "vehicle_radius_m", allow_zero=True)
        self.payload_edge_m = _positive(payload_edge_m, "payload_edge_m")
        self.wind_onset_s = None if wind_onset_s is None else float(wind_onset_s)
        self.wind_settle_s = _positive(wind_settle_s, "wind_settle_s", allow_zero=True)
        self.obstacle_margin_s = _positive(obstacle_margin_s, "obstacle_margin_s", allow_zero=True)
        self.steady_after_change_s = _positive(
            steady_after_change_s, "steady_after_change_s", allow_zero=True
        )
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
        self._obstacle_active: list[np.ndarray] = []

        # Physics-rate running extremes and contact states.
        n_obstacles = len(world.obstacles)
        self._physics_samples = 0
        self._physics_t_last = -math.inf
        self._clearance = np.full((n_obstacles, len(BODY_CLASSES)), math.inf)
        self._in_contact = np.zeros((n_obstacles, len(BODY_CLASSES)), dtype=bool)
        self._contacts = np.zeros((n_obstacles, len(BODY_CLASSES)), dtype=np.int64)
        self._payload_on_ground: bool | None = None
        self._payload_on_ground_at_start = False
        self._payload_ground_contacts = 0
        self._min_xy = math.inf
        self._min_xy_t = math.nan
        self._min_3d = math.inf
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
        distances [m], and obstacle activity (a vehicle whose fictitious force (9) is non-zero,
        i.e. whose LiDAR sees an obstacle between D_min and D_max)."""
        if self._t and t_s <= self._t[-1]:
            raise ValueError(f"RunMetrics.on_controller: t_s must increase, got {t_s} after {self._t[-1]}")
        force = np.asarray(status.fictitious_force_world, dtype=float).reshape(self.n_vehicles, 3)
        self._t.append(float(t_s))
        self._path_error.append(float(status.path_error_m))
        self._formation_error.append(self._vector(status.formation_error_m, "status.formation_error_m"))
        self._shares.append(self._vector(status.measured_shares, "status.measured_shares"))
        self._rho.append(self._vector(status.load_shares, "status.load_shares"))
        self._obstacle_active.append(np.any(force != 0.0, axis=1))
        self._pair_distances(t_s, np.asarray(status.pair_distance_m, dtype=float).reshape(-1))

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the sample kernel without recording anything."""
        metrics_kernel.physics_sample(
            np.zeros((self.n_vehicles, 3)), self._no_points, np.zeros(3), 0.0, 0.0,
            self.world.boxes, self.world.cylinders, self._sample_clearance,
        )  # fmt: skip

    def on_physics(
        self,
        t_s: float,
        vehicle_pos: np.ndarray,
        cable_mass_pos: np.ndarray | None,
        payload_pos: np.ndarray | None,
    ) -> None:
        """One physics sample at ``t_s`` [s]: vehicle positions (n, 3), cable point masses
        (n, M, 3) or None, payload position (3,) or None [m, ENU]. Updates the smallest vehicle
        distances and, per obstacle and body class, the smallest clearance (vehicles minus
        ``vehicle_radius_m``, payload minus half its edge) and the contact events (a class
        entering contact with an obstacle; a contact already there at the first sample counts)."""
        if t_s <= self._physics_t_last:
            raise ValueError(
                f"RunMetrics.on_physics: t_s must increase, got {t_s} after {self._physics_t_last}"
            )
        self._physics_t_last = float(t_s)
        self._physics_samples += 1
        vehicles = np.ascontiguousarray(vehicle_pos, dtype=float).reshape(self.n_vehicles, 3)
        cables = (
            self._no_points if cable_mass_pos is None else np.ascontiguousarray(cable_mass_pos, dtype=float)
        )
        payload = self._no_payload if payload_pos is None else np.ascontiguousarray(payload_pos, dtype=float)
        half_edge = 0.5 * self.payload_edge_m
        if payload_pos is not None:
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
        """(kind, start [s], end [s]) of the obstacle zones (union of the obstacle-activity
        intervals widened by ``obstacle_margin_s``) and the wind-settle window, clipped to the
        run [first controller sample, ``t_end_s`` or the last sample], in time order."""
        if not self._t:
            return []
        t = np.asarray(self._t)
        t_end = float(t[-1] if t_end_s is None else max(t_end_s, t[-1]))
        active = np.any(np.asarray(self._obstacle_active), axis=1)
        spans = widen_and_merge(active_intervals(t, active), self.obstacle_margin_s, float(t[0]), t_end)
        zones = [(ZONE_OBSTACLE, float(a), float(b)) for a, b in spans]
        if self.wind_onset_s is not None and self.wind_onset_s <= t_end:
            zones.append((ZONE_WIND, self.wind_onset_s, min(self.wind_onset_s + self.wind_settle_s, t_end)))
        return sorted(zones, key=lambda zone: zone[1])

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
        second real-time factor. path_progress: s / L of the payload's closest path point [-].
        path_points_m: samples of the reference path (k, 3) [m] stored in ``scene`` for the
        figures (``nsb_transport.analysis.figures``).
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

        steady = outside & steady_mask(t, rho, self.steady_after_change_s) & (shares.sum(axis=1) > 0.0)
        share_error = share_error_pp(shares[steady], rho[steady])
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0

        completed = bool(complete and path_progress >= th.path_progress_min)
        path_rms_outside = rms(path_error[outside])
        formation_rms = rms(formation)
        share_max = float(share_error.max()) if share_error.size else math.nan
        contacts = int(self._contacts.sum())
        distance_ok = bool(self._min_xy >= self.distance_min_m - th.distance_tolerance_m)

        def check(passed: bool, value: float, threshold: float) -> dict[str, Any]:
            return {"passed": bool(passed), "value": value, "threshold": threshold}

        checks = {
            "path_completed": check(completed, path_progress, th.path_progress_min),
            "zero_contacts": check(contacts <= th.contacts_max, contacts, th.contacts_max),
            "distance_respected": check(
                distance_ok, self._min_xy, self.distance_min_m - th.distance_tolerance_m
            ),
            "path_rms_outside_zones": check(
                path_rms_outside <= th.path_rms_max_m, path_rms_outside, th.path_rms_max_m
            ),
            "formation_rms": check(
                formation_rms <= th.formation_rms_max_m, formation_rms, th.formation_rms_max_m
            ),
            "load_shares": check(share_max <= th.share_error_max_pp, share_max, th.share_error_max_pp),
        }
        obstacles = [
            {
                "name": self._obstacle_name(k),
                "kind": "box" if isinstance(obstacle, Box) else "cylinder",
                **{cls: self._clearance[k, c] for c, cls in enumerate(BODY_CLASSES)},
            }
            for k, obstacle in enumerate(self.world.obstacles)
        ]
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
            "time_to_complete_s": float(sim_time_s) if completed else math.nan,
            "n_vehicles": n,
            "samples": {"controller": int(t.size), "physics": self._physics_samples},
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
            "distance": {
                "min_xy_m": self._min_xy,
                "min_xy_t_s": self._min_xy_t,
                "min_3d_m": self._min_3d,
                "distance_min_m": self.distance_min_m,
                "respected": distance_ok,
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
            "wind_onset_s": self.wind_onset_s,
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
            "passed": all(c["passed"] for c in checks.values()),
        }
        return _json_value(result)


def _path_points(points: Sequence | np.ndarray) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"RunMetrics.summary: path_points_m must have shape (k, 3) [m], got {array.shape}")
    return array
