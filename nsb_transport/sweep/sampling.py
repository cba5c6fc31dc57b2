"""Samples of a family: sample k's scenario, drawn from (family seed, k) and checked by the
scenario loader.

Attempt a of sample k draws everything from ``SeedSequence(seed, spawn_key=(k, a))``, so sample
k is the same scenario whatever other samples were built, in what order or on which machine
(numpy's generators are platform independent at the pinned version). A scenario the loader
rejects is drawn again with the next attempt; after ``max_attempts`` rejections the sample is
skipped (``Sample.scenario`` None). Sample numbers never shift.
"""

from __future__ import annotations

import copy
import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.control.objectives import traversal_time_s
from nsb_transport.paths import circle_path
from nsb_transport.scenario import Scenario, ScenarioError, load_scenario
from nsb_transport.scenario.schema import END_OF_PATH_MARGIN_S, END_OF_PATH_TIME_FACTOR
from nsb_transport.sweep.distributions import Distribution
from nsb_transport.sweep.family import Family, FamilyError, gain_default

FIGURE_EIGHT_LENGTH_PER_R = float(
    np.trapezoid(
        np.sqrt(
            np.sin(t := np.linspace(0.0, 2.0 * np.pi, 20001)) ** 2
            + 4.0 * np.cos(2.0 * t) ** 2
            + 1.0 / (4.0 * np.pi**2)
        ),
        t,
    )
)
"""Arc length of the loader's figure-eight per metre of r [-] (~9.5: r = 60 m gives 569 m)."""
FLAT_TANGENT = 1e-6
"""A path tangent with less horizontal part than this is vertical: obstacles go off along +x."""


@dataclass(frozen=True)
class Sample:
    """Sample ``index`` of a family.

    seed: the sample's seed (its identity in the table; the draws use (family seed, k, attempt));
    attempt: the accepted attempt (None: skipped); scenario: the scenario mapping (None when
    skipped); parameters: column name -> drawn value (scalars); rejections: the loader's message
    for each rejected attempt.
    """

    index: int
    seed: int
    attempt: int | None
    scenario: dict | None
    parameters: dict[str, Any]
    rejections: tuple[str, ...]


def sample_name(index: int) -> str:
    """File and scenario name of sample ``index``: ``sample-00042``."""
    return f"sample-{index:05d}"


def sample_seed(family: Family, index: int) -> int:
    """The seed of sample ``index`` (uint32, from the family seed and the index)."""
    return int(np.random.SeedSequence(family.seed, spawn_key=(index,)).generate_state(1)[0])


def build_sample(family: Family, index: int) -> Sample:
    """Sample ``index`` of ``family``: drawn until the loader accepts it (see the module)."""
    seed = sample_seed(family, index)
    rejections: list[str] = []
    with tempfile.TemporaryDirectory(prefix="nsb-sweep-") as tmp:
        file_path = Path(tmp) / f"{sample_name(index)}.yaml"
        for attempt in range(family.max_attempts):
            draw = _compose(family, index, _rng(family, index, attempt))
            try:
                _validate(draw, file_path)
            except ScenarioError as exc:
                rejections.append(str(exc))
                continue
            return Sample(index, seed, attempt, draw.scenario, draw.parameters, tuple(rejections))
    return Sample(index, seed, None, None, {}, tuple(rejections))


def check_family(family: Family) -> None:
    """Raise FamilyError if the family's generators and parameters do not fit its base (a dotted
    key through a scalar, a list item that does not exist); tried on sample 0's first draw."""
    try:
        _compose(family, 0, _rng(family, 0, 0))
    except DottedKeyError as exc:
        raise FamilyError(family.source, exc.key, exc.problem) from None


class DottedKeyError(KeyError):
    """A dotted key that does not lead anywhere in the scenario: ``key`` (the family's key
    path, ``parameters.path.points.5``) and ``problem``."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(key, problem)
        self.key = key
        self.problem = problem


def _rng(family: Family, index: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(family.seed, spawn_key=(index, attempt)))


def scenario_yaml(scenario: dict, header: str = "") -> str:
    """The scenario mapping as a YAML file's text, ``header`` as leading comment lines."""
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    return comment + yaml.safe_dump(scenario, sort_keys=False, default_flow_style=None, width=100)


def _load(scenario: dict, file_path: Path) -> Scenario:
    file_path.write_text(scenario_yaml(scenario))
    return load_scenario(file_path)


@dataclass(frozen=True)
class _Placement:
    kind: str
    at_fraction: float
    lateral_m: float
    size_m: tuple[float, ...]  # box: length (x), width (y), height; cylinder: radius, height
    gap_m: float | None = None  # near face beyond the fleet's half width [m]; None: lateral_m is the centre's


@dataclass(frozen=True)
class _Draw:
    """One attempt before the loader has seen it: the scenario, the drawn parameters, and what
    needs the loaded path and start formation (x-y jitter (n, 2) [m] or None, obstacles)."""

    scenario: dict
    parameters: dict[str, Any]
    jitter_xy: np.ndarray | None
    placements: list[_Placement]


def _compose(family: Family, index: int, rng: np.random.Generator) -> _Draw:
    """Every draw of one attempt, in a fixed order (the generators', then the parameters')."""
    scenario = {"name": f"{family.name}-{sample_name(index)}"}
    scenario.update((k, v) for k, v in copy.deepcopy(family.base).items() if k != "name")
    params: dict[str, Any] = {}
    gens = family.generators
    jitter_xy = _fleet(gens["fleet"], scenario, rng, params) if "fleet" in gens else None
    if "path" in gens:
        _path(gens["path"], scenario, rng, params)
    if "shares" in gens:
        _shares(gens["shares"], scenario, rng, params)
    if "wind" in gens:
        _wind(gens["wind"], scenario, rng, params)
    for dotted, dist in gens.get("gains", {}).items():
        factor = float(dist.draw(rng))
        current = _get_dotted(scenario, dotted)
        value = gain_default(dotted) if current is None else current
        scaled = (
            [float(v) * factor for v in value]
            if isinstance(value, list | tuple | np.ndarray)
            else float(value) * factor
        )
        _set_dotted(scenario, dotted, scaled, f"generate.gains.{dotted}")
        params[f"gains.{dotted}"] = factor
    for dotted, dist in family.parameters:
        value = dist.draw(rng)
        _set_dotted(scenario, dotted, value, f"parameters.{dotted}")
        params[dotted] = (
            value if value is None or isinstance(value, bool | int | float | str) else json.dumps(value)
        )
    placements = _obstacle_draws(gens["obstacles"], rng, params) if "obstacles" in gens else []
    return _Draw(scenario, params, jitter_xy, placements)


def _validate(draw: _Draw, file_path: Path) -> None:
    """Complete ``draw.scenario`` with what needs the loaded scenario and check it with the
    loader (ScenarioError: rejected)."""
    scenario = draw.scenario
    if draw.jitter_xy is not None or draw.placements:
        loaded = _load(scenario, file_path)
        if draw.jitter_xy is not None:
            positions = loaded.vehicle_pos_enu.copy()
            positions[:, :2] += draw.jitter_xy
            scenario["vehicles"]["positions"] = positions.tolist()
            scenario["vehicles"].pop("height_above_payload", None)
        _place_obstacles(draw.placements, loaded, scenario)
    _load(scenario, file_path)


def _get_dotted(mapping: dict, dotted: str) -> Any:
    node: Any = mapping
    for part in dotted.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            return None
    return node


def _set_dotted(mapping: dict, dotted: str, value: Any, key: str) -> None:
    """Set ``a.b.c`` (list items by index: ``path.points.1``), creating missing or null
    mappings; DottedKeyError (at the family's ``key``) for a list item that does not exist or a
    value in the way."""
    parts = dotted.split(".")
    node: Any = mapping
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not (part.isdigit() and int(part) < len(node)):
                raise DottedKeyError(key, f"{part!r} is no item of a list of {len(node)}")
            if last:
                node[int(part)] = value
            node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            elif node.get(part) is None:
                node[part] = {}  # a section the base leaves out
            node = node[part]
        else:
            where = ".".join(parts[:depth])
            raise DottedKeyError(key, f"{where} is {node!r} in the scenario, not a mapping or list")


def _draw_all(spec: dict[str, Distribution], rng: np.random.Generator) -> dict[str, Any]:
    """Every field of a generator, drawn in field order (the same draws whatever is used)."""
    return {name: dist.draw(rng) for name, dist in spec.items()}


def _fleet(
    spec: dict[str, Distribution], scenario: dict, rng: np.random.Generator, params: dict
) -> np.ndarray | None:
    """Fleet size and regular polygon; returns the x-y jitter (n, 2) [m] of the start positions
    to apply to the loader's start formation, or None."""
    v = _draw_all(spec, rng)
    n = int(v["count"])
    jitter_xy = rng.uniform(-1.0, 1.0, size=(n, 2)) * float(v["position_jitter"])
    vehicles = scenario.get("vehicles") or {}
    yaw = vehicles.get("yaw", "path")
    scenario["vehicles"] = {"count": n, "yaw": yaw if isinstance(yaw, str | int | float) else "path"}
    if "type" in vehicles:  # the base's kinds (a list must match the drawn count: the loader says so)
        scenario["vehicles"]["type"] = vehicles["type"]
    if v["height_above_payload"] is not None:
        scenario["vehicles"]["height_above_payload"] = float(v["height_above_payload"])
    scenario["formation"] = {"side": float(v["side"])}
    if v["orientation"] is not None:
        scenario["formation"]["orientation"] = float(v["orientation"])
    rho = scenario.get("rho")
    if (isinstance(rho, list) and len(rho) != n) or isinstance(rho, dict):
        scenario["rho"] = "even"  # the base's shares were for another fleet
    params.update({"fleet.count": n, "fleet.side": float(v["side"])})
    for name in ("orientation", "height_above_payload", "position_jitter"):
        if v[name] is not None:
            params[f"fleet.{name}"] = float(v[name])
    return jitter_xy if v["position_jitter"] > 0.0 else None


def _nu_max(scenario: dict) -> float:
    path = scenario.get("path")
    if isinstance(path, dict) and "nu_max" in path:
        return float(path["nu_max"])
    return ControllerParams().speed_max_m_s


def _path(spec: dict[str, Distribution], scenario: dict, rng: np.random.Generator, params: dict) -> None:
    """Path of a drawn type and length [m]: every type the loader knows."""
    v = _draw_all(spec, rng)
    kind, length, height = v["type"], float(v["length"]), float(v["height"])
    heading = math.radians(float(v["heading"]))
    n_points = int(v["points"])
    turns = rng.uniform(-1.0, 1.0, size=n_points - 1) * math.radians(float(v["turn"]))
    rises = rng.uniform(-1.0, 1.0, size=n_points - 1) * float(v["rise"])
    nu = float(v["nu_max"]) if v["nu_max"] is not None else _nu_max(scenario)
    start = [0.0, 0.0, height]
    params.update({"path.type": kind, "path.length": length, "path.height": height, "path.nu_max": nu})
    duration: Any = "end_of_path"
    if kind == "figure_eight":
        # Its tightest turn has a radius of r / 8: a drawn r keeps it flyable at any length.
        r = length / FIGURE_EIGHT_LENGTH_PER_R if v["figure_eight_r"] is None else float(v["figure_eight_r"])
        path = {"type": kind, "r": r, "base_height": height}
        params.update({"path.length": r * FIGURE_EIGHT_LENGTH_PER_R, "path.figure_eight_r": r})
    elif kind == "line":
        end = [length * math.cos(heading), length * math.sin(heading), height + float(v["climb"])]
        path = {"type": kind, "start": start, "end": end}
        params.update({"path.heading": float(v["heading"]), "path.climb": float(v["climb"])})
    elif kind == "circle":
        radius = length / (2.0 * math.pi)  # one lap of the drawn length
        path = {"type": kind, "center": start, "radius": radius, "start_angle": float(v["heading"])}
        # A circle has no end: it runs as long as end_of_path would run an open path of its
        # length, at the speed the turn limit leaves on it (as the loader's bound).
        turn_accel = (scenario.get("controller") or {}).get(
            "turn_acceleration_max_m_s2", ControllerParams().turn_acceleration_max_m_s2
        )
        flying_s = traversal_time_s(circle_path(np.array(start), radius), nu, turn_accel)
        duration = flying_s * END_OF_PATH_TIME_FACTOR + END_OF_PATH_MARGIN_S
        params["path.radius"] = radius
    elif kind == "helix":
        radius, climb = float(v["radius"]), float(v["climb"])
        per_turn = math.hypot(2.0 * math.pi * radius, climb)
        path = {
            "type": kind, "center": start, "radius": radius, "climb_per_turn": climb,
            "turns": length / per_turn, "start_angle": float(v["heading"]),
        }  # fmt: skip
        params.update({"path.radius": radius, "path.climb": climb})
    elif kind == "waypoints":
        leg = length / (n_points - 1)
        points = [start]
        direction = heading
        for turn, rise in zip(turns, rises, strict=True):
            x, y, z = points[-1]
            points.append([x + leg * math.cos(direction), y + leg * math.sin(direction), z + float(rise)])
            direction += float(turn)
        path = {"type": kind, "points": points}
        params.update({"path.points": n_points, "path.turn": float(v["turn"])})
    else:  # hover
        path = {"type": kind, "point": start, "heading": float(v["heading"])}
        duration = float(v["hover_duration"])
        del params["path.length"]  # a hover has no length to travel
        params["path.hover_duration"] = duration
    path["nu_max"] = nu
    scenario["path"] = path
    scenario["duration"] = duration


def _shares(spec: dict[str, Distribution], scenario: dict, rng: np.random.Generator, params: dict) -> None:
    """n shares with max/min at most a drawn bound, optionally changing to new ones in flight."""
    v = _draw_all(spec, rng)
    n = int(scenario["vehicles"]["count"])
    bound = max(1.0, float(v["ratio_max"]))
    first = rng.uniform(1.0, bound, size=n)
    second = rng.uniform(1.0, bound, size=n)
    changes = bool(rng.uniform() < float(v["change_probability"]))
    shares = (first / first.sum()).tolist()
    params.update(
        {
            "shares.ratio_max": bound,
            "shares.ratio": float(first.max() / first.min()),
            "shares.changed": changes,
        }
    )
    if not changes:
        scenario["rho"] = shares
        return
    at, ramp = float(v["change_at"]), float(v["change_ramp"])
    scenario["rho"] = {
        "shares": shares,
        "changes": [{"at": at, "ramp": ramp, "shares": (second / second.sum()).tolist()}],
    }
    params["shares.change_at"] = at


def _direction(degrees: float) -> list[float]:
    angle = math.radians(degrees)
    return [math.cos(angle), math.sin(angle), 0.0]


def _wind(spec: dict[str, Distribution], scenario: dict, rng: np.random.Generator, params: dict) -> None:
    """Mean wind of a drawn speed, direction (toward, deg) and onset, plus 1 - cos gusts."""
    v = _draw_all({k: d for k, d in spec.items() if k in ("speed", "direction", "onset", "gust_count")}, rng)
    wind: dict[str, Any] = {
        "toward": _direction(float(v["direction"])),
        "speed": float(v["speed"]),
        "start": float(v["onset"]),
    }
    gusts = []
    for _ in range(int(v["gust_count"])):
        g = _draw_all(
            {k: spec[k] for k in ("gust_peak", "gust_direction", "gust_start", "gust_duration")}, rng
        )
        direction = float(v["direction"]) if g["gust_direction"] is None else float(g["gust_direction"])
        peak = [float(g["gust_peak"]) * c for c in _direction(direction)]
        gusts.append({"peak": peak, "start": float(g["gust_start"]), "duration": float(g["gust_duration"])})
    if gusts:
        wind["gusts"] = gusts
    scenario["wind"] = wind
    params.update(
        {
            "wind.speed": float(v["speed"]),
            "wind.direction": float(v["direction"]),
            "wind.onset": float(v["onset"]),
            "wind.gusts": len(gusts),
        }
    )


def _obstacle_draws(
    spec: dict[str, Distribution], rng: np.random.Generator, params: dict
) -> list[_Placement]:
    count = int(spec["count"].draw(rng))
    placements = []
    for _ in range(count):
        v = _draw_all({k: d for k, d in spec.items() if k != "count"}, rng)
        size: tuple[float, ...]
        if v["kind"] == "box":
            size = (float(v["box_length"]), float(v["box_width"]), float(v["box_height"]))
        else:
            size = (float(v["cylinder_radius"]), float(v["cylinder_height"]))
        gap = None if v["gap"] is None else float(v["gap"])
        placements.append(_Placement(v["kind"], float(v["at"]), float(v["lateral"]), size, gap))
    params["obstacles.count"] = count
    params["obstacles.boxes"] = sum(p.kind == "box" for p in placements)
    gaps = [p.gap_m for p in placements if p.gap_m is not None]
    if gaps:
        params["obstacles.nearest_gap"] = min(gaps)
    else:
        params["obstacles.nearest_lateral"] = min((abs(p.lateral_m) for p in placements), default=None)
    return placements


def _place_obstacles(placements: list[_Placement], loaded: Scenario, scenario: dict) -> None:
    """Ground-standing obstacles at their arc-length fraction, offset sideways from the path: by
    ``lateral_m`` (centre), or with ``gap_m`` by the fleet's half width (its start formation's
    reach plus a vehicle's radius) plus the gap plus the obstacle's half extent across the path,
    on the side of ``lateral_m``'s sign. A negative gap puts the face inside the fleet's swept
    band: the avoidance must move the path by that much (at most K_xi,1 of (10)). An obstacle
    whose stretch of path (its extent along the path plus the fleet's width) overlaps that of
    one already placed on the other side goes to that one's side: two faces within the band
    from both sides would leave no detour (the first sweep hovered fleets between two towers)."""
    if not placements:
        return
    ground_m = loaded.world.ground_height_m
    reach_m = float(np.max(np.linalg.norm(loaded.formation.offsets_m(0.0), axis=1)))
    half_width_m = reach_m + loaded.lidar.vehicle_radius_m
    obstacles = list(scenario.get("obstacles") or [])
    placed: list[tuple[float, float, float]] = []  # (arc length, half stretch along the path, side sign)
    for i, p in enumerate(placements):
        arc_m = p.at_fraction * loaded.path.length_m
        point, tangent = loaded.path.position_and_tangent(arc_m)
        flat = math.hypot(tangent[0], tangent[1])
        side = np.array([-tangent[1], tangent[0]]) / flat if flat > FLAT_TANGENT else np.array([1.0, 0.0])
        along = np.array([side[1], -side[0]])
        lateral_m = p.lateral_m
        if p.gap_m is not None:
            if p.kind == "box":
                extent_m = 0.5 * (abs(side[0]) * p.size_m[0] + abs(side[1]) * p.size_m[1])
                along_m = 0.5 * (abs(along[0]) * p.size_m[0] + abs(along[1]) * p.size_m[1])
            else:
                extent_m = along_m = p.size_m[0]
            stretch_m = along_m + half_width_m
            sign = math.copysign(1.0, p.lateral_m)
            for other_arc_m, other_stretch_m, other_sign in placed:
                if abs(arc_m - other_arc_m) < stretch_m + other_stretch_m:
                    sign = other_sign
            placed.append((arc_m, stretch_m, sign))
            lateral_m = sign * (half_width_m + p.gap_m + extent_m)
        x, y = (point[:2] + lateral_m * side).tolist()
        if p.kind == "box":
            length, width, height = p.size_m
            box = {
                "name": f"sweep box {i}",
                "center": [x, y, ground_m + height / 2.0],
                "size": [length, width, height],
            }
            obstacles.append({"box": box})
        else:
            radius, height = p.size_m
            obstacles.append(
                {
                    "cylinder": {
                        "name": f"sweep cylinder {i}",
                        "center": [x, y],
                        "radius": radius,
                        "height": height,
                    }
                }
            )
    scenario["obstacles"] = obstacles
