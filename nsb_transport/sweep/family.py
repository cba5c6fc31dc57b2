"""Sweep family files: a base scenario plus what varies from sample to sample.

``load_family(path)`` reads and checks a family file (format in ``scenarios/sweeps/README.md``)
and returns a ``Family``. Every problem raises one ``FamilyError`` whose message is a single
line naming the file and the key, e.g.
``robustness.yaml: generate.path.type: unknown path type 'spiral'``.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nsb_transport.cables.cable_params import AirGroundParams
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.scenario import ScenarioError, load_scenario
from nsb_transport.scenario.loader import PATH_KEYS, TOP_LEVEL_KEYS, YamlFileError, read_yaml
from nsb_transport.sensors.lidar import LidarParams
from nsb_transport.sim.testbed import TestbedParams
from nsb_transport.sweep.distributions import (
    Choice,
    Distribution,
    DistributionSpecError,
    Fixed,
    IntegerRange,
    Normal,
    Uniform,
    parse_distribution,
)
from nsb_transport.vehicles.registry import KIND_MODULES, vehicle_kind

FAMILY_KEYS = ("name", "seed", "samples", "max_attempts", "base", "generate", "parameters")
DEFAULT_MAX_ATTEMPTS = 20
"""Draws per sample before a sample the loader keeps rejecting is skipped."""
GAIN_SECTIONS = {
    "controller": ControllerParams,
    **{vehicle_kind(k).adaptation_section: vehicle_kind(k).adaptation_params_type for k in KIND_MODULES},
    **{vehicle_kind(k).params_section: vehicle_kind(k).params_type for k in KIND_MODULES},
    "lidar": LidarParams,
    "testbed": TestbedParams,
    "environment": AirGroundParams,
}
"""Scenario override sections whose fields ``generate.gains`` scales, and their library sets."""

# Generator fields: name -> (value kind, default spec or None when required). Kinds: "number",
# "int" (>= 1), "count" (>= 0), "fraction" (0..1), "path_type", "kind" (box/cylinder),
# "optional" (a number or null).
_N, _I = "number", "int"
GENERATOR_FIELDS: dict[str, dict[str, tuple[str, Any]]] = {
    "fleet": {
        "count": (_I, None),
        "side": (_N, 4.0),
        "orientation": ("optional", None),
        "height_above_payload": ("optional", None),
        "position_jitter": (_N, 0.0),
    },
    "path": {
        "type": ("path_type", None),
        "length": (_N, 150.0),
        "figure_eight_r": ("optional", None),
        "height": (_N, 10.0),
        "heading": (_N, 0.0),
        "nu_max": ("optional", None),
        "climb": (_N, 0.0),
        "radius": (_N, 20.0),
        "points": (_I, 4),
        "turn": (_N, 45.0),
        "rise": (_N, 0.0),
        "hover_duration": (_N, 60.0),
    },
    "shares": {
        "ratio_max": (_N, None),
        "change_probability": ("fraction", 0.0),
        "change_at": (_N, 30.0),
        "change_ramp": (_N, 5.0),
    },
    "wind": {
        "speed": (_N, None),
        "direction": (_N, 0.0),
        "onset": (_N, 0.0),
        "gust_count": ("count", 0),
        "gust_peak": (_N, 3.0),
        "gust_direction": ("optional", None),
        "gust_start": (_N, 30.0),
        "gust_duration": (_N, 4.0),
    },
    "obstacles": {
        "count": ("count", None),
        "kind": ("kind", "box"),
        "at": ("fraction", 0.5),
        "lateral": (_N, 8.0),
        "gap": ("optional", None),
        "box_length": (_N, 4.0),
        "box_width": (_N, 4.0),
        "box_height": (_N, 15.0),
        "cylinder_radius": (_N, 1.0),
        "cylinder_height": (_N, 20.0),
    },
}
GENERATOR_ORDER = ("fleet", "path", "shares", "wind", "gains", "obstacles")
"""The order generators draw and apply in (``parameters`` come after ``gains``)."""


class FamilyError(ValueError):
    """A family file that cannot be used: ``source`` (file name), ``key`` (key path, empty for
    the whole file) and ``problem``; the message is one line."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f"{source}: {key}: {problem}" if key else f"{source}: {problem}")


@dataclass(frozen=True)
class Family:
    """A parsed family.

    name: family name (output directory, sample names); seed: family seed, sample k draws from
    (seed, k); samples: default sample count; max_attempts: draws per sample before it is skipped;
    base: the base scenario (a scenario file's mapping); generators: generator name -> field
    -> distribution (``gains``: dotted key -> factor distribution); parameters: (dotted key,
    distribution) in file order; source: file name for messages; raw: the file with the base
    inline, JSON-ready (what workers rebuild the family from, and a sweep's identity on resume).
    """

    name: str
    seed: int
    samples: int
    max_attempts: int
    base: dict
    generators: dict[str, dict[str, Distribution]]
    parameters: tuple[tuple[str, Distribution], ...]
    source: str
    raw: dict


def load_family(path: str | Path) -> Family:
    """Read and check the family file ``path``; a base given as a path is read relative to it
    and must be a valid scenario. Raises ``FamilyError``."""
    file_path = Path(path)
    source = file_path.name
    try:
        raw = read_yaml(
            file_path
        )  # as scenario files: size, UTF-8, depth and alias limits, no duplicate keys
    except YamlFileError as exc:
        raise FamilyError(source, "", exc.problem) from None
    if not isinstance(raw, dict):
        raise FamilyError(source, "", f"must be a mapping with a 'base', got {raw!r}")
    raw = dict(raw)
    raw.setdefault("name", file_path.stem)
    base = raw.get("base")
    if isinstance(base, str):
        base_path = file_path.parent / base
        try:
            raw["base"] = load_scenario(base_path).raw
        except ScenarioError as exc:
            raise FamilyError(source, "base", str(exc)) from None
    return family_from_mapping(raw, source)


def family_from_mapping(raw: dict, source: str) -> Family:
    """The family of the mapping ``raw`` (a family file with its base inline)."""
    unknown = sorted(set(raw) - set(FAMILY_KEYS))
    if unknown:
        raise FamilyError(source, unknown[0], f"unknown key (known: {', '.join(FAMILY_KEYS)})")
    if "base" not in raw:
        raise FamilyError(source, "base", "missing required key (a scenario file path or an inline scenario)")
    if not isinstance(raw["base"], dict):
        raise FamilyError(source, "base", f"must be a scenario file path or mapping, got {raw['base']!r}")
    name = raw.get("name", "family")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise FamilyError(source, "name", f"must be a name of letters, digits, '_', '.', '-', got {name!r}")
    seed = _integer(raw.get("seed", 0), source, "seed", 0)
    samples = _integer(raw.get("samples", 10), source, "samples", 1)
    max_attempts = _integer(raw.get("max_attempts", DEFAULT_MAX_ATTEMPTS), source, "max_attempts", 1)

    generate = raw.get("generate") or {}
    if not isinstance(generate, dict):
        raise FamilyError(source, "generate", f"must be a mapping of generators, got {generate!r}")
    generators: dict[str, dict[str, Distribution]] = {}
    for gen_name, spec in generate.items():
        key = f"generate.{gen_name}"
        if gen_name not in GENERATOR_ORDER:
            raise FamilyError(source, key, f"unknown generator (known: {', '.join(GENERATOR_ORDER)})")
        if not isinstance(spec, dict):
            raise FamilyError(source, key, f"must be a mapping of fields, got {spec!r}")
        if gen_name == "gains":
            generators[gen_name] = {k: _gain(v, source, f"{key}.{k}", k) for k, v in spec.items()}
        else:
            generators[gen_name] = _generator(spec, source, key, GENERATOR_FIELDS[gen_name])

    parameters_raw = raw.get("parameters") or {}
    if not isinstance(parameters_raw, dict):
        raise FamilyError(source, "parameters", f"must be a mapping of dotted keys, got {parameters_raw!r}")
    parameters = []
    for dotted, spec in parameters_raw.items():
        key = f"parameters.{dotted}"
        _check_dotted(dotted, source, key)
        parameters.append((dotted, _distribution(spec, source, key)))
    return Family(
        name=name,
        seed=seed,
        samples=samples,
        max_attempts=max_attempts,
        base=raw["base"],
        generators=generators,
        parameters=tuple(parameters),
        source=source,
        raw=raw,
    )


def _integer(value: Any, source: str, key: str, low: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise FamilyError(source, key, f"must be an integer >= {low}, got {value!r}")
    return value


def _distribution(spec: Any, source: str, key: str) -> Distribution:
    try:
        return parse_distribution(spec)
    except DistributionSpecError as exc:
        raise FamilyError(source, key, str(exc)) from None


def _possible_values(dist: Distribution) -> tuple[Any, ...] | None:
    """The values ``dist`` can give, or None for a continuous float distribution."""
    if isinstance(dist, Fixed):
        return (dist.value,)
    if isinstance(dist, Choice):
        return dist.options
    if isinstance(dist, IntegerRange):
        return (dist.low_value, dist.high_value)
    return None


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_kind(dist: Distribution, kind: str, source: str, key: str) -> None:
    values = _possible_values(dist)
    if values is None:  # uniform / normal: floats
        if kind in ("number", "optional"):
            return
        if kind == "fraction" and isinstance(dist, Uniform | Normal):
            low = dist.low_value if isinstance(dist, Uniform) else dist.clip_low
            high = dist.high_value if isinstance(dist, Uniform) else dist.clip_high
            if low >= 0.0 and high <= 1.0:
                return
            raise FamilyError(source, key, "must stay within [0, 1] (use uniform bounds or clip)")
        raise FamilyError(source, key, f"needs {_KIND_TEXT[kind]}, not a continuous distribution")
    for value in values:
        ok = {
            "number": _is_number(value),
            "optional": value is None or _is_number(value),
            "int": isinstance(value, int) and not isinstance(value, bool) and value >= 1,
            "count": isinstance(value, int) and not isinstance(value, bool) and value >= 0,
            "fraction": _is_number(value) and 0.0 <= value <= 1.0,
            "path_type": value in PATH_KEYS,
            "kind": value in ("box", "cylinder"),
        }[kind]
        if not ok:
            raise FamilyError(source, key, f"needs {_KIND_TEXT[kind]}, got {value!r}")


_KIND_TEXT = {
    "number": "a finite number",
    "optional": "a finite number or null",
    "int": "an integer >= 1 (integer or choice)",
    "count": "an integer >= 0 (integer or choice)",
    "fraction": "a number in [0, 1]",
    "path_type": f"a path type ({', '.join(PATH_KEYS)})",
    "kind": "'box' or 'cylinder'",
}


def _generator(
    spec: dict, source: str, key: str, fields: dict[str, tuple[str, Any]]
) -> dict[str, Distribution]:
    unknown = sorted(set(spec) - set(fields))
    if unknown:
        raise FamilyError(source, f"{key}.{unknown[0]}", f"unknown field (known: {', '.join(fields)})")
    out: dict[str, Distribution] = {}
    for field_name, (kind, default) in fields.items():
        field_key = f"{key}.{field_name}"
        if field_name in spec:
            dist = _distribution(spec[field_name], source, field_key)
        elif default is None and kind not in ("optional",):
            raise FamilyError(source, field_key, "missing required field")
        else:
            dist = Fixed(default)
        _check_kind(dist, kind, source, field_key)
        out[field_name] = dist
    return out


def _check_dotted(dotted: str, source: str, key: str) -> None:
    parts = dotted.split(".")
    if not all(parts) or parts[0] not in TOP_LEVEL_KEYS:
        raise FamilyError(
            source, key, f"must be a dotted scenario key starting with one of {', '.join(TOP_LEVEL_KEYS)}"
        )


def _gain(spec: Any, source: str, key: str, dotted: str) -> Distribution:
    parts = dotted.split(".")
    if len(parts) != 2 or parts[0] not in GAIN_SECTIONS:
        raise FamilyError(
            source, key, f"must be <section>.<field> with a section of {', '.join(GAIN_SECTIONS)}"
        )
    names = {f.name for f in dataclasses.fields(GAIN_SECTIONS[parts[0]])}
    if parts[1] not in names:
        raise FamilyError(source, key, f"{GAIN_SECTIONS[parts[0]].__name__} has no field {parts[1]!r}")
    dist = _distribution(spec, source, key)
    _check_kind(dist, "number", source, key)
    return dist


def gain_default(dotted: str) -> Any:
    """The library default of the override field ``dotted`` (``controller.path_gain_m_s``)."""
    section, name = dotted.split(".")
    field = next(f for f in dataclasses.fields(GAIN_SECTIONS[section]) if f.name == name)
    if field.default is not dataclasses.MISSING:
        return field.default
    factory = field.default_factory
    if not callable(factory):
        raise ValueError(f"{dotted} has no library default")
    return factory()
