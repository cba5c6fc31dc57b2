"""Hostile scenario files (issue 13, item 4): every one is refused by the loader with one line
naming its key and what is wrong, quickly, and `nsb-transport run` exits 2 leaving nothing behind.

Most cases go through ``load_scenario`` in this process; a representative set also through the
real CLI in a subprocess (its start costs ~1 s, so not all of them). The time guard is generous
(timing belongs in benchmarks): it catches the minutes a hostile file took before, not noise.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from nsb_transport.commands import EXIT_BAD_INPUT
from nsb_transport.scenario import ScenarioError, limits, load_scenario
from nsb_transport.scenario.loader import run_memory_bytes

NSB = str(Path(sys.executable).parent / "nsb-transport")
GUARD_S = 5.0  # per case; the loader needs milliseconds for most and ~1 s for a helicopter trim
BASE = {
    "vehicles": {"count": 2},
    "path": {"type": "line", "start": [0.0, 0.0, 10.0], "end": [20.0, 0.0, 10.0]},
    "duration": 2.0,
}
HUGE_INTEGER = "7" * 5000


def merged(base: dict, edit: dict) -> dict:
    """``base`` with the sections of ``edit`` merged in (one level deep; a path with a type
    replaces the path)."""
    out = copy.deepcopy(base)
    for key, value in edit.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and "type" not in value:
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def scenario(**edit: object) -> bytes:
    return yaml.safe_dump(merged(BASE, edit), sort_keys=False).encode()


def base_with(line: str) -> bytes:
    """BASE as text with one more top-level line (for what yaml.safe_dump cannot write)."""
    return yaml.safe_dump(BASE, sort_keys=False).encode() + line.encode() + b"\n"


def alias_bomb(levels: int = 8) -> bytes:
    """The billion laughs: each level nine aliases of the one before (9^8 values in 400 bytes)."""
    lines = ["name:", '  a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        lines.append(f"  {chr(97 + i)}: &{chr(97 + i)} [" + ",".join([f"*{chr(96 + i)}"] * 9) + "]")
    return ("\n".join(lines) + "\n").encode() + yaml.safe_dump(BASE).encode()


def waypoints_blob(megabytes: int) -> bytes:
    head = b"vehicles: {count: 2}\nduration: 10\npath:\n  type: waypoints\n  points:\n"
    line = b"    - [1.5, 0.0, 10.0]\n"
    return head + line * (megabytes * 2**20 // len(line))


def waypoints_text(count: int) -> bytes:
    head = "vehicles: {count: 2}\nduration: 10\npath:\n  type: waypoints\n  points:\n"
    return (head + "".join(f"    - [{0.5 * i:.1f}, 0.0, 10.0]\n" for i in range(count))).encode()


def deep_block(levels: int) -> bytes:
    return base_with("".join(f"{' ' * i}k{i}:\n" for i in range(levels)) + " " * levels + "x: 1")


def many(entry: object, count: int) -> list:
    return [copy.deepcopy(entry) for _ in range(count)]


def sixteen_vehicles(**edit: object) -> dict:
    """16 vehicles (MAX_VEHICLES) on cables long enough for their 4 m polygon."""
    return merged(merged(BASE, {"vehicles": {"count": 16}, "cable": {"length": 14.0}}), edit)


# (id, file content or a maker of it, key the error names ("" for the whole file), words of the problem)
CASES: list[tuple[str, bytes | Callable[[], bytes], str, str]] = [
    # -- the file itself
    ("binary_png", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)), "", "NUL byte"),
    ("invalid_utf8", b"name: \xff\xfe\xfd\n" + scenario(), "", "not UTF-8"),
    ("latin1_text", "name: caf\xe9\n".encode("latin-1") + scenario(), "", "not UTF-8"),
    ("utf16_text", scenario().decode().encode("utf-16"), "", "NUL byte"),
    ("too_large", lambda: b"# padding\n" * 30_000 + scenario(), "", "larger than 262144 bytes"),
    ("waypoints_50_mb", lambda: waypoints_blob(50), "", "larger than 262144 bytes"),
    (
        "nesting_100k_flow",
        lambda: b"name: " + b"[" * 100_000 + b"]" * 100_000 + b"\n",
        "",
        "nested deeper than 32",
    ),
    ("nesting_block", lambda: deep_block(400), "", "nested deeper than 32"),
    ("alias_bomb", alias_bomb, "", "more than 100000 values"),
    ("alias_expansion_below_limit", lambda: alias_bomb(5), "name", "must be a non-empty string"),
    ("undefined_alias", base_with("name: *nowhere"), "", "YAML syntax error"),
    (
        "python_object_tag",
        base_with('name: !!python/object/apply:os.system ["true"]'),
        "",
        "YAML syntax error",
    ),
    ("two_documents", scenario() + b"---\n" + scenario(), "", "YAML syntax error"),
    ("empty_file", b"", "", "empty"),
    ("top_level_list", b"- vehicles\n- path\n", "", "must be a mapping"),
    ("control_char_key", base_with('"a\\u0007b": 1'), "a\\x07b", "unknown key"),
    ("newline_key", base_with('"line1\\nline2": 1'), "line1\\nline2", "unknown key"),
    ("huge_key", lambda: base_with("? " + "k" * 100_000 + "\n: 1"), "k" * 40, "..."),
    ("huge_name", lambda: scenario(name="n" * 100_000), "name", "at most 100 printable"),
    ("name_with_slash", scenario(name="../../etc/x"), "name", "without /"),
    ("integer_key", base_with("123: 4"), "123", "unknown key"),
    # -- numbers and counts
    (
        "integer_5000_digits",
        scenario().replace(b"count: 2", b"count: " + HUGE_INTEGER.encode()),
        "vehicles.count",
        "an integer of 5000 digits",
    ),
    (
        "integer_5000_digits_as_length",
        scenario(path={"type": "figure_eight", "r": 60}).replace(b"r: 60", b"r: " + HUGE_INTEGER.encode()),
        "path.r",
        "an integer of 5000 digits",
    ),
    ("count_1e9", scenario(vehicles={"count": 1e9}), "vehicles.count", "integer from 2 to 16"),
    ("count_int_1e9", scenario(vehicles={"count": 10**9}), "vehicles.count", "MAX_VEHICLES"),
    (
        "count_one",
        scenario(vehicles={"count": 1}, formation={"offsets": [[0.0, 0.0]]}),
        "vehicles.count",
        "MIN_VEHICLES",
    ),
    ("count_negative", scenario(vehicles={"count": -5}), "vehicles.count", "integer from 2"),
    ("count_true", scenario(vehicles={"count": True}), "vehicles.count", "integer from 2"),
    ("masses_1e8", scenario(cable={"masses": 1e8}), "cable.masses", "must be an integer"),
    ("masses_int_1e8", scenario(cable={"masses": 10**8}), "cable.masses", "MAX_CABLE_MASSES"),
    ("duration_1e300", scenario(duration=1e300), "duration", "MAX_DURATION_S"),
    ("duration_inf", scenario().replace(b"duration: 2.0", b"duration: .inf"), "duration", "finite"),
    ("duration_nan", scenario().replace(b"duration: 2.0", b"duration: .nan"), "duration", "finite"),
    ("duration_over_limit", scenario(duration=limits.MAX_DURATION_S + 1.0), "duration", "MAX_DURATION_S"),
    ("payload_1e9_kg", scenario(payload={"mass": 1e9}), "payload.mass", "beyond the fleet's thrust"),
    ("payload_edge_zero", scenario(payload={"edge": 0.0}), "payload.edge", "> 0"),
    (
        "spring_rate_1e12",
        scenario(cable={"spring_rate": 1e12}),
        "cable.spring_rate",
        "MAX_PARAMETER_MAGNITUDE",
    ),
    ("spring_rate_1e8", scenario(cable={"spring_rate": 1e8}), "cable.spring_rate", "MAX_CABLE_SUBSTEPS"),
    ("spring_rate_1e7", scenario(cable={"spring_rate": 1e7}), "cable", "no hanging equilibrium"),
    ("spring_damping_1e9", scenario(cable={"spring_damping": 1e9}), "cable.spring_damping", "sub-steps"),
    ("link_mass_tiny", scenario(cable={"link_mass": 1e-12}), "cable.link_mass", "sub-steps"),
    ("cable_length_1e6", scenario(cable={"length": 1e6}), "cable.length", "MAX_CABLE_LENGTH_M"),
    (
        "radius_1e300",
        scenario(helicopter={"main_rotor_radius_m": 1e300}),
        "helicopter.main_rotor_radius_m",
        "MAX_PARAMETER_MAGNITUDE",
    ),
    (
        "gear_ratio_1e_300",
        scenario(helicopter={"tail_gear_ratio": 1e-300}),
        "helicopter.tail_gear_ratio",
        "MIN_PARAMETER_MAGNITUDE",
    ),
    (
        "tail_gear_ratio_zero",
        scenario(helicopter={"tail_gear_ratio": 0.0}),
        "helicopter.tail_gear_ratio",
        "> 0",
    ),
    (
        "ground_repulsion_1e9",
        scenario(environment={"ground_repulsion_n_m": 1e9}),
        "environment.ground_repulsion_n_m",
        "sub-steps",
    ),
    ("gravity_zero", scenario(environment={"gravity_m_s2": 0.0}), "helicopter", "cannot hover"),
    ("aero_disabled", scenario(helicopter={"aero_enabled": False}), "helicopter.aero_enabled", "hover trim"),
    ("physics_step_0_01", scenario(testbed={"physics_step_s": 0.01}), "adaptation.rate_hz", "must divide"),
    (
        "physics_step_1e_9",
        scenario(testbed={"physics_step_s": 1e-9}),
        "testbed.physics_step_s",
        "MIN_PHYSICS_STEP_S",
    ),
    (
        "cable_substeps_1e9",
        scenario(testbed={"cable_substeps": 10**9}),
        "testbed.cable_substeps",
        "MAX_CABLE_SUBSTEPS",
    ),
    (
        "adaptation_rate_tiny",
        scenario(adaptation={"rate_hz": 0.001}, controller={"rate_hz": 0.001}),
        "adaptation.rate_hz",
        "MIN_RATE_HZ",
    ),
    (
        "lidar_resolution_tiny",
        scenario(lidar={"horizontal_resolution_deg": 0.001}),
        "lidar",
        "MAX_LIDAR_BEAMS",
    ),
    ("lidar_channels_1e5", scenario(lidar={"vertical_channels": 100_000}), "lidar", "MAX_LIDAR_BEAMS"),
    (
        "filter_window_1e9",
        scenario(controller={"force_filter_window": 10**9}),
        "controller.force_filter_window",
        "MAX_FORCE_FILTER_WINDOW",
    ),
    (
        "memory_long_fast_run",
        scenario(duration=limits.MAX_DURATION_S, controller={"rate_hz": 500.0}, record={"states_hz": 500.0}),
        "duration",
        "MAX_RUN_MEMORY_BYTES",
    ),
    (
        "tracker_step_tiny",
        scenario(controller={"tracker_step_m": 1e-6}),
        "controller.tracker_step_m",
        "MAX_TRACKER_SAMPLES",
    ),
    (
        "tracker_window_huge_on_a_circle",
        scenario(
            path={"type": "circle", "center": [0, 0, 10], "radius": 10},
            controller={"tracker_window_m": 1e9},
        ),
        "controller.tracker_step_m",
        "MAX_TRACKER_SAMPLES",
    ),
    (
        "flybar_lock_1e9",
        scenario(helicopter={"flybar_lock_number": 1e9}),
        "helicopter",
        "cannot hover at the start",
    ),
    (
        "inertia_tiny",
        scenario(helicopter={"inertia_zz_kg_m2": 1e-12}),
        "helicopter",
        "cannot hover at the start",
    ),
    # -- paths
    ("line_end_1e300", scenario(path={"end": [1e300, 0.0, 10.0]}), "path.end[0]", "MAX_EXTENT_M"),
    (
        "line_too_short",
        scenario(path={"end": [1e-300, 0.0, 10.0], "start": [0.0, 0.0, 10.0]}),
        "path.end",
        "MIN_PATH_LENGTH_M",
    ),
    ("figure_eight_r_1e300", scenario(path={"type": "figure_eight", "r": 1e300}), "path.r", "MAX_EXTENT_M"),
    (
        "figure_eight_too_long",
        scenario(path={"type": "figure_eight", "r": 50_000.0}),
        "path.r",
        "MAX_PATH_LENGTH_M",
    ),
    (
        "helix_1e9_turns",
        scenario(path={"type": "helix", "center": [0, 0, 10], "radius": 10, "turns": 1e9}),
        "path.turns",
        "MAX_PATH_LENGTH_M",
    ),
    (
        "circle_radius_tiny",
        scenario(path={"type": "circle", "center": [0, 0, 10], "radius": 1e-9}),
        "path.radius",
        "MIN_PATH_LENGTH_M",
    ),
    ("waypoints_too_many", lambda: waypoints_text(limits.MAX_WAYPOINTS + 1), "path.points", "MAX_WAYPOINTS"),
    (
        "waypoints_coincide",
        scenario(path={"type": "waypoints", "points": [[0, 0, 10], [1e-300, 0, 10], [9, 0, 10]]}),
        "path.points[1]",
        "MIN_PATH_LENGTH_M",
    ),
    (
        "hover_point_1e300",
        scenario(path={"type": "hover", "point": [1e300, 0, 10]}),
        "path.point[0]",
        "MAX_EXTENT_M",
    ),
    ("path_type_list", scenario(path={"type": ["line"]}), "path.type", "unknown path type"),
    (
        "path_type_huge_integer",
        scenario().replace(b"type: line", b"type: " + HUGE_INTEGER.encode()),
        "path.type",
        "unknown path type",
    ),
    (
        "end_of_path_forever",
        scenario(duration="end_of_path", path={"nu_max": 1e-9}),
        "duration",
        "MAX_DURATION_S",
    ),
    # -- the rest of the world
    (
        "obstacles_too_many",
        scenario(obstacles=many({"box": {"center": [50, 50, 1], "size": [1, 1, 1]}}, 101)),
        "obstacles",
        "MAX_OBSTACLES",
    ),
    (
        "gusts_too_many",
        scenario(wind={"gusts": many({"peak": [0.1, 0, 0], "start": 1, "duration": 1}, 101)}),
        "wind.gusts",
        "MAX_GUSTS",
    ),
    ("wind_1e300", scenario(wind={"velocity": [1e300, 0, 0]}), "wind.velocity[0]", "MAX_EXTENT_M"),
    (
        "wind_speed_100",
        scenario(wind={"toward": [1, 0, 0], "speed": 100.0}),
        "wind.speed",
        "MAX_WIND_SPEED_M_S",
    ),
    (
        "gusts_add_up",
        scenario(wind={"velocity": [30, 0, 0], "gusts": [{"peak": [0, 30, 0], "start": 1, "duration": 1}]}),
        "wind",
        "MAX_WIND_SPEED_M_S",
    ),
    (
        "formation_changes_too_many",
        scenario(formation={"changes": [{"at": 10.0 * i + 1, "ramp": 1, "side": 4} for i in range(101)]}),
        "formation.changes",
        "MAX_CHANGES",
    ),
    (
        "formation_change_at_1e300",
        scenario(formation={"changes": [{"at": 1e300, "side": 5}]}),
        "formation.changes[0].at",
        "MAX_DURATION_S",
    ),
    (
        "rho_changes_too_many",
        scenario(rho={"changes": [{"at": 1.0 * i, "shares": [0.5, 0.5]} for i in range(101)]}),
        "rho.changes",
        "MAX_CHANGES",
    ),
    ("formation_side_1e300", scenario(formation={"side": 1e300}), "formation.side", "MAX_EXTENT_M"),
    (
        "positions_1e300",
        scenario(vehicles={"count": 2, "positions": [[1e300, 0, 15], [4, 0, 15]]}),
        "vehicles.positions[0][0]",
        "MAX_EXTENT_M",
    ),
]
CLI_CASES = (
    "binary_png", "invalid_utf8", "nesting_100k_flow", "alias_bomb", "waypoints_50_mb", "integer_5000_digits",
    "count_1e9", "count_one", "masses_1e8", "duration_1e300", "payload_1e9_kg", "spring_rate_1e12",
    "physics_step_0_01", "spring_rate_1e7", "memory_long_fast_run",
)  # fmt: skip


def content(case: bytes | Callable[[], bytes]) -> bytes:
    return case() if callable(case) else case


def test_at_least_sixty_hostile_inputs_and_the_cli_ones_are_among_them():
    names = [name for name, *_ in CASES]
    assert len(names) >= 60 and len(set(names)) == len(names)
    assert set(CLI_CASES) <= set(names)


def refused_as(message: str, file: Path, key: str) -> bool:
    """The one line starts with the file and the key (as shown: control characters escaped; a
    key that fills the line is cut)."""
    shown_in_full = len(message) < limits.MAX_MESSAGE_CHARS
    return message.startswith(f"{file.name}: {key}" + (": " if key and shown_in_full else ""))


@pytest.mark.parametrize(("name", "text", "key", "words"), CASES, ids=[c[0] for c in CASES])
def test_hostile_file_is_refused_in_one_line_naming_its_key(tmp_path, name, text, key, words):
    file = tmp_path / f"{name}.yaml"
    file.write_bytes(content(text))
    start = time.perf_counter()
    with pytest.raises(ScenarioError) as info:
        load_scenario(file)
    elapsed = time.perf_counter() - start
    message = str(info.value)
    assert elapsed < GUARD_S, f"{elapsed:.1f} s"
    assert message.isprintable() and len(message) <= limits.MAX_MESSAGE_CHARS, message
    assert refused_as(message, file, key) and (key or info.value.key == ""), message
    assert words in message, message


def run_cli(file: Path, out: Path, cwd: Path) -> tuple[subprocess.CompletedProcess, float]:
    start = time.perf_counter()
    result = subprocess.run(
        [NSB, "run", str(file), "--out", str(out), "--quiet", "--no-plot"],
        capture_output=True,
        timeout=120,
        cwd=cwd,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    return result, time.perf_counter() - start


@pytest.fixture(scope="module")
def cli_start_s(tmp_path_factory) -> float:
    """Wall time of `run` on a missing file: the CLI's start (imports), which the guard allows
    on top of the loader's time (it is 1-5 s here, with the machine's load)."""
    where = tmp_path_factory.mktemp("start")
    result, elapsed = run_cli(where / "nowhere.yaml", where / "run", where)
    assert result.returncode == EXIT_BAD_INPUT and b"file not found" in result.stderr
    return elapsed


@pytest.mark.parametrize("name", CLI_CASES)
def test_cli_exits_2_with_one_line_and_leaves_no_run_directory(tmp_path, name, cli_start_s):
    _, text, key, words = next(case for case in CASES if case[0] == name)
    file = tmp_path / f"{name}.yaml"
    file.write_bytes(content(text))
    out = tmp_path / "run"
    result, elapsed = run_cli(file, out, tmp_path)
    stderr = result.stderr.decode("utf-8", "replace")
    assert result.returncode == EXIT_BAD_INPUT, stderr
    assert len(stderr.splitlines()) == 1 and stderr.startswith(f"nsb-transport: {file.name}: "), stderr
    assert refused_as(stderr.strip().removeprefix("nsb-transport: "), file, key) and words in stderr, stderr
    assert result.stdout == b""
    assert not out.exists() and not (tmp_path / "bags").exists()
    assert elapsed - cli_start_s < GUARD_S, f"{elapsed:.1f} s, the CLI's start {cli_start_s:.1f} s"


# ----------------------------------------------------------------------------- within the limits


def test_special_files_are_refused_without_being_read(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)  # opening it would block until a writer came
    loop = tmp_path / "loop.yaml"
    loop.symlink_to(loop)
    with pytest.raises(ScenarioError, match="cannot read the file"):
        load_scenario(loop)
    for path in (fifo, tmp_path, Path("/dev/zero")):
        with pytest.raises(ScenarioError, match="not a regular file"):
            load_scenario(path)
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "nowhere.yaml")


def test_at_the_limits_a_scenario_still_loads(tmp_path):
    file = tmp_path / "edge.yaml"
    data = sixteen_vehicles(cable={"length": 14.0, "masses": limits.MAX_CABLE_MASSES}, duration=600.0)
    file.write_text(yaml.safe_dump(data))
    sc = load_scenario(file)
    assert sc.n_vehicles == limits.MAX_VEHICLES and sc.cables.cable.n_masses == limits.MAX_CABLE_MASSES
    file.write_bytes(waypoints_text(limits.MAX_WAYPOINTS))
    assert len(file.read_bytes()) <= limits.MAX_FILE_BYTES
    start = time.perf_counter()
    assert load_scenario(file).path_type == "waypoints"
    assert time.perf_counter() - start < GUARD_S
    # Aliases are allowed when they expand to little: one vector shared by two keys.
    file.write_bytes(
        base_with("wind: {velocity: &v [1.0, 0.0, 0.0], gusts: [{peak: *v, start: 1, duration: 1}]}")
    )
    assert load_scenario(file).wind.velocity_enu(1.5)[0] > 1.0
    file.write_bytes(base_with("").replace(b"count: 2", b"count: 0000000000000000002"))  # 19 digits
    assert load_scenario(file).n_vehicles == 2
    # An angle of 1e300 deg is one turn's worth (its cos and sin in radians lost every digit).
    file.write_bytes(scenario(formation={"orientation": 1e300}))
    offsets = load_scenario(file).formation.offsets_m(0.0)
    assert abs(offsets.mean(axis=0)).max() < 1e-12 and np.linalg.norm(
        offsets[0] - offsets[1]
    ) == pytest.approx(4.0)


def test_memory_estimate_grows_with_what_the_run_keeps(tmp_path):
    file = tmp_path / "mem.yaml"
    file.write_bytes(scenario(duration=600.0))
    sc = load_scenario(file)
    cable, lidar, rates, record = sc.cables.cable, sc.lidar, sc.rates, sc.record
    short = run_memory_bytes(600.0, 2, cable, lidar, rates, record)
    long = run_memory_bytes(6000.0, 2, cable, lidar, rates, record)
    assert long["duration"][0] == pytest.approx(10 * short["duration"][0])
    assert run_memory_bytes(600.0, 4, cable, lidar, rates, record)["lidar"][0] == 2 * short["lidar"][0]
    # Ten minutes at the default rates: some tens of MB beyond the process, far from the limit.
    assert 1e6 < short["duration"][0] < 1e8
    assert sum(size for size, _ in short.values()) < limits.MAX_RUN_MEMORY_BYTES
