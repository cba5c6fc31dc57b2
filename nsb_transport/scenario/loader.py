"""Load and validate a scenario file (YAML; reference in ``scenarios/README.md``).

``load_scenario(path)`` reads the file, checks every key and value, and builds the ``Scenario``
the runner needs. Every problem raises one ``ScenarioError`` (a ``ValueError``) whose message
is a single line naming the file, the key path and what is wrong, e.g.
``paper.yaml: formation.sid: unknown key; did you mean 'side'?``. The file's size, nesting and
aliases, every count and magnitude, the memory the run would need and the runner's set-up are
checked against the named limits of ``limits.py``, so that a file that loads can be run.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import math
import re
import reprlib
import stat
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

import numpy as np
import yaml

from nsb_transport.cables.cable import hanging_equilibrium
from nsb_transport.cables.cable_params import AirGroundParams, CableParams, CableSystemParams, PayloadParams
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.control.objectives import Formation, LoadShares, traversal_time_s
from nsb_transport.paths.paths import HelixPath, LinePath, Path, circle_path, figure_eight_path, waypoint_path
from nsb_transport.scenario.limits import (
    BYTES_PER_CABLE_MASS,
    BYTES_PER_CONTROLLER_UPDATE,
    BYTES_PER_LIDAR_BEAM,
    BYTES_PER_PHYSICS_SAMPLE,
    BYTES_PER_SAMPLE_VEHICLE,
    BYTES_PER_UPDATE_VEHICLE,
    MAX_CABLE_LENGTH_M,
    MAX_CABLE_MASSES,
    MAX_CABLE_SUBSTEPS,
    MAX_CHANGES,
    MAX_DURATION_S,
    MAX_EXTENT_M,
    MAX_FILE_BYTES,
    MAX_FORCE_FILTER_WINDOW,
    MAX_GUSTS,
    MAX_INTEGER_DIGITS,
    MAX_LIDAR_BEAMS,
    MAX_MESSAGE_CHARS,
    MAX_NAME_CHARS,
    MAX_OBSTACLES,
    MAX_PARAMETER_MAGNITUDE,
    MAX_PATH_LENGTH_M,
    MAX_RUN_MEMORY_BYTES,
    MAX_TRACKER_SAMPLES,
    MAX_VEHICLES,
    MAX_WAYPOINTS,
    MAX_WIND_SPEED_M_S,
    MAX_YAML_DEPTH,
    MAX_YAML_NODES,
    MIN_PARAMETER_MAGNITUDE,
    MIN_PATH_LENGTH_M,
    MIN_PHYSICS_STEP_S,
    MIN_RATE_HZ,
    MIN_VEHICLES,
    RUN_MEMORY_BASE_BYTES,
)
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
from nsb_transport.sim.testbed import Testbed, TestbedParams
from nsb_transport.vehicles.fleet import Vehicle
from nsb_transport.vehicles.registry import KIND_MODULES, vehicle_kind
from nsb_transport.vehicles.xcell60.adaptation import XCellAdaptationParams
from nsb_transport.vehicles.xcell60.params import XCellParams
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
    *(vehicle_kind(name).params_section for name in KIND_MODULES if name != "xcell60"),
    *(vehicle_kind(name).adaptation_section for name in KIND_MODULES if name != "xcell60"),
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
VEHICLES_KEYS = ("count", "type", "positions", "height_above_payload", "yaw")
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
    "scene_hz": "scene_hz",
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
        message = f"{source}: {key}: {problem}" if key else f"{source}: {problem}"
        super().__init__(_one_line(message))


_SHOWN = reprlib.Repr()
_SHOWN.maxlevel, _SHOWN.maxlist, _SHOWN.maxdict, _SHOWN.maxstring, _SHOWN.maxother = 2, 4, 4, 40, 40


def _shown(value: Any) -> str:
    """``repr(value)`` shortened for a message: at most a few items and levels, even for an
    alias bomb (reprlib stops there instead of expanding the rest)."""
    return _SHOWN.repr(value)


def _one_line(text: str) -> str:
    """``text`` without line breaks or other control characters (key names may hold any), at
    most MAX_MESSAGE_CHARS long."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: MAX_MESSAGE_CHARS + 1])
    if len(text) > MAX_MESSAGE_CHARS:
        return text[: MAX_MESSAGE_CHARS - 3] + "..."
    return text


class _InvalidError(Exception):
    """Raised while checking; ``load_scenario`` adds the file name."""

    def __init__(self, key: str, problem: str, line: int | None = None) -> None:
        super().__init__(key, problem)
        self.key = key
        self.problem = problem
        self.line = line


# --------------------------------------------------------------------------- YAML reading


@dataclass(frozen=True)
class OversizeInteger:
    """An integer literal longer than ``MAX_INTEGER_DIGITS``, kept as its length only (Python
    refuses to convert more than 4300 digits): no check accepts it, so the key's check names it."""

    digits: int

    def __repr__(self) -> str:
        return f"an integer of {self.digits} digits"


class YamlLimitError(yaml.MarkedYAMLError):
    """A YAML file beyond ``MAX_YAML_DEPTH`` or ``MAX_YAML_NODES``, with where it got there."""


def check_yaml_structure(text: str) -> None:
    """Raise YamlLimitError if the document nests deeper than MAX_YAML_DEPTH or holds more than
    MAX_YAML_NODES nodes with every alias expanded. Reads libyaml's event stream, which is not
    recursive and stops at the first excess, so a 100k-deep file or an alias bomb costs
    microseconds; libyaml's composer recurses in C and crashes the process at ~1e5 levels."""
    depth = 0
    nodes = 0
    sizes: dict[str | None, int] = {}  # nodes under each anchor, aliases expanded
    starts: list[tuple[str | None, int]] = []
    for event in yaml.parse(text, Loader=yaml.CSafeLoader):
        if isinstance(event, yaml.CollectionStartEvent):
            nodes += 1
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise YamlLimitError(
                    problem=f"nested deeper than {MAX_YAML_DEPTH} levels (MAX_YAML_DEPTH)",
                    problem_mark=event.start_mark,  # type: ignore[arg-type]  # libyaml's Mark, as its errors'
                )
            starts.append((event.anchor, nodes))
        elif isinstance(event, yaml.CollectionEndEvent):
            anchor, start = starts.pop()
            depth -= 1
            if anchor is not None:
                sizes[anchor] = nodes - start + 1
        elif isinstance(event, yaml.ScalarEvent):
            nodes += 1
            if event.anchor is not None:
                sizes[event.anchor] = 1
        elif isinstance(event, yaml.AliasEvent):
            nodes += sizes.get(event.anchor, 1)  # an unknown alias: the composer reports it
        if nodes > MAX_YAML_NODES:
            raise YamlLimitError(
                problem=f"more than {MAX_YAML_NODES} values with aliases expanded (MAX_YAML_NODES)",
                problem_mark=event.start_mark,  # type: ignore[arg-type]  # libyaml's Mark, as above
            )


class StrictYamlLoader(yaml.CSafeLoader):
    """Safe loader (libyaml's parser) that rejects duplicate keys, reads 1e4 as a float (YAML 1.1
    wants 1.0e+4), checks the nesting and node count first (``check_yaml_structure``) and keeps
    integers of more than MAX_INTEGER_DIGITS digits as ``OversizeInteger``."""

    def __init__(self, stream: str) -> None:
        check_yaml_structure(stream)
        super().__init__(stream)

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, list | dict):
                continue  # unhashable: the base class reports it
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {_shown(key)}", key_node.start_mark
                )
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)

    def construct_checked_int(self, node: yaml.ScalarNode) -> int | OversizeInteger:
        digits = len(re.sub(r"[^0-9a-fA-F]", "", self.construct_scalar(node)))
        if digits > MAX_INTEGER_DIGITS:
            return OversizeInteger(digits)
        return super().construct_yaml_int(node)


StrictYamlLoader.add_constructor("tag:yaml.org,2002:int", StrictYamlLoader.construct_checked_int)
StrictYamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _read_text(path: FilePath) -> str:
    """The file's text: a regular file of at most MAX_FILE_BYTES of UTF-8 without NUL bytes."""
    try:
        if not stat.S_ISREG(path.stat().st_mode):
            raise _InvalidError("", f"not a regular file: {path}")
        with path.open("rb") as stream:
            data = stream.read(MAX_FILE_BYTES + 1)  # the size may change after the stat
    except FileNotFoundError:
        raise _InvalidError("", f"file not found: {path}") from None
    except OSError as error:
        raise _InvalidError("", f"cannot read the file: {error.strerror}") from None
    if len(data) > MAX_FILE_BYTES:
        raise _InvalidError(
            "", f"the file is larger than {MAX_FILE_BYTES} bytes (MAX_FILE_BYTES); a scenario is a few kB"
        )
    nul = data.find(b"\0")
    if nul >= 0:
        raise _InvalidError("", f"not a text file: NUL byte at offset {nul} (a scenario is UTF-8 YAML text)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        raise _InvalidError(
            "",
            f"line {line}: not UTF-8 text: byte 0x{data[error.start]:02x} at offset {error.start} "
            f"({error.reason})",
            line,
        ) from None


def _read_yaml(path: FilePath) -> Any:
    text = _read_text(path)
    try:
        return yaml.load(text, Loader=StrictYamlLoader)  # a safe loader: no arbitrary objects
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error)
        context = getattr(error, "context", None)
        detail = f"{problem} ({context})" if context else problem
        line = mark.line + 1 if mark is not None else None
        kind = "YAML beyond a limit" if isinstance(error, YamlLimitError) else "YAML syntax error"
        raise _InvalidError("", f"{where}{kind}: {' '.join(str(detail).split())}", line) from None


class YamlFileError(ValueError):
    """A file that is not one readable YAML document within the limits (``read_yaml``)."""

    def __init__(self, problem: str, line: int | None = None) -> None:
        super().__init__(problem)
        self.problem = problem
        self.line = line


def read_yaml(path: str | FilePath) -> Any:
    """The YAML document in ``path``, read as scenario files are: a regular UTF-8 file within
    MAX_FILE_BYTES, within the depth and node limits, duplicate keys refused. Other YAML inputs
    of the project (sweep families) use it; raises ``YamlFileError`` naming the problem."""
    try:
        return _read_yaml(FilePath(path))
    except _InvalidError as error:
        raise YamlFileError(error.problem, error.line) from None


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
        raise _InvalidError(key, f"must be a mapping of keys to values, got {_shown(value)}")
    for name in value:
        if name not in known:
            raise _InvalidError(_join(key, str(name)), f"unknown key{_suggest(name, known)}")
    for name in required:
        if name not in value:
            raise _InvalidError(_join(key, name), "missing required key")
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number(
    value: Any,
    key: str,
    low: float | None = None,
    low_open: bool = False,
    high: float | None = None,
    high_name: str = "",
) -> float:
    """A finite number, optionally > low (``low_open``) or >= low, and <= high (the limit
    ``high_name``, named in the message)."""
    ok = _is_number(value) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value <= high
    if not ok:
        bounds = [] if low is None else [f"{'>' if low_open else '>='} {low:g}"]
        if high is not None:
            bounds.append(f"<= {high:g}" + (f" ({high_name})" if high_name else ""))
        bound = f" {' and '.join(bounds)}" if bounds else ""
        raise _InvalidError(key, f"must be a finite number{bound}, got {_shown(value)}")
    return float(value)


def _length(value: Any, key: str) -> float:
    """A length [m] > 0 within MAX_EXTENT_M."""
    return _number(value, key, 0.0, True, MAX_EXTENT_M, "MAX_EXTENT_M")


def _coordinate(value: Any, key: str) -> float:
    """A coordinate [m] within +-MAX_EXTENT_M."""
    return _number(value, key, -MAX_EXTENT_M, False, MAX_EXTENT_M, "MAX_EXTENT_M")


def _time(value: Any, key: str, low_open: bool = False) -> float:
    """A time or time span [s] >= 0 (> 0 with ``low_open``) within MAX_DURATION_S."""
    return _number(value, key, 0.0, low_open, MAX_DURATION_S, "MAX_DURATION_S")


def _angle_rad(value: Any, key: str) -> float:
    """An angle given in degrees, any finite number, in radians within one turn (cos and sin of
    1e300 rad lose every digit: a polygon of them had no zero mean)."""
    return math.radians(math.fmod(_number(value, key), 360.0))


def _integer(value: Any, key: str, low: int, high: int | None = None, high_name: str = "") -> int:
    """An integer >= low and, given ``high``, <= high (the limit ``high_name``)."""
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
    if not (ok and (high is None or value <= high)):
        bound = f">= {low}" if high is None else f"from {low} to {high} ({high_name})"
        raise _InvalidError(key, f"must be an integer {bound}, got {_shown(value)}")
    return value


def _count(value: Any, key: str, limit: int, limit_name: str) -> None:
    """A list at ``key`` of at most ``limit`` entries (the limit ``limit_name``)."""
    if isinstance(value, list) and len(value) > limit:
        raise _InvalidError(key, f"{len(value)} entries, more than {limit} ({limit_name})")


def _vector(value: Any, key: str, length: int) -> np.ndarray:
    """A list of ``length`` finite numbers, each within +-MAX_EXTENT_M."""
    if not (isinstance(value, list | tuple) and len(value) == length):
        raise _InvalidError(key, f"must be a list of {length} numbers, got {_shown(value)}")
    return np.array([_coordinate(v, _join(key, i)) for i, v in enumerate(value)])


def _points(value: Any, key: str, dim: int, min_count: int = 1) -> np.ndarray:
    """A list of points, each a list of ``dim`` numbers: (k, dim)."""
    if not (isinstance(value, list) and len(value) >= min_count):
        raise _InvalidError(
            key, f"must be a list of at least {min_count} points [{dim} numbers each], got {_shown(value)}"
        )
    return np.array([_vector(p, _join(key, i), dim) for i, p in enumerate(value)])


def _string(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _InvalidError(key, f"must be a non-empty string, got {_shown(value)}")
    return value


def _name(value: Any) -> str:
    """The run name: it names run directories and bags, so a file name's worth of characters."""
    name = _string(value, "name")
    if len(name) > MAX_NAME_CHARS or not name.isprintable() or any(c in name for c in "/\\"):
        raise _InvalidError(
            "name",
            f"must be at most {MAX_NAME_CHARS} printable characters (MAX_NAME_CHARS) without / or \\, "
            f"got {_shown(name)}",
        )
    return name


def _parameter_magnitude(value: float, key: str) -> float:
    """A parameter-set number: finite, and 0 or of a magnitude within the parameter limits."""
    magnitude = abs(value)
    if not (
        math.isfinite(value)
        and (magnitude == 0 or MIN_PARAMETER_MAGNITUDE <= magnitude <= MAX_PARAMETER_MAGNITUDE)
    ):
        raise _InvalidError(
            key,
            f"must be a finite number, 0 or of magnitude {MIN_PARAMETER_MAGNITUDE:g} to "
            f"{MAX_PARAMETER_MAGNITUDE:g} (MIN_PARAMETER_MAGNITUDE, MAX_PARAMETER_MAGNITUDE), "
            f"got {_shown(value)}",
        )
    return value


def _coerce_like(default: Any, value: Any, key: str) -> Any:
    """``value`` checked against the type of a dataclass field's ``default``."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise _InvalidError(key, f"must be true or false, got {_shown(value)}")
        return value
    if isinstance(default, int):
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise _InvalidError(key, f"must be an integer, got {_shown(value)}")
        return _parameter_magnitude(value, key)
    if isinstance(default, float):
        if not _is_number(value):
            raise _InvalidError(key, f"must be a number, got {_shown(value)}")
        return float(_parameter_magnitude(value, key))
    if isinstance(default, tuple):
        if not (isinstance(value, list | tuple) and len(value) == len(default)):
            raise _InvalidError(key, f"must be a list of {len(default)} values, got {_shown(value)}")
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
        raise _InvalidError(key, f"must be a list of {{at: t, ...}} entries, got {_shown(value)}")
    _count(value, key, MAX_CHANGES, "MAX_CHANGES")
    out: list[tuple[dict, float, float]] = []
    for i, entry in enumerate(value):
        entry_key = _join(key, i)
        entry = _mapping(entry, entry_key, ("at", "ramp", *known), required=("at", *required))
        if not set(entry) & set(known):
            raise _InvalidError(entry_key, f"changes nothing; give one of {', '.join(known)}")
        at_s = _time(entry["at"], _join(entry_key, "at"))
        ramp_s = _time(entry.get("ramp", default_ramp_s), _join(entry_key, "ramp"))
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
        raise _InvalidError("path", f"must be a mapping with a 'type', got {_shown(value)}")
    if "type" not in value:
        raise _InvalidError("path.type", f"missing required key (one of {', '.join(PATH_KEYS)})")
    kind = value["type"]
    if not isinstance(kind, str) or kind not in PATH_KEYS:
        raise _InvalidError(
            "path.type", f"unknown path type {_shown(kind)}{_suggest(kind, tuple(PATH_KEYS))}"
        )
    required = {
        "line": ("start", "end"),
        "circle": ("center", "radius"),
        "helix": ("center", "radius"),
        "waypoints": ("points",),
        "hover": ("point",),
    }.get(kind, ())
    spec = _mapping(value, "path", ("type", "nu_max", *PATH_KEYS[kind]), required)
    nu_max = _number(spec["nu_max"], "path.nu_max", 0.0, low_open=True) if "nu_max" in spec else None
    start_angle = _angle_rad(spec.get("start_angle", 0.0), "path.start_angle")
    if kind == "figure_eight":
        radius = _length(spec.get("r", 60.0), "path.r")
        _path_length(radius * _figure_eight_length_per_radius(), "path.r")
        return (
            figure_eight_path(radius, _coordinate(spec.get("base_height", 8.0), "path.base_height")),
            kind,
            nu_max,
        )
    if kind == "line":
        start, end = _vector(spec["start"], "path.start", 3), _vector(spec["end"], "path.end", 3)
        _path_length(float(np.linalg.norm(end - start)), "path.end")
        return LinePath(start, end), kind, nu_max
    if kind == "circle":
        center = _vector(spec["center"], "path.center", 3)
        radius = _length(spec["radius"], "path.radius")
        _path_length(2.0 * math.pi * radius, "path.radius")
        return circle_path(center, radius, start_angle), kind, nu_max
    if kind == "helix":
        center = _vector(spec["center"], "path.center", 3)
        radius = _length(spec["radius"], "path.radius")
        climb = _coordinate(spec.get("climb_per_turn", 0.0), "path.climb_per_turn")
        turns = _number(spec.get("turns", 1.0), "path.turns", 0.0, low_open=True)
        _path_length(turns * math.hypot(2.0 * math.pi * radius, climb), "path.turns")
        return HelixPath(center, radius, climb, turns, start_angle), kind, nu_max
    if kind == "waypoints":
        _count(spec["points"], "path.points", MAX_WAYPOINTS, "MAX_WAYPOINTS")
        points = _points(spec["points"], "path.points", 3, min_count=2)
        gaps = np.linalg.norm(np.diff(points, axis=0), axis=1)
        if np.any(gaps < MIN_PATH_LENGTH_M):
            raise _InvalidError(
                _join("path.points", int(np.argmax(gaps < MIN_PATH_LENGTH_M)) + 1),
                f"consecutive waypoints must be at least {MIN_PATH_LENGTH_M:g} m apart (MIN_PATH_LENGTH_M)",
            )
        _path_length(float(gaps.sum()), "path.points")
        return waypoint_path(points), kind, nu_max
    point = _vector(spec["point"], "path.point", 3)
    heading = _angle_rad(spec.get("heading", 0.0), "path.heading")
    direction = np.array([math.cos(heading), math.sin(heading), 0.0])
    return LinePath(point, point + HOVER_LINE_LENGTH_M * direction), kind, nu_max


@functools.cache
def _figure_eight_length_per_radius() -> float:
    """Length [m] of the figure-eight per metre of r: the curve is r times a fixed one."""
    return figure_eight_path(1.0, 0.0).length_m


def _path_length(length_m: float, key: str) -> None:
    """A path of ``length_m`` [m] (known before it is built) within its limits."""
    if not MIN_PATH_LENGTH_M <= length_m <= MAX_PATH_LENGTH_M:
        raise _InvalidError(
            key,
            f"makes a path {length_m:.4g} m long; it must be {MIN_PATH_LENGTH_M:g} m (MIN_PATH_LENGTH_M) "
            f"to {MAX_PATH_LENGTH_M:g} m (MAX_PATH_LENGTH_M)",
        )


def _polygon_or_offsets(entry: dict, key: str, n: int, polygon: dict[str, float]) -> np.ndarray:
    """Offsets (n, 2) [m] of one formation entry; ``polygon`` holds the side [m] and orientation
    [rad] in force, updated in place when the entry gives them."""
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
        polygon["side"] = _length(entry["side"], _join(key, "side"))
    if "orientation" in entry:
        polygon["orientation"] = _angle_rad(entry["orientation"], _join(key, "orientation"))
    if n < 2:
        raise _InvalidError(key, f"a regular polygon needs at least 2 vehicles, got {n}; give offsets")
    shape = Formation.regular_polygon(n, polygon["side"], polygon["orientation"])
    return shape.offsets_m(0.0)


def _closest_pair(offsets: np.ndarray) -> tuple[float, int, int]:
    """Smallest x-y distance [m] between two rows of (n, 2+) and the pair (i, j)."""
    diff = offsets[:, None, :2] - offsets[None, :, :2]
    dist = np.linalg.norm(diff, axis=2) + np.diag(np.full(len(offsets), np.inf))
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    return float(dist[i, j]), int(min(i, j)), int(max(i, j))


def _formation(value: Any, n: int, d_min_m: float) -> tuple[Formation, TimedValue]:
    section = _mapping(value, "formation", FORMATION_KEYS)
    polygon = {"side": 4.0, "orientation": math.pi / max(n, 1)}
    initial = _polygon_or_offsets(section, "formation", n, polygon)
    keys = ["formation"]
    changes: list[TimedChange] = []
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
                    f"vehicles {i + 1} and {j + 1} come {distance:.3g} m apart {when}, closer than "
                    f"controller.distance_min_m + distance_band_m = {d_min_m:g} m (task 1 acts there)",
                )
    if not changes:
        return Formation(initial), timed
    return Formation(timed, offset_rates=timed.rate), timed


def _shares(value: Any, key: str, n: int) -> np.ndarray:
    if value == "even":
        return np.full(n, 1.0 / n)
    if not isinstance(value, list):
        raise _InvalidError(key, f"must be 'even' or a list of {n} shares, got {_shown(value)}")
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
    joint: np.ndarray,
    d_min_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """(vehicle c.g. (n, 3), yaw (n,), payload (3,), key of the start) [m, rad], ENU; ``joint``
    (n,): each vehicle's cable joint below its c.g. [m]."""
    length = cable.length_m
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
                    f"vehicles {i + 1} and {j + 1} start {distance:.3g} m apart (x-y), closer than "
                    f"controller.distance_min_m = {d_min_m:g} m",
                )
        centroid = positions[:, :2].mean(axis=0)
        horizontal = np.linalg.norm(positions[:, :2] - centroid, axis=1)
        far = int(np.argmax(horizontal))
        if horizontal[far] >= length:
            raise _InvalidError(
                start_key,
                f"vehicle {far + 1} is {horizontal[far]:.3g} m from the vehicles' centroid horizontally; the "
                f"payload cannot hang under all of them on cable.length = {length:g} m",
            )
        # The lowest point under the centroid within one cable length of every joint.
        payload_z = float(np.max(positions[:, 2] - joint - np.sqrt(length**2 - horizontal**2)))
        payload = np.array([centroid[0], centroid[1], payload_z])
    else:
        payload = np.asarray(path.position(0.0), dtype=float)
        start_key = "path"
        horizontal_max = float(np.max(np.linalg.norm(formation_offsets, axis=1)))
        # Each c.g. its own joint offset above the cable's reach (a mixed fleet's differ).
        hang_m = math.sqrt(max(length**2 - horizontal_max**2, 0.0)) + joint
        height: float | np.ndarray  # given: one for all; else each vehicle's reach
        if "height_above_payload" in value:
            key = "vehicles.height_above_payload"
            height = _length(value["height_above_payload"], key)
            lowest = int(np.argmin(hang_m))
            if height > hang_m[lowest] + 1e-9:
                raise _InvalidError(
                    key,
                    f"{height:g} m is beyond the cables' reach: at most {hang_m[lowest]:.3g} m "
                    f"(cable.length {length:g} m, {horizontal_max:.3g} m from the centroid, joint "
                    f"{joint[lowest]:g} m under the c.g.)",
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
        yaw = np.array([_angle_rad(v, _join("vehicles.yaw", i)) for i, v in enumerate(yaw_value)])
    elif _is_number(yaw_value):
        yaw = np.full(n, _angle_rad(yaw_value, "vehicles.yaw"))
    else:
        raise _InvalidError(
            "vehicles.yaw",
            f"must be 'path', a heading [deg] or a list of {n} headings, got {_shown(yaw_value)}",
        )
    return positions, yaw, payload, start_key


def _obstacles(value: Any, ground_m: float) -> tuple[list[Box | Cylinder], list[str]]:
    if value is None:
        return [], []
    if not isinstance(value, list):
        raise _InvalidError(
            "obstacles", f"must be a list of {{box: ...}} / {{cylinder: ...}} entries, got {_shown(value)}"
        )
    _count(value, "obstacles", MAX_OBSTACLES, "MAX_OBSTACLES")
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
                    _length(spec["radius"], _join(key, "radius")),
                    height_m=_length(spec["height"], _join(key, "height")),
                    z_min_m=_coordinate(spec.get("z_min", ground_m), _join(key, "z_min")),
                )
            )
        names.append(_string(spec["name"], _join(key, "name")) if "name" in spec else f"{kind} {i}")
    return obstacles, names


def _check_start(
    world: World,
    vehicles: np.ndarray,
    payload: np.ndarray,
    joint_m: np.ndarray,
    edge_m: float,
    start_key: str,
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
    joints = vehicles - np.column_stack((np.zeros((len(vehicles), 2)), joint_m))
    u = np.linspace(0.0, 1.0, CABLE_CHECK_SAMPLES)[:, None]
    labels = [f"vehicle {i}" for i in range(1, len(vehicles) + 1)] + ["the payload"]
    points = [vehicles, payload[None, :]]
    for i, anchor in enumerate(joints):
        points.append(anchor + u * (payload - anchor))
        labels += [f"the cable of vehicle {i + 1}"] * CABLE_CHECK_SAMPLES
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
    parts: list[ConstantWind | DiscreteGust] = []
    onsets = []
    start_s = _time(section.get("start", 0.0), "wind.start")
    end_s = math.inf
    if "end" in section:
        end_s = _time(section["end"], "wind.end")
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
        speed = _number(section["speed"], "wind.speed", 0.0, False, MAX_WIND_SPEED_M_S, "MAX_WIND_SPEED_M_S")
        parts.append(ConstantWind.toward(tuple(toward), speed, start_s, end_s))
    elif "start" in section or "end" in section:
        raise _InvalidError("wind", "start/end given without velocity or toward + speed")
    if parts:
        onsets.append(start_s)
    gusts = section.get("gusts")
    if gusts is not None:
        if not isinstance(gusts, list):
            raise _InvalidError(
                "wind.gusts", f"must be a list of {{peak, start, duration}} entries, got {_shown(gusts)}"
            )
        _count(gusts, "wind.gusts", MAX_GUSTS, "MAX_GUSTS")
        for i, gust in enumerate(gusts):
            key = _join("wind.gusts", i)
            gust = _mapping(gust, key, GUST_KEYS, GUST_KEYS)
            parts.append(
                DiscreteGust(
                    tuple(_vector(gust["peak"], _join(key, "peak"), 3)),
                    _time(gust["start"], _join(key, "start")),
                    _time(gust["duration"], _join(key, "duration"), low_open=True),
                )
            )
            onsets.append(parts[-1].start_s)
    if not parts:
        return NoWind(), ()
    # The largest air speed the gusts and the mean wind can add up to.
    top_speed = sum(
        float(np.linalg.norm(p.velocity_m_s if isinstance(p, ConstantWind) else p.peak_m_s)) for p in parts
    )
    if top_speed > MAX_WIND_SPEED_M_S:
        raise _InvalidError(
            "wind",
            f"the mean wind and the gusts add up to {top_speed:.4g} m/s, more than "
            f"{MAX_WIND_SPEED_M_S:g} m/s (MAX_WIND_SPEED_M_S)",
        )
    return (parts[0] if len(parts) == 1 else WindSum(tuple(parts))), tuple(sorted(onsets))


def _duration(value: Any, path: Path, path_type: str, controller: ControllerParams) -> tuple[float, bool]:
    if value is None:
        if path.closed or path_type == "hover":
            raise _InvalidError("duration", f"missing required key (a {path_type} path has no end to run to)")
        value = "end_of_path"
    if value == "end_of_path":
        if path.closed or path_type == "hover":
            raise _InvalidError(
                "duration", f"end_of_path needs a path with an end; {path_type} has none, give seconds"
            )
        nu_max = controller.speed_max_m_s
        # At nu*_max, slowed in the turns and before the end (controller's turn and end limits).
        flying_s = traversal_time_s(
            path,
            nu_max,
            controller.turn_acceleration_max_m_s2,
            controller.end_slowdown_distance_m,
            controller.end_slowdown_profile == "smooth",
        )
        duration_s = flying_s * END_OF_PATH_TIME_FACTOR + END_OF_PATH_MARGIN_S
        if duration_s > MAX_DURATION_S:
            raise _InvalidError(
                "duration",
                f"end_of_path would run up to {duration_s:.4g} s ({path.length_m:.4g} m at path.nu_max "
                f"{nu_max:g} m/s), more than {MAX_DURATION_S:g} s (MAX_DURATION_S)",
            )
        return duration_s, True
    if isinstance(value, str):
        raise _InvalidError(
            "duration", f"must be a number of seconds > 0 or 'end_of_path', got {_shown(value)}"
        )
    return _time(value, "duration", low_open=True), False


def _loop_rates(adaptation_hz: float, controller_hz: float, physics_step_s: float) -> LoopRates:
    """The loop's rates: adaptation periods of whole physics steps, the controller at most as
    fast as the adaptation stage (it runs at the start of an adaptation period)."""
    for key, rate_hz in (("adaptation.rate_hz", adaptation_hz), ("controller.rate_hz", controller_hz)):
        if rate_hz < MIN_RATE_HZ:
            raise _InvalidError(key, f"must be at least {MIN_RATE_HZ:g} Hz (MIN_RATE_HZ), got {rate_hz:g}")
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
        ("record.scene_hz", record.scene_hz, "record.markers_hz", record.markers_hz),
    )
    for key, value, limit_key, limit in limits:
        if value > limit:
            raise _InvalidError(key, f"must not exceed {limit_key} ({limit:g} Hz), got {value:g}")


def _check_thrust(
    vehicles: tuple[Vehicle, ...],
    cable: CableParams,
    payload: PayloadParams,
    env: AirGroundParams,
    rho_timed: TimedValue,
) -> None:
    """Each vehicle, with its largest share of payload and cables over the run, must hover
    within the thrust its kind may use (``VehicleKind.thrust_need_and_usable_n``). Blends are
    linear, so the largest share is one of the shares set."""
    shares = np.vstack((rho_timed.initial, *(c.value for c in rho_timed.changes)))
    load_n = (payload.mass_kg + len(vehicles) * cable.mass_kg) * env.gravity_m_s2
    for i, vehicle in enumerate(vehicles):
        share_max = float(shares[:, i].max())
        need_n, usable_n = vehicle.spec.thrust_need_and_usable_n(vehicle.params, share_max * load_n)
        if need_n > usable_n:
            raise _InvalidError(
                "payload.mass",
                f"{payload.mass_kg:g} kg is beyond the fleet's thrust: vehicle {i + 1} carries up to "
                f"{share_max:.3g} of {load_n:.4g} N (payload and cables) and needs {need_n:.4g} N to hover, "
                f"more than the {usable_n:.4g} N its kind ({vehicle.kind}) may use (a lighter payload, more "
                "vehicles or more even shares)",
            )


STIFFNESS_KEYS = (
    ("cable.spring_rate", "cable", "spring_rate_n_m"),
    ("cable.spring_damping", "cable", "spring_damping_n_s_m"),
    ("cable.link_mass", "cable", "link_mass_kg"),
    ("payload.mass", "payload", "mass_kg"),
    ("environment.ground_repulsion_n_m", "env", "ground_repulsion_n_m"),
    ("environment.ground_absorption_n_s_m", "env", "ground_absorption_n_s_m"),
    ("environment.ground_friction_n_s_m", "env", "ground_friction_n_s_m"),
    ("environment.air_friction_n_s_m", "env", "air_friction_n_s_m"),
)
"""The keys that set the cables' stable sub-step count: (YAML key, part of CableSystemParams,
field)."""


def _stiffest_key(cables: CableSystemParams, dt_s: float, n: int) -> str:
    """The key whose default value would need the fewest cable sub-steps: the one to blame."""

    def substeps_with_default(part: str, field: str) -> int:
        section = getattr(cables, part)
        default = dataclasses.replace(section, **{field: getattr(type(section)(), field)})
        return dataclasses.replace(cables, **{part: default}).stable_substeps(dt_s, n_cables=n)

    return min(STIFFNESS_KEYS, key=lambda entry: substeps_with_default(*entry[1:]))[0]


def _check_costs(
    cables: CableSystemParams,
    testbed: TestbedParams,
    lidar: LidarParams,
    controller: ControllerParams,
    path: Path,
    n: int,
) -> None:
    """Counts that set the time per simulated second and the buffers of the set-up."""
    _integer(testbed.cable_substeps, "testbed.cable_substeps", 0, MAX_CABLE_SUBSTEPS, "MAX_CABLE_SUBSTEPS")
    substeps = testbed.cable_substeps or cables.stable_substeps(testbed.physics_step_s, n_cables=n)
    if substeps > MAX_CABLE_SUBSTEPS:
        raise _InvalidError(
            _stiffest_key(cables, testbed.physics_step_s, n),
            f"the cables need {substeps} sub-steps per physics step to be stable, more than "
            f"{MAX_CABLE_SUBSTEPS} (MAX_CABLE_SUBSTEPS): their fastest mode or damping rate is too fast "
            f"for testbed.physics_step_s {testbed.physics_step_s:g} s (softer or less damped links, "
            "heavier masses, a heavier payload or softer ground)",
        )
    if testbed.physics_step_s < MIN_PHYSICS_STEP_S:
        raise _InvalidError(
            "testbed.physics_step_s",
            f"must be >= {MIN_PHYSICS_STEP_S:g} s (MIN_PHYSICS_STEP_S), got {testbed.physics_step_s:g}",
        )
    beams = round(lidar.horizontal_fov_deg / lidar.horizontal_resolution_deg) * lidar.vertical_channels
    if beams > MAX_LIDAR_BEAMS:
        raise _InvalidError(
            "lidar",
            f"{beams} beams per scan (horizontal_fov_deg / horizontal_resolution_deg x vertical_channels), "
            f"more than {MAX_LIDAR_BEAMS} (MAX_LIDAR_BEAMS)",
        )
    # The tracker's first search samples the whole path, later ones its window (open paths: within
    # the path) every tracker_step_m.
    window_m = 2.0 * controller.tracker_window_m
    searched_m = max(path.length_m, window_m if path.closed else min(window_m, path.length_m))
    samples = searched_m / controller.tracker_step_m
    if samples > MAX_TRACKER_SAMPLES:
        raise _InvalidError(
            "controller.tracker_step_m",
            f"the path tracker would sample {samples:.3g} points per search ({searched_m:.4g} m every "
            f"{controller.tracker_step_m:g} m), more than {MAX_TRACKER_SAMPLES} (MAX_TRACKER_SAMPLES)",
        )
    if controller.force_filter_window > MAX_FORCE_FILTER_WINDOW:
        raise _InvalidError(
            "controller.force_filter_window",
            f"must be at most {MAX_FORCE_FILTER_WINDOW} updates (MAX_FORCE_FILTER_WINDOW), got "
            f"{controller.force_filter_window}",
        )


def run_memory_bytes(
    duration_s: float, n: int, cable: CableParams, lidar: LidarParams, rates: LoopRates, record: RecordRates
) -> dict[str, tuple[float, str]]:
    """Memory [bytes] a run of the embedded runner is estimated to need, by the key each part
    grows with, with what it is for: the controller updates and physics samples the metrics keep
    for the whole run, the cable point masses, the LiDAR beams (constants in ``limits``), and the
    process itself (key "")."""
    beams = round(lidar.horizontal_fov_deg / lidar.horizontal_resolution_deg) * lidar.vertical_channels
    per_second = rates.controller_hz * (BYTES_PER_CONTROLLER_UPDATE + n * BYTES_PER_UPDATE_VEHICLE)
    per_second += record.states_hz * (BYTES_PER_PHYSICS_SAMPLE + n * BYTES_PER_SAMPLE_VEHICLE)
    return {
        "duration": (
            duration_s * per_second,
            f"{duration_s:g} s of controller updates at {rates.controller_hz:g} Hz and physics samples "
            f"at record.states_hz {record.states_hz:g} Hz for {n} vehicles",
        ),
        "cable.masses": (
            n * (cable.n_masses + 1) * BYTES_PER_CABLE_MASS,
            f"{n} cables of {cable.n_masses} masses",
        ),
        "lidar": (n * beams * BYTES_PER_LIDAR_BEAM, f"{n} LiDARs of {beams} beams"),
        "": (RUN_MEMORY_BASE_BYTES, "the process"),
    }


def _check_memory(memory: dict[str, tuple[float, str]]) -> None:
    total = sum(size for size, _ in memory.values())
    if total > MAX_RUN_MEMORY_BYTES:
        key = max((k for k in memory if k), key=lambda k: memory[k][0])
        size, what = memory[key]
        raise _InvalidError(
            key,
            f"the run would need ~{total / 2**30:.3g} GiB of memory, {size / 2**30:.3g} GiB of it for "
            f"{what}; more than {MAX_RUN_MEMORY_BYTES / 2**30:g} GiB (MAX_RUN_MEMORY_BYTES)",
        )


def _check_setup(
    vehicles: tuple[Vehicle, ...],
    adaptation: dict[str, Any],
    cables: CableSystemParams,
    testbed: TestbedParams,
    vehicle_pos: np.ndarray,
    vehicle_yaw: np.ndarray,
    start_key: str,
) -> None:
    """What the runner's set-up solves first, solved here so that it cannot fail there: the
    payload's hanging equilibrium under the start joints (taken under the c.g.) and, for a fleet
    other than default X-Cells (whose trims the thrust check covers), the set-up itself:
    ``Testbed.hovering`` iterating the hover trims and the equilibrium, then each adaptation
    stage's feed-forward trim under the final cable force, as ``composition.build_loop`` does
    (~0.2 s, and ~1 s to load the kernels in a new process; only the runner's own sequence is
    exact: such a trim can fail by 1e-8 at the force of the next iterate)."""
    joint = np.array([v.spec.joint_offset_m(v.params) for v in vehicles])
    joints = vehicle_pos - np.column_stack((np.zeros((len(vehicles), 2)), joint))
    try:
        hanging_equilibrium(joints, cables.cable, cables.payload, cables.env)
    except (ValueError, RuntimeError) as error:
        raise _InvalidError(
            "cable", f"no hanging equilibrium under the start ({start_key}): {error}"
        ) from None
    if all(v == Vehicle("xcell60", XCellParams()) for v in vehicles):
        return
    sections = sorted({v.spec.params_section for v in vehicles})
    try:
        start = Testbed.hovering(vehicle_pos, vehicle_yaw, vehicles=vehicles, cables=cables, params=testbed)
        for i, force_enu in enumerate(start.cable_force_enu):  # the adaptation stages' feed-forward
            v = vehicles[i]
            v.spec.adapter(adaptation[v.kind], v.params, float(vehicle_yaw[i]), force_enu)
    except (ValueError, RuntimeError, ArithmeticError) as error:
        raise _InvalidError(
            sections[0] if len(sections) == 1 else "vehicles.type",
            f"the vehicles cannot hover at the start with these vehicle and environment parameters: {error}",
        ) from None


def _vehicle_types(value: Any, n: int) -> list[str]:
    """``vehicles.type``: one kind for all (default xcell60) or a list of n kinds."""
    key = "vehicles.type"
    names = list(KIND_MODULES)
    if isinstance(value, list):
        if len(value) != n:
            raise _InvalidError(key, f"{len(value)} types for count {n}")
        types = [(_join(key, i), v) for i, v in enumerate(value)]
    else:
        types = [(key, value)] * n
    for item_key, item in types:
        if item not in names:
            raise _InvalidError(
                item_key, f"must be one of {', '.join(names)} (or a list of {n} of them), got {_shown(item)}"
            )
    return [item for _, item in types]


def _vehicle_sections(
    top: dict, types: list[str], heli: XCellParams, adaptation: Any, shared: dict[str, float]
) -> tuple[tuple[Vehicle, ...], dict[str, Any]]:
    """The fleet and each kind's adaptation parameters: every kind's model and adaptation from
    its own sections (the X-Cell's ``helicopter`` and ``adaptation``, read before); a section of
    a kind the fleet does not have is an error (it would change nothing)."""
    params: dict[str, Any] = {"xcell60": heli}
    stages: dict[str, Any] = {"xcell60": adaptation}
    for name in KIND_MODULES:
        kind = vehicle_kind(name)
        if name in types or name == "xcell60":
            continue
        for section in (kind.params_section, kind.adaptation_section):
            if section in top:
                raise _InvalidError(section, f"sets the {name} vehicles, but vehicles.type has none")
    if "helicopter" in top and "xcell60" not in types:
        raise _InvalidError("helicopter", "sets the xcell60 vehicles, but vehicles.type has none")
    for name in dict.fromkeys(types):
        if name == "xcell60":
            continue
        kind = vehicle_kind(name)
        params[name] = _dataclass_section(
            kind.params_type,
            top.get(kind.params_section),
            kind.params_section,
            reserved=kind.fixed_params,
            extra=shared,
        )
        stages[name] = _dataclass_section(
            kind.adaptation_params_type, top.get(kind.adaptation_section), kind.adaptation_section
        )
    vehicles = tuple(Vehicle(name, params[name]) for name in types)
    return vehicles, {name: stages[name] for name in dict.fromkeys(types)}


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
    name = _name(top["name"]) if "name" in top else file_path.stem

    env = _dataclass_section(AirGroundParams, top.get("environment"), "environment")
    # Air and gravity are one environment: the helicopter takes the environment's unless overridden.
    shared = {"air_density_kg_m3": env.air_density_kg_m3, "gravity_m_s2": env.gravity_m_s2}
    heli = _dataclass_section(
        XCellParams,
        top.get("helicopter"),
        "helicopter",
        reserved=vehicle_kind("xcell60").fixed_params,
        extra=shared,
    )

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
    n = _integer(
        vehicles["count"], "vehicles.count", MIN_VEHICLES, MAX_VEHICLES, "MIN_VEHICLES, MAX_VEHICLES"
    )
    formation, formation_timed = _formation(
        top.get("formation"), n, controller.distance_min_m + controller.distance_band_m
    )
    cable = _dataclass_section(CableParams, top.get("cable"), "cable", names=CABLE_FIELDS)
    _integer(cable.n_masses, "cable.masses", 1, MAX_CABLE_MASSES, "MAX_CABLE_MASSES")
    _number(cable.length_m, "cable.length", 0.0, True, MAX_CABLE_LENGTH_M, "MAX_CABLE_LENGTH_M")
    payload = _dataclass_section(PayloadParams, top.get("payload"), "payload", names=PAYLOAD_FIELDS)
    _length(payload.edge_m, "payload.edge")  # the metrics and the ground contact need a body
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

    types = _vehicle_types(vehicles.get("type", "xcell60"), n)
    # The X-Cell's adaptation section also holds the loop's rate_hz: read for every fleet.
    adaptation_fields = [f.name for f in dataclasses.fields(XCellAdaptationParams) if f.init]
    adaptation_section = dict(
        _mapping(top.get("adaptation"), "adaptation", adaptation_fields + list(ADAPTATION_LOOP_KEYS))
    )
    adaptation_hz = _number(
        adaptation_section.pop("rate_hz", LoopRates.adaptation_hz), "adaptation.rate_hz", 0.0, low_open=True
    )
    adaptation = _dataclass_section(XCellAdaptationParams, adaptation_section, "adaptation")
    fleet, fleet_adaptation = _vehicle_sections(top, types, heli, adaptation, shared)
    joint = np.array([v.spec.joint_offset_m(v.params) for v in fleet])
    vehicle_pos, vehicle_yaw, payload_start, start_key = _vehicles_start(
        vehicles, n, path, formation_timed.initial, cable, joint, controller.distance_min_m
    )
    obstacles, obstacle_names = _obstacles(top.get("obstacles"), env.ground_height_m)
    world = World(tuple(obstacles), env.ground_height_m)
    _check_start(world, vehicle_pos, payload_start, joint, payload.edge_m, start_key)

    wind, wind_onsets = _wind(top.get("wind"))
    lidar = _dataclass_section(LidarParams, top.get("lidar"), "lidar")
    testbed = _dataclass_section(TestbedParams, top.get("testbed"), "testbed")
    rates = _loop_rates(adaptation_hz, controller.rate_hz, testbed.physics_step_s)
    record = _dataclass_section(RecordRates, top.get("record"), "record", names=RECORD_FIELDS)
    _check_sample_rates(record, lidar, rates)
    _check_thrust(fleet, cable, payload, env, rho_timed)
    cables = CableSystemParams(cable, payload, env)
    _check_costs(cables, testbed, lidar, controller, path, n)
    duration_s, ends_at_path_end = _duration(top.get("duration"), path, path_type, controller)
    _check_memory(run_memory_bytes(duration_s, n, cable, lidar, rates, record))
    _check_setup(fleet, fleet_adaptation, cables, testbed, vehicle_pos, vehicle_yaw, start_key)

    return Scenario(
        name=name,
        source=str(file_path),
        duration_s=duration_s,
        ends_at_path_end=ends_at_path_end,
        vehicle_pos_enu=vehicle_pos,
        vehicle_yaw_enu_rad=vehicle_yaw,
        payload_start_enu=payload_start,
        cables=cables,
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
        vehicles=fleet,
        vehicle_adaptation=fleet_adaptation,
    )
