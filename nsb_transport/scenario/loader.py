"""Load and validate a scenario file (YAML; reference in ``scenarios/README.md``).

``load_scenario(path)`` reads the file, checks every key and value, and builds the ``Scenario``
the runner needs. Every problem raises one ``ScenarioError`` (a ``ValueError``) whose message
is a single line naming the file, the key path and what is wrong, e.g.
``paper.yaml: path.r: must be a number > 0, got 'abc'``.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import re
from pathlib import Path as FilePath
from typing import Any

import numpy as np
import yaml

from nsb_transport.cables.cable_params import AirGroundParams, CableParams, CableSystemParams, PayloadParams
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.control.objectives import Formation, LoadShares
from nsb_transport.control.xcell_adaptation import XCellAdaptationParams
from nsb_transport.paths.paths import HelixPath, LinePath, Path, circle_path, figure_eight_path, waypoint_path
from nsb_transport.scenario.schema import (
    END_OF_PATH_MARGIN_S,
    END_OF_PATH_TIME_FACTOR,
    FORMATION_RAMP_S,
    HOVER_LINE_LENGTH_M,
    RHO_RAMP_S,
    RecordRates,
    Scenario,
    TimedChange,
    TimedValue,
)
from nsb_transport.sensors.lidar import LidarParams
from nsb_transport.sim.closed_loop import LoopRates
from nsb_transport.sim.testbed import TestbedParams
from nsb_transport.vehicles.xcell60_params import XCellParams
from nsb_transport.wind.wind import ConstantWind, DiscreteGust, NoWind, WindSum
from nsb_transport.world.obstacles import Box, Cylinder, World

SHARE_SUM_TOLERANCE = 1e-6
"""|sum(rho) - 1| allowed [-] (the same tolerance as ``LoadShares``)."""
CABLE_CHECK_SAMPLES = 20
"""Points per straight cable segment checked against the obstacles at the start."""
TRANSITION_CHECK_SAMPLES = 50
"""Instants per formation blend at which the inter-vehicle distance is checked."""

CABLE_ANGLE_MAX_DEG = 50.0
"""Largest angle [deg] of a cable from the vertical in the formation (payload under the centroid).
Steeper cables pull their vehicle inward by more than 1.2x their share of the weight; the
formation task (14) does not know the cable as a constraint, and a vehicle pulled inward and up
along its taut cable cannot return outward (seen at 68 deg: 8 vehicles, 4.4 m from the centroid
on 4.8 m cables, held 3 m inside the formation until they collided)."""
THRUST_USABLE_FRACTION = 0.65
"""Share of the main rotor's thrust limit T_max a vehicle may need to hover with its load [-].
T_max = C_T,max rho (Omega_nom R)^2 pi R^2 ([H] Eq. 15.7; xcell60-model.md 1.2: 2.5 m g; 200 N
with Table 15.1 at the paper's air, ``main_rotor_thrust_max_n``). The model runs out earlier: in
hover the collective (0.183 rad) saturates and the engine (2000 W) reaches full throttle at
~165-170 N, 0.82-0.85 T_max (computed with ``vehicles.trim.hover_trim`` under a vertical load).
0.65 (130 N: 50 N of load on an 8.2 kg X-Cell) keeps ~20 % of T_max and ~20 % of collective for
climbs, turns, gusts and load-share transients."""

TOP_LEVEL_KEYS = (
    "name",
    "duration",
    "vehicles",
    "formation",
    "rho",
    "payload",
    "cable",
    "path",
    "obstacles",
    "wind",
    "lidar",
    "controller",
    "adaptation",
    "helicopter",
    "environment",
    "testbed",
    "record",
)
PATH_KEYS = {
    "figure_eight": ("r", "base_height"),
    "line": ("start", "end"),
    "circle": ("center", "radius", "start_angle"),
    "helix": ("center", "radius", "climb_per_turn", "turns", "start_angle"),
    "waypoints": ("points",),
    "hover": ("point", "heading"),
}
PAYLOAD_FIELDS = {"mass": "mass_kg", "edge": "edge_m", "drag_coefficient": "drag_coefficient"}
CABLE_FIELDS = {
    "length": "length_m",
    "masses": "n_masses",
    "link_mass": "link_mass_kg",
    "diameter": "diameter_m",
    "drag_coefficient": "drag_coefficient",
    "spring_rate": "spring_rate_n_m",
    "spring_damping": "spring_damping_n_s_m",
    "damping_along_link": "damping_along_link",
}
REJECTED_KEYS = {
    "seed": "has no effect (nothing in the simulation is random); remove it",
}
"""Keys a scenario file once took that do nothing, with the reason given when one is used."""
VEHICLES_KEYS = ("count", "positions", "height_above_payload", "yaw")
FORMATION_KEYS = ("side", "orientation", "offsets", "changes")
FORMATION_CHANGE_KEYS = ("at", "ramp", "side", "orientation", "offsets")
RHO_KEYS = ("shares", "changes")
RHO_CHANGE_KEYS = ("at", "ramp", "shares")
BOX_KEYS = ("center", "size", "name")
CYLINDER_KEYS = ("center", "radius", "height", "z_min", "name")
WIND_KEYS = ("velocity", "toward", "speed", "start", "end", "gusts")
GUST_KEYS = ("peak", "start", "duration")
ADAPTATION_LOOP_KEYS = ("rate_hz",)
"""``adaptation`` keys that are not ``XCellAdaptationParams`` fields: the stage's rate is the
loop's (``LoopRates.adaptation_hz``), the adapter only sees each period's dt."""
RECORD_FIELDS = {
    "states_hz": "states_hz",
    "viewer_hz": "viewer_hz",
    "scans_hz": "scans_hz",
    "markers_hz": "markers_hz",
}


class ScenarioError(ValueError):
    """A scenario file that cannot be used: ``source`` (file name), ``key`` (key path such as
    ``path.r`` or ``obstacles[1].box.size``, empty for the whole file), ``problem``, and ``line``
    (1-based line of a YAML syntax error or duplicate key, else None)."""

    def __init__(self, source: str, key: str, problem: str, line: int | None = None) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        self.line = line
        super().__init__(f"{source}: {key}: {problem}" if key else f"{source}: {problem}")


class _InvalidError(Exception):
    """Raised while checking; ``load_scenario`` adds the file name."""

    def __init__(self, key: str, problem: str, line: int | None = None) -> None:
        super().__init__(key, problem)
        self.key = key
        self.problem = problem
        self.line = line


# --------------------------------------------------------------------------- YAML reading


class StrictYamlLoader(yaml.SafeLoader):
    """Safe loader that rejects duplicate keys and reads 1e4 as a float (YAML 1.1 wants 1.0e+4)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, list | dict):
                continue  # unhashable: the base class reports it
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)


StrictYamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _read_yaml(path: FilePath) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _InvalidError("", f"file not found: {path}") from None
    except OSError as error:
        raise _InvalidError("", f"cannot read the file: {error.strerror}") from None
    try:
        return yaml.load(text, Loader=StrictYamlLoader)  # a SafeLoader subclass: no arbitrary objects
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error)
        context = getattr(error, "context", None)
        detail = f"{problem} ({context})" if context else problem
        line = mark.line + 1 if mark is not None else None
        raise _InvalidError("", f"{where}YAML syntax error: {' '.join(str(detail).split())}", line) from None


# --------------------------------------------------------------------------- value checks


def _join(key: str, sub: str | int) -> str:
    if isinstance(sub, int):
        return f"{key}[{sub}]"
    return f"{key}.{sub}" if key else sub


def _suggest(word: str, known: list[str] | tuple[str, ...]) -> str:
    close = difflib.get_close_matches(str(word), list(known), n=1, cutoff=0.5)
    return f"; did you mean '{close[0]}'?" if close else f"; known keys: {', '.join(known)}"


def _mapping(
    value: Any, key: str, known: tuple[str, ...] | list[str], required: tuple[str, ...] = ()
) -> dict:
    """The mapping at ``key`` (None counts as empty), with only known and all required keys."""
    if value is None:
        value = {}
    if not isinstance(value, dict):
        raise _InvalidError(key, f"must be a mapping of keys to values, got {value!r}")
    for name in value:
        if name not in known:
            raise _InvalidError(_join(key, str(name)), f"unknown key{_suggest(name, known)}")
    for name in required:
        if name not in value:
            raise _InvalidError(_join(key, name), "missing required key")
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number(value: Any, key: str, low: float | None = None, low_open: bool = False) -> float:
    """A finite number, optionally > low (``low_open``) or >= low."""
    ok = _is_number(value) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if not ok:
        bound = "" if low is None else f" {'>' if low_open else '>='} {low:g}"
        raise _InvalidError(key, f"must be a finite number{bound}, got {value!r}")
    return float(value)


def _integer(value: Any, key: str, low: int) -> int:
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
        raise _InvalidError(key, f"must be an integer >= {low}, got {value!r}")
    return value


def _vector(value: Any, key: str, length: int) -> np.ndarray:
    """A list of ``length`` finite numbers."""
    if not (isinstance(value, list | tuple) and len(value) == length):
        raise _InvalidError(key, f"must be a list of {length} numbers, got {value!r}")
    return np.array([_number(v, _join(key, i)) for i, v in enumerate(value)])


def _points(value: Any, key: str, dim: int, min_count: int = 1) -> np.ndarray:
    """A list of points, each a list of ``dim`` numbers: (k, dim)."""
    if not (isinstance(value, list) and len(value) >= min_count):
        raise _InvalidError(
            key, f"must be a list of at least {min_count} points [{dim} numbers each], got {value!r}"
        )
    return np.array([_vector(p, _join(key, i), dim) for i, p in enumerate(value)])


def _string(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _InvalidError(key, f"must be a non-empty string, got {value!r}")
    return value


def _coerce_like(default: Any, value: Any, key: str) -> Any:
    """``value`` checked against the type of a dataclass field's ``default``."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise _InvalidError(key, f"must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise _InvalidError(key, f"must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if not _is_number(value):
            raise _InvalidError(key, f"must be a number, got {value!r}")
        return float(value)
    if isinstance(default, tuple):
        if not (isinstance(value, list | tuple) and len(value) == len(default)):
            raise _InvalidError(key, f"must be a list of {len(default)} values, got {value!r}")
        return tuple(
            _coerce_like(d, v, _join(key, i)) for i, (d, v) in enumerate(zip(default, value, strict=True))
        )
    if isinstance(default, str):
        return _string(value, key)
    return value


def _build(cls: type, kwargs: dict[str, Any], key: str, field_keys: dict[str, str]) -> Any:
    """``cls(**kwargs)``; its ValueError is re-raised naming the key of the field it mentions
    (``field_keys`` maps field names to YAML keys)."""
    try:
        return cls(**kwargs)
    except ValueError as error:
        message = str(error)
        hits = []
        for field_name, yaml_key in field_keys.items():
            match = re.search(rf"(?<!\w){re.escape(field_name)}\b", message)
            if match:
                hits.append((field_name not in kwargs, match.start(), yaml_key))
        where = _join(key, min(hits)[2]) if hits else key
        raise _InvalidError(where, message) from None


def _dataclass_section(
    cls: type,
    value: Any,
    key: str,
    names: dict[str, str] | None = None,
    reserved: dict[str, str] | None = None,
    extra: dict[str, Any] | None = None,
) -> Any:
    """An instance of dataclass ``cls`` from the mapping at ``key``: library defaults, overridden
    by the mapping. ``names`` maps YAML keys to field names (default: the field names themselves);
    ``reserved`` maps YAML keys that must be set elsewhere to the reason; ``extra`` holds field
    values set by the loader (overridden by the file)."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    names = names if names is not None else {name: name for name in fields}
    reserved = reserved or {}
    section = _mapping(value, key, list(names) + list(reserved))
    kwargs = dict(extra or {})
    for yaml_key, item in section.items():
        if yaml_key in reserved:
            raise _InvalidError(_join(key, yaml_key), reserved[yaml_key])
        field = fields[names[yaml_key]]
        kwargs[field.name] = _coerce_like(field.default, item, _join(key, yaml_key))
    return _build(cls, kwargs, key, {field: yaml_key for yaml_key, field in names.items()})


def _timed_changes(
    value: Any, key: str, known: tuple[str, ...], required: tuple[str, ...], default_ramp_s: float
) -> list[tuple[dict, float, float]]:
    """The ``changes`` list: (entry, at_s, ramp_s), each starting after the previous one ended."""
    if value is None:
        return []
    if not isinstance(value, list):
        raise _InvalidError(key, f"must be a list of {{at: t, ...}} entries, got {value!r}")
    out: list[tuple[dict, float, float]] = []
    for i, entry in enumerate(value):
        entry_key = _join(key, i)
        entry = _mapping(entry, entry_key, ("at", "ramp", *known), required=("at", *required))
        if not set(entry) & set(known):
            raise _InvalidError(entry_key, f"changes nothing; give one of {', '.join(known)}")
        at_s = _number(entry["at"], _join(entry_key, "at"), 0.0)
        ramp_s = _number(entry.get("ramp", default_ramp_s), _join(entry_key, "ramp"), 0.0)
        if out:
            _, previous_at_s, previous_ramp_s = out[-1]
            if at_s <= previous_at_s or at_s < previous_at_s + previous_ramp_s:
                raise _InvalidError(
                    _join(entry_key, "at"),
                    f"must be after the previous change and its ramp (at {previous_at_s:g} s + ramp "
                    f"{previous_ramp_s:g} s), got {at_s:g}",
                )
        out.append((entry, at_s, ramp_s))
    return out


# --------------------------------------------------------------------------- sections


def _path(value: Any) -> tuple[Path, str, float | None]:
    """The path, its type and the file's nu_max [m/s] (None: library default)."""
    if not isinstance(value, dict):
        raise _InvalidError("path", f"must be a mapping with a 'type', got {value!r}")
    if "type" not in value:
        raise _InvalidError("path.type", f"missing required key (one of {', '.join(PATH_KEYS)})")
    kind = value["type"]
    if kind not in PATH_KEYS:
        raise _InvalidError("path.type", f"unknown path type {kind!r}{_suggest(kind, tuple(PATH_KEYS))}")
    required = {
        "line": ("start", "end"),
        "circle": ("center", "radius"),
        "helix": ("center", "radius"),
        "waypoints": ("points",),
        "hover": ("point",),
    }.get(kind, ())
    spec = _mapping(value, "path", ("type", "nu_max", *PATH_KEYS[kind]), required)
    nu_max = _number(spec["nu_max"], "path.nu_max", 0.0, low_open=True) if "nu_max" in spec else None
    start_angle = math.radians(_number(spec.get("start_angle", 0.0), "path.start_angle"))
    if kind == "figure_eight":
        radius = _number(spec.get("r", 60.0), "path.r", 0.0, low_open=True)
        return (
            figure_eight_path(radius, _number(spec.get("base_height", 8.0), "path.base_height")),
            kind,
            nu_max,
        )
    if kind == "line":
        start, end = _vector(spec["start"], "path.start", 3), _vector(spec["end"], "path.end", 3)
        if np.array_equal(start, end):
            raise _InvalidError("path.end", "must differ from path.start")
        return LinePath(start, end), kind, nu_max
    if kind == "circle":
        center = _vector(spec["center"], "path.center", 3)
        radius = _number(spec["radius"], "path.radius", 0.0, low_open=True)
        return circle_path(center, radius, start_angle), kind, nu_max
    if kind == "helix":
        center = _vector(spec["center"], "path.center", 3)
        radius = _number(spec["radius"], "path.radius", 0.0, low_open=True)
        climb = _number(spec.get("climb_per_turn", 0.0), "path.climb_per_turn")
        turns = _number(spec.get("turns", 1.0), "path.turns", 0.0, low_open=True)
        return HelixPath(center, radius, climb, turns, start_angle), kind, nu_max
    if kind == "waypoints":
        points = _points(spec["points"], "path.points", 3, min_count=2)
        if np.any(np.all(np.diff(points, axis=0) == 0.0, axis=1)):
            raise _InvalidError("path.points", "consecutive waypoints must differ")
        return waypoint_path(points), kind, nu_max
    point = _vector(spec["point"], "path.point", 3)
    heading = math.radians(_number(spec.get("heading", 0.0), "path.heading"))
    direction = np.array([math.cos(heading), math.sin(heading), 0.0])
    return LinePath(point, point + HOVER_LINE_LENGTH_M * direction), kind, nu_max


def _polygon_or_offsets(entry: dict, key: str, n: int, polygon: dict[str, float]) -> np.ndarray:
    """Offsets (n, 2) [m] of one formation entry; ``polygon`` holds the side [m] and orientation
    [deg] in force, updated in place when the entry gives them."""
    if "offsets" in entry:
        if "side" in entry or "orientation" in entry:
            raise _InvalidError(key, "give either offsets or side/orientation, not both")
        offsets = _points(entry["offsets"], _join(key, "offsets"), 2)
        if offsets.shape[0] != n:
            raise _InvalidError(_join(key, "offsets"), f"{offsets.shape[0]} offsets for {n} vehicles")
        mean = offsets.mean(axis=0)
        if np.any(np.abs(mean) > 1e-6):
            raise _InvalidError(
                _join(key, "offsets"),
                f"must have zero mean (positions relative to the centroid), mean is {mean.round(6).tolist()}",
            )
        return offsets
    if "side" in entry:
        polygon["side"] = _number(entry["side"], _join(key, "side"), 0.0, low_open=True)
    if "orientation" in entry:
        polygon["orientation"] = _number(entry["orientation"], _join(key, "orientation"))
    if n < 2:
        raise _InvalidError(key, f"a regular polygon needs at least 2 vehicles, got {n}; give offsets")
    shape = Formation.regular_polygon(n, polygon["side"], math.radians(polygon["orientation"]))
    return shape.offsets_m(0.0)


def _closest_pair(offsets: np.ndarray) -> tuple[float, int, int]:
    """Smallest x-y distance [m] between two rows of (n, 2+) and the pair (i, j)."""
    diff = offsets[:, None, :2] - offsets[None, :, :2]
    dist = np.linalg.norm(diff, axis=2) + np.diag(np.full(len(offsets), np.inf))
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    return float(dist[i, j]), int(min(i, j)), int(max(i, j))


def _formation(value: Any, n: int, d_min_m: float) -> tuple[Formation, TimedValue]:
    section = _mapping(value, "formation", FORMATION_KEYS)
    polygon = {"side": 4.0, "orientation": 180.0 / max(n, 1)}
    initial = _polygon_or_offsets(section, "formation", n, polygon)
    keys = ["formation"]
    changes = []
    for entry, at_s, ramp_s in _timed_changes(
        section.get("changes"), "formation.changes", FORMATION_CHANGE_KEYS[2:], (), FORMATION_RAMP_S
    ):
        entry_key = _join("formation.changes", len(changes))
        changes.append(TimedChange(at_s, ramp_s, _polygon_or_offsets(entry, entry_key, n, polygon)))
        keys.append(entry_key)
    timed = TimedValue(initial, tuple(changes))
    if n >= 2:
        checks = [(keys[0], "in this formation", initial)]
        previous = initial
        for key, change in zip(keys[1:], changes, strict=True):
            for w in np.linspace(0.0, 1.0, TRANSITION_CHECK_SAMPLES if change.ramp_s > 0 else 2):
                checks.append((key, "during this change", previous + w * (change.value - previous)))
            previous = change.value
        for key, when, offsets in checks:
            distance, i, j = _closest_pair(offsets)
            if distance < d_min_m:
                raise _InvalidError(
                    key,
                    f"vehicles {i} and {j} come {distance:.3g} m apart {when}, closer than "
                    f"controller.distance_min_m + distance_band_m = {d_min_m:g} m (task 1 acts there)",
                )
    if not changes:
        return Formation(initial), timed
    return Formation(timed, offset_rates=timed.rate), timed


def _shares(value: Any, key: str, n: int) -> np.ndarray:
    if value == "even":
        return np.full(n, 1.0 / n)
    if not isinstance(value, list):
        raise _InvalidError(key, f"must be 'even' or a list of {n} shares, got {value!r}")
    if len(value) != n:
        raise _InvalidError(key, f"{len(value)} shares for {n} vehicles")
    rho = np.array([_number(v, _join(key, i)) for i, v in enumerate(value)])
    if np.any(rho <= 0.0):
        raise _InvalidError(key, f"every share must be > 0, got {rho.tolist()}")
    if abs(rho.sum() - 1.0) > SHARE_SUM_TOLERANCE:
        raise _InvalidError(key, f"shares must sum to 1, got sum {rho.sum():.9g} for {rho.tolist()}")
    return rho


def _load_shares(value: Any, n: int) -> tuple[LoadShares, TimedValue]:
    if value is None or isinstance(value, list | str):
        rho = _shares("even" if value is None else value, "rho", n)
        return LoadShares(rho, n, SHARE_SUM_TOLERANCE), TimedValue(rho)
    section = _mapping(value, "rho", RHO_KEYS)
    initial = _shares(section.get("shares", "even"), "rho.shares", n)
    changes = tuple(
        TimedChange(at_s, ramp_s, _shares(entry["shares"], _join(_join("rho.changes", i), "shares"), n))
        for i, (entry, at_s, ramp_s) in enumerate(
            _timed_changes(
                section.get("changes"), "rho.changes", RHO_CHANGE_KEYS[2:], ("shares",), RHO_RAMP_S
            )
        )
    )
    timed = TimedValue(initial, changes)
    if not changes:
        return LoadShares(initial, n, SHARE_SUM_TOLERANCE), timed
    return LoadShares(timed, n, SHARE_SUM_TOLERANCE), timed


def _vehicles_start(
    value: dict,
    n: int,
    path: Path,
    formation_offsets: np.ndarray,
    cable: CableParams,
    heli: XCellParams,
    d_min_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """(vehicle c.g. (n, 3), yaw (n,), payload (3,), key of the start) [m, rad], ENU."""
    length = cable.length_m
    joint = heli.joint_offset_m
    if "positions" in value:
        if "height_above_payload" in value:
            raise _InvalidError(
                "vehicles.height_above_payload", "only for the start formation, not with positions"
            )
        positions = _points(value["positions"], "vehicles.positions", 3)
        if positions.shape[0] != n:
            raise _InvalidError("vehicles.positions", f"{positions.shape[0]} positions for count {n}")
        start_key = "vehicles.positions"
        if n >= 2:
            distance, i, j = _closest_pair(positions)
            if distance < d_min_m:
                raise _InvalidError(
                    start_key,
                    f"vehicles {i} and {j} start {distance:.3g} m apart (x-y), closer than "
                    f"controller.distance_min_m = {d_min_m:g} m",
                )
        centroid = positions[:, :2].mean(axis=0)
        horizontal = np.linalg.norm(positions[:, :2] - centroid, axis=1)
        far = int(np.argmax(horizontal))
        if horizontal[far] >= length:
            raise _InvalidError(
                start_key,
                f"vehicle {far} is {horizontal[far]:.3g} m from the vehicles' centroid horizontally; the "
                f"payload cannot hang under all of them on cable.length = {length:g} m",
            )
        # The lowest point under the centroid within one cable length of every joint.
        payload_z = float(np.max(positions[:, 2] - joint - np.sqrt(length**2 - horizontal**2)))
        payload = np.array([centroid[0], centroid[1], payload_z])
    else:
        payload = np.asarray(path.position(0.0), dtype=float)
        start_key = "path"
        horizontal_max = float(np.max(np.linalg.norm(formation_offsets, axis=1)))
        hang_m = math.sqrt(max(length**2 - horizontal_max**2, 0.0)) + joint
        if "height_above_payload" in value:
            key = "vehicles.height_above_payload"
            height = _number(value["height_above_payload"], key, 0.0, low_open=True)
            if height > hang_m + 1e-9:
                raise _InvalidError(
                    key,
                    f"{height:g} m is beyond the cables' reach: at most {hang_m:.3g} m (cable.length "
                    f"{length:g} m, {horizontal_max:.3g} m from the centroid, joint {joint:g} m under "
                    "the c.g.)",
                )
        else:
            height = hang_m
        positions = np.column_stack((payload[:2] + formation_offsets, np.full(n, payload[2] + height)))
    yaw_value = value.get("yaw", "path")
    if yaw_value == "path":
        tangent = np.asarray(path.tangent(0.0), dtype=float)
        yaw = np.full(n, math.atan2(tangent[1], tangent[0]))
    elif isinstance(yaw_value, list):
        if len(yaw_value) != n:
            raise _InvalidError("vehicles.yaw", f"{len(yaw_value)} headings for count {n}")
        yaw = np.radians([_number(v, _join("vehicles.yaw", i)) for i, v in enumerate(yaw_value)])
    elif _is_number(yaw_value):
        yaw = np.full(n, math.radians(_number(yaw_value, "vehicles.yaw")))
    else:
        raise _InvalidError(
            "vehicles.yaw", f"must be 'path', a heading [deg] or a list of {n} headings, got {yaw_value!r}"
        )
    return positions, yaw, payload, start_key


def _obstacles(value: Any, ground_m: float) -> tuple[list[Box | Cylinder], list[str]]:
    if value is None:
        return [], []
    if not isinstance(value, list):
        raise _InvalidError(
            "obstacles", f"must be a list of {{box: ...}} / {{cylinder: ...}} entries, got {value!r}"
        )
    obstacles: list[Box | Cylinder] = []
    names = []
    for i, entry in enumerate(value):
        key = _join("obstacles", i)
        entry = _mapping(entry, key, ("box", "cylinder"))
        if len(entry) != 1:
            raise _InvalidError(key, "must have exactly one key, 'box' or 'cylinder'")
        kind, spec = next(iter(entry.items()))
        key = _join(key, kind)
        if kind == "box":
            spec = _mapping(spec, key, BOX_KEYS, required=("center", "size"))
            center = _vector(spec["center"], _join(key, "center"), 3)
            size = _vector(spec["size"], _join(key, "size"), 3)
            if np.any(size <= 0.0):
                raise _InvalidError(_join(key, "size"), f"every edge must be > 0 [m], got {size.tolist()}")
            obstacles.append(Box(tuple(center), tuple(size)))
        else:
            spec = _mapping(spec, key, CYLINDER_KEYS, ("center", "radius", "height"))
            obstacles.append(
                Cylinder(
                    tuple(_vector(spec["center"], _join(key, "center"), 2)),
                    _number(spec["radius"], _join(key, "radius"), 0.0, low_open=True),
                    height_m=_number(spec["height"], _join(key, "height"), 0.0, low_open=True),
                    z_min_m=_number(spec.get("z_min", ground_m), _join(key, "z_min")),
                )
            )
        names.append(_string(spec["name"], _join(key, "name")) if "name" in spec else f"{kind} {i}")
    return obstacles, names


def _check_start(
    world: World, vehicles: np.ndarray, payload: np.ndarray, joint_m: float, edge_m: float, start_key: str
) -> None:
    """No vehicle, cable (straight, joint to payload) or payload inside an obstacle or the ground."""
    ground = world.ground_height_m
    if payload[2] - 0.5 * edge_m <= ground:
        raise _InvalidError(
            start_key,
            f"the payload would start at z = {payload[2]:.3g} m, touching the ground at {ground:g} m "
            f"(payload edge {edge_m:g} m)",
        )
    if not world.obstacles:
        return
    joints = vehicles - np.array([0.0, 0.0, joint_m])
    u = np.linspace(0.0, 1.0, CABLE_CHECK_SAMPLES)[:, None]
    labels = [f"vehicle {i}" for i in range(len(vehicles))] + ["the payload"]
    points = [vehicles, payload[None, :]]
    for i, anchor in enumerate(joints):
        points.append(anchor + u * (payload - anchor))
        labels += [f"the cable of vehicle {i}"] * CABLE_CHECK_SAMPLES
    every = np.vstack(points)
    inside = world.clearance_per_obstacle(every) <= 0.0
    for k in range(inside.shape[1]):
        hit = np.flatnonzero(inside[:, k])
        if hit.size:
            kind = "box" if isinstance(world.obstacles[k], Box) else "cylinder"
            raise _InvalidError(
                _join(_join("obstacles", k), kind),
                f"contains the start position of {labels[hit[0]]}, {np.round(every[hit[0]], 3).tolist()} "
                f"[m] (the start comes from {start_key})",
            )


def _wind(value: Any) -> tuple[Any, tuple[float, ...]]:
    if value is None:
        return NoWind(), ()
    section = _mapping(value, "wind", WIND_KEYS)
    parts = []
    onsets = []
    start_s = _number(section.get("start", 0.0), "wind.start", 0.0)
    end_s = math.inf
    if "end" in section:
        end_s = _number(section["end"], "wind.end")
        if end_s <= start_s:
            raise _InvalidError("wind.end", f"must be after wind.start ({start_s:g} s), got {end_s:g}")
    if "velocity" in section:
        if "toward" in section or "speed" in section:
            raise _InvalidError("wind", "give either velocity or toward + speed, not both")
        parts.append(ConstantWind(tuple(_vector(section["velocity"], "wind.velocity", 3)), start_s, end_s))
    elif "toward" in section or "speed" in section:
        for name in ("toward", "speed"):
            if name not in section:
                raise _InvalidError(
                    _join("wind", name), "missing required key (toward and speed go together)"
                )
        toward = _vector(section["toward"], "wind.toward", 3)
        if not np.any(toward):
            raise _InvalidError("wind.toward", "must not be the zero vector")
        speed = _number(section["speed"], "wind.speed", 0.0)
        parts.append(ConstantWind.toward(tuple(toward), speed, start_s, end_s))
    elif "start" in section or "end" in section:
        raise _InvalidError("wind", "start/end given without velocity or toward + speed")
    if parts:
        onsets.append(start_s)
    gusts = section.get("gusts")
    if gusts is not None:
        if not isinstance(gusts, list):
            raise _InvalidError(
                "wind.gusts", f"must be a list of {{peak, start, duration}} entries, got {gusts!r}"
            )
        for i, gust in enumerate(gusts):
            key = _join("wind.gusts", i)
            gust = _mapping(gust, key, GUST_KEYS, GUST_KEYS)
            parts.append(
                DiscreteGust(
                    tuple(_vector(gust["peak"], _join(key, "peak"), 3)),
                    _number(gust["start"], _join(key, "start"), 0.0),
                    _number(gust["duration"], _join(key, "duration"), 0.0, low_open=True),
                )
            )
            onsets.append(parts[-1].start_s)
    if not parts:
        return NoWind(), ()
    return (parts[0] if len(parts) == 1 else WindSum(tuple(parts))), tuple(sorted(onsets))


def _duration(value: Any, path: Path, path_type: str, nu_max: float) -> tuple[float, bool]:
    if value is None:
        if path.closed or path_type == "hover":
            raise _InvalidError("duration", f"missing required key (a {path_type} path has no end to run to)")
        value = "end_of_path"
    if value == "end_of_path":
        if path.closed or path_type == "hover":
            raise _InvalidError(
                "duration", f"end_of_path needs a path with an end; {path_type} has none, give seconds"
            )
        return path.length_m / nu_max * END_OF_PATH_TIME_FACTOR + END_OF_PATH_MARGIN_S, True
    if isinstance(value, str):
        raise _InvalidError("duration", f"must be a number of seconds > 0 or 'end_of_path', got {value!r}")
    return _number(value, "duration", 0.0, low_open=True), False


def _loop_rates(adaptation_hz: float, controller_hz: float, physics_step_s: float) -> LoopRates:
    """The loop's rates: adaptation periods of whole physics steps, the controller at most as
    fast as the adaptation stage (it runs at the start of an adaptation period)."""
    physics_hz = 1.0 / physics_step_s
    steps = physics_hz / adaptation_hz
    if steps < 1.0 - 1e-9 or abs(steps - round(steps)) > 1e-9 * steps:
        raise _InvalidError(
            "adaptation.rate_hz",
            f"must divide the physics rate {physics_hz:g} Hz (1 / testbed.physics_step_s) into whole "
            f"steps, got {adaptation_hz:g}",
        )
    if controller_hz > adaptation_hz:
        raise _InvalidError(
            "controller.rate_hz",
            f"must not exceed adaptation.rate_hz ({adaptation_hz:g} Hz), got {controller_hz:g}",
        )
    return LoopRates(adaptation_hz=adaptation_hz, controller_hz=controller_hz)


def _check_sample_rates(record: RecordRates, lidar: LidarParams, rates: LoopRates) -> None:
    """Samples are taken at adaptation-period starts, so no rate may exceed the adaptation rate
    (a faster one would silently run at it)."""
    limits = (
        ("lidar.rate_hz", lidar.rate_hz, "adaptation.rate_hz", rates.adaptation_hz),
        ("record.scans_hz", record.scans_hz, "lidar.rate_hz", lidar.rate_hz),
        ("record.viewer_hz", record.viewer_hz, "record.states_hz", record.states_hz),
        ("record.states_hz", record.states_hz, "adaptation.rate_hz", rates.adaptation_hz),
        ("record.markers_hz", record.markers_hz, "adaptation.rate_hz", rates.adaptation_hz),
    )
    for key, value, limit_key, limit in limits:
        if value > limit:
            raise _InvalidError(key, f"must not exceed {limit_key} ({limit:g} Hz), got {value:g}")


def main_rotor_thrust_max_n(heli: XCellParams) -> float:
    """T_max = C_T,max rho (Omega_nom R)^2 pi R^2 [N] ([H] Eq. 15.7: the kernel's C_T clip at the
    nominal rotor speed; 200 N, 2.5 m g, with Table 15.1 at the paper's air)."""
    tip_speed_m_s = heli.nominal_rotor_speed_rad_s * heli.main_rotor_radius_m
    disc_area_m2 = math.pi * heli.main_rotor_radius_m**2
    return heli.main_rotor_ct_max * heli.air_density_kg_m3 * tip_speed_m_s**2 * disc_area_m2


def _check_thrust(
    heli: XCellParams,
    cable: CableParams,
    payload: PayloadParams,
    env: AirGroundParams,
    rho_timed: TimedValue,
    n: int,
) -> None:
    """The most loaded vehicle (its largest share of payload and cables over the run, plus its
    own weight) must hover within THRUST_USABLE_FRACTION of T_max. Blends are linear, so the
    largest share is one of the shares set."""
    shares = np.vstack((rho_timed.initial, *(c.value for c in rho_timed.changes)))
    share_max = float(shares.max())
    load_n = (payload.mass_kg + n * cable.mass_kg) * env.gravity_m_s2
    need_n = share_max * load_n + heli.mass_kg * heli.gravity_m_s2
    usable_n = THRUST_USABLE_FRACTION * main_rotor_thrust_max_n(heli)
    if need_n > usable_n:
        vehicle = int(np.unravel_index(np.argmax(shares), shares.shape)[1])
        raise _InvalidError(
            "payload.mass",
            f"{payload.mass_kg:g} kg is beyond the fleet's thrust: vehicle {vehicle} carries up to "
            f"{share_max:.3g} of {load_n:.4g} N (payload and cables) and needs {need_n:.4g} N to hover, "
            f"more than {THRUST_USABLE_FRACTION:g} x T_max = {usable_n:.4g} N (a lighter payload, "
            "more vehicles or more even shares)",
        )


# --------------------------------------------------------------------------- entry point


def load_scenario(path: str | FilePath) -> Scenario:
    """Read, validate and build the scenario in the YAML file ``path``.

    Raises ``ScenarioError`` (one line: file, key path, problem) for a missing or unreadable
    file, a YAML syntax error (with its line), and any invalid key or value.
    """
    file_path = FilePath(path)
    try:
        return _load(file_path)
    except _InvalidError as error:
        raise ScenarioError(file_path.name, error.key, error.problem, error.line) from None


def _load(file_path: FilePath) -> Scenario:
    raw = _read_yaml(file_path)
    if raw is None:
        raise _InvalidError("", "the file is empty; a scenario needs at least 'vehicles' and 'path'")
    top = _mapping(raw, "", (*TOP_LEVEL_KEYS, *REJECTED_KEYS), required=("vehicles", "path"))
    for key, reason in REJECTED_KEYS.items():
        if key in top:
            raise _InvalidError(key, reason)
    name = _string(top["name"], "name") if "name" in top else file_path.stem

    env = _dataclass_section(AirGroundParams, top.get("environment"), "environment")
    # Air and gravity are one environment: the helicopter takes the environment's unless overridden.
    shared = {"air_density_kg_m3": env.air_density_kg_m3, "gravity_m_s2": env.gravity_m_s2}
    heli = _dataclass_section(XCellParams, top.get("helicopter"), "helicopter", extra=shared)

    path, path_type, nu_max = _path(top["path"])
    controller = _dataclass_section(
        ControllerParams,
        top.get("controller"),
        "controller",
        reserved={"speed_max_m_s": "set the payload speed nu*_max as path.nu_max"},
    )
    if nu_max is not None:
        controller = dataclasses.replace(controller, speed_max_m_s=nu_max)

    vehicles = _mapping(top["vehicles"], "vehicles", VEHICLES_KEYS, ("count",))
    n = _integer(vehicles["count"], "vehicles.count", 1)
    formation, formation_timed = _formation(
        top.get("formation"), n, controller.distance_min_m + controller.distance_band_m
    )
    cable = _dataclass_section(CableParams, top.get("cable"), "cable", names=CABLE_FIELDS)
    payload = _dataclass_section(PayloadParams, top.get("payload"), "payload", names=PAYLOAD_FIELDS)
    reach_m = max(
        float(np.max(np.linalg.norm(v, axis=1)))
        for v in (formation_timed.initial, *(c.value for c in formation_timed.changes))
    )
    reach_max_m = cable.length_m * math.sin(math.radians(CABLE_ANGLE_MAX_DEG))
    if reach_m > reach_max_m:
        raise _InvalidError(
            "cable.length",
            f"{cable.length_m:g} m is too short for the formation: a vehicle is {reach_m:.3g} m from the "
            f"centroid horizontally, so its cable would hang more than {CABLE_ANGLE_MAX_DEG:g} deg from "
            f"the vertical (at most {reach_max_m:.3g} m for this cable)",
        )
    load_shares, rho_timed = _load_shares(top.get("rho"), n)

    vehicle_pos, vehicle_yaw, payload_start, start_key = _vehicles_start(
        vehicles, n, path, formation_timed.initial, cable, heli, controller.distance_min_m
    )
    obstacles, obstacle_names = _obstacles(top.get("obstacles"), env.ground_height_m)
    world = World(tuple(obstacles), env.ground_height_m)
    _check_start(world, vehicle_pos, payload_start, heli.joint_offset_m, payload.edge_m, start_key)

    wind, wind_onsets = _wind(top.get("wind"))
    lidar = _dataclass_section(LidarParams, top.get("lidar"), "lidar")
    adaptation_fields = [f.name for f in dataclasses.fields(XCellAdaptationParams) if f.init]
    adaptation_section = dict(
        _mapping(top.get("adaptation"), "adaptation", adaptation_fields + list(ADAPTATION_LOOP_KEYS))
    )
    adaptation_hz = _number(
        adaptation_section.pop("rate_hz", LoopRates.adaptation_hz), "adaptation.rate_hz", 0.0, low_open=True
    )
    adaptation = _dataclass_section(XCellAdaptationParams, adaptation_section, "adaptation")
    testbed = _dataclass_section(TestbedParams, top.get("testbed"), "testbed")
    rates = _loop_rates(adaptation_hz, controller.rate_hz, testbed.physics_step_s)
    record = _dataclass_section(RecordRates, top.get("record"), "record", names=RECORD_FIELDS)
    _check_sample_rates(record, lidar, rates)
    _check_thrust(heli, cable, payload, env, rho_timed, n)
    duration_s, ends_at_path_end = _duration(top.get("duration"), path, path_type, controller.speed_max_m_s)

    return Scenario(
        name=name,
        source=str(file_path),
        duration_s=duration_s,
        ends_at_path_end=ends_at_path_end,
        vehicle_pos_enu=vehicle_pos,
        vehicle_yaw_enu_rad=vehicle_yaw,
        payload_start_enu=payload_start,
        cables=CableSystemParams(cable, payload, env),
        heli=heli,
        world=world,
        obstacle_names=tuple(obstacle_names),
        lidar=lidar,
        wind=wind,
        wind_onsets_s=wind_onsets,
        path=path,
        path_type=path_type,
        formation=formation,
        load_shares=load_shares,
        transitions_s=tuple(sorted(formation_timed.transitions_s() + rho_timed.transitions_s())),
        controller=controller,
        adaptation=adaptation,
        testbed=testbed,
        rates=rates,
        record=record,
        raw=copy.deepcopy(raw),
    )
