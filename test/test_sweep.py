"""nsb-transport sweep: family files, reproducible samples, local and Dask runs, outputs, Ctrl-C
and --resume, failed samples re-run with nsb-transport run."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from nsb_transport import cli
from nsb_transport.control.controller_params import ControllerParams
from nsb_transport.scenario import load_scenario
from nsb_transport.sweep.command import SweepProgress
from nsb_transport.sweep.family import FamilyError, load_family
from nsb_transport.sweep.results import METRICS, check_status, metric_value
from nsb_transport.sweep.sampling import build_sample, check_family, sample_seed, scenario_yaml

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "scenarios" / "sweeps" / "smoke.yaml"
NSB_TRANSPORT = [sys.executable, "-m", "nsb_transport.cli"]
BASE = {
    "vehicles": {"count": 3},
    "payload": {"mass": 2.0},
    "cable": {"length": 5.0, "masses": 10},
    "path": {"type": "line", "start": [0.0, 0.0, 10.0], "end": [20.0, 0.0, 10.0]},
}


def write_family(tmp_path: Path, family: dict, name: str = "fam.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(family, sort_keys=False))
    return path


def records(out_dir: Path) -> dict[int, dict]:
    return {
        r["index"]: r for r in (json.loads(p.read_text()) for p in (out_dir / "summaries").glob("*.json"))
    }


# --------------------------------------------------------------------------- family files


@pytest.mark.parametrize(
    ("family", "key", "problem"),
    [
        ({"base": BASE, "sampels": 3}, "sampels", "unknown key"),
        ({"samples": 3}, "base", "missing required key"),
        ({"base": "missing.yaml"}, "base", "file not found"),
        (
            {"base": BASE, "parameters": {"payload.mass": {"uniform": [5, 1]}}},
            "parameters.payload.mass",
            "low <= high",
        ),
        (
            {"base": BASE, "parameters": {"payloads.mass": 3.0}},
            "parameters.payloads.mass",
            "dotted scenario key",
        ),
        (
            {"base": BASE, "parameters": {"cable.length": {"normal": [5, -1]}}},
            "parameters.cable.length",
            "std >= 0",
        ),
        ({"base": BASE, "generate": {"path": {"type": "spiral"}}}, "generate.path.type", "path type"),
        (
            {"base": BASE, "generate": {"path": {"type": "line", "lenght": 5}}},
            "generate.path.lenght",
            "unknown field",
        ),
        (
            {"base": BASE, "generate": {"fleet": {"count": {"uniform": [2, 4]}}}},
            "generate.fleet.count",
            "integer",
        ),
        (
            {"base": BASE, "generate": {"fleet": {"side": 3.0}}},
            "generate.fleet.count",
            "missing required field",
        ),
        (
            {"base": BASE, "generate": {"gains": {"controller.nope": 1.0}}},
            "generate.gains.controller.nope",
            "no field",
        ),
        ({"base": BASE, "generate": {"storm": {}}}, "generate.storm", "unknown generator"),
        (
            {"base": BASE, "parameters": {"path.start.5": 1.0}},
            "parameters.path.start.5",
            "no item of a list of 3",
        ),
        (
            {"base": BASE, "parameters": {"payload.mass.kg": 1.0}},
            "parameters.payload.mass.kg",
            "payload.mass is 2.0",
        ),
    ],
)
def test_bad_family_gives_one_line_naming_the_key_and_exit_2(tmp_path, capsys, family, key, problem):
    path = write_family(tmp_path, family)
    with pytest.raises(FamilyError) as error:
        check_family(load_family(path))
    assert error.value.key == key
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"fam.yaml: {key}: " in err and problem in err
    assert not (tmp_path / "out").exists()


def test_duplicate_key_and_yaml_errors_give_the_line(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("base: {vehicles: {count: 2}}\nseed: 1\nseed: 2\n")
    with pytest.raises(
        FamilyError, match=r"dup.yaml: line 3, column 1: YAML syntax error: duplicate key 'seed'"
    ):
        load_family(path)
    path.write_text("base: [\n")
    with pytest.raises(FamilyError, match=r"dup.yaml: line \d+, column \d+: YAML syntax error"):
        load_family(path)


def test_unreachable_scheduler_is_bad_input_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("nsb_transport.sweep.backends.DASK_CONNECT_TIMEOUT", "1s")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(SMOKE), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:1" in capsys.readouterr().err
    assert not out.exists()


def test_an_empty_scheduler_address_is_bad_input_not_a_local_sweep(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["sweep", str(SMOKE), "--out", str(out), "--scheduler", ""]) == 2
    assert "--scheduler: an empty address" in capsys.readouterr().err
    assert not out.exists()


def test_existing_output_needs_resume_and_the_same_family(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "something").write_text("")
    assert cli.main(["sweep", str(SMOKE), "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert cli.main(["sweep", str(SMOKE), "--out", str(out), "--resume"]) == 2
    assert "holds no sweep of this family" in capsys.readouterr().err


# --------------------------------------------------------------------------- samples


def test_sample_k_is_the_same_scenario_whatever_was_built_before():
    family = load_family(SMOKE)
    forward = {k: build_sample(family, k) for k in range(6)}
    again = load_family(SMOKE)
    backward = {k: build_sample(again, k) for k in reversed(range(6))}
    for k in range(6):
        assert forward[k] == backward[k]
        assert scenario_yaml(forward[k].scenario) == scenario_yaml(backward[k].scenario)
    assert len({json.dumps(s.scenario, sort_keys=True) for s in forward.values()}) == 6
    assert len({s.seed for s in forward.values()}) == 6
    reseeded = dataclasses.replace(family, seed=family.seed + 1)
    assert build_sample(reseeded, 0).scenario != forward[0].scenario
    assert sample_seed(reseeded, 0) != forward[0].seed


def test_rejected_draws_are_counted_and_drawn_again_or_the_sample_skipped(tmp_path):
    # A 0.5 m cable is shorter than any vehicle's distance from the centroid: the loader rejects it.
    family = load_family(
        write_family(tmp_path, {"base": BASE, "parameters": {"cable.length": {"choice": [0.5, 6.0]}}})
    )
    samples = [build_sample(family, k) for k in range(8)]
    assert all(s.scenario["cable"]["length"] == 6.0 for s in samples)
    rejected = [s for s in samples if s.rejections]
    assert rejected, "with p = 1/2 per draw, 8 samples without a rejection is a 1/256 case"
    for s in rejected:
        assert s.attempt == len(s.rejections)
        assert all("cable.length" in m and "too short" in m for m in s.rejections)
    hopeless = load_family(
        write_family(
            tmp_path, {"base": BASE, "max_attempts": 3, "parameters": {"cable.length": 0.5}}, "bad.yaml"
        )
    )
    skipped = build_sample(hopeless, 0)
    assert skipped.scenario is None and skipped.attempt is None and len(skipped.rejections) == 3


def test_generators_build_what_they_draw(tmp_path):
    family = {
        "base": BASE,
        "generate": {
            "fleet": {"count": 4, "side": 4.0, "position_jitter": 0.2},
            "path": {"type": "line", "length": 40.0, "height": 12.0, "heading": {"uniform": [0.0, 360.0]}},
            "shares": {"ratio_max": 2.5, "change_probability": 1.0, "change_at": 10.0},
            "wind": {"speed": 6.0, "direction": 90.0, "onset": 3.0, "gust_count": 2, "gust_start": 5.0},
            "obstacles": {
                "count": 2,
                "kind": {"choice": ["box", "cylinder"]},
                "lateral": 15.0,
                "box_height": 8.0,
            },
            "gains": {"controller.path_gain_m_s": 2.0, "controller.formation_gain_m_s": 0.5},
        },
    }
    fam = load_family(write_family(tmp_path, family))
    for k in range(3):
        sample = build_sample(fam, k)
        s = sample.scenario
        positions = s["vehicles"]["positions"]
        assert len(positions) == 4
        loaded = load_scenario(write_family(tmp_path, s, "s.yaml"))
        assert loaded.n_vehicles == 4 and loaded.path_type == "line"
        assert loaded.path.length_m == pytest.approx(40.0, rel=0.05)
        shares = s["rho"]["shares"]
        assert sum(shares) == pytest.approx(1.0) and max(shares) / min(shares) <= 2.5
        assert s["rho"]["changes"][0]["at"] == 10.0
        assert (
            s["wind"]["toward"] == pytest.approx([0.0, 1.0, 0.0], abs=1e-12) and len(s["wind"]["gusts"]) == 2
        )
        obstacles = s["obstacles"]
        assert len(obstacles) == 2
        for o in obstacles:
            if "box" in o:
                assert o["box"]["center"][2] == pytest.approx(
                    o["box"]["size"][2] / 2.0
                )  # stands on the ground
            xy = o.get("box", o.get("cylinder"))["center"][:2]  # 15 m beside the line's middle
            points = loaded.path.position(np.linspace(0.0, loaded.path.length_m, 401))
            assert min(math.dist(xy, p[:2]) for p in points) == pytest.approx(15.0, abs=0.05)
        default = ControllerParams()
        assert s["controller"]["path_gain_m_s"] == [2.0 * g for g in default.path_gain_m_s]
        assert s["controller"]["formation_gain_m_s"] == 0.5 * default.formation_gain_m_s


@pytest.mark.parametrize("path_type", ["figure_eight", "line", "circle", "helix", "waypoints", "hover"])
def test_every_path_type_gives_a_valid_scenario_of_the_drawn_length(tmp_path, path_type):
    family = {
        "base": BASE,
        "generate": {
            "path": {"type": path_type, "length": 150.0, "nu_max": 2.0, "radius": 20.0, "climb": 3.0}
        },
    }
    sample = build_sample(load_family(write_family(tmp_path, family)), 0)
    assert sample.attempt == 0
    loaded = load_scenario(write_family(tmp_path, sample.scenario, "s.yaml"))
    assert loaded.path_type == path_type
    if path_type == "hover":
        assert loaded.duration_s == 60.0
    else:
        assert loaded.path.length_m == pytest.approx(150.0, rel=0.03)
    if path_type == "circle":
        assert loaded.duration_s == pytest.approx(150.0 / 2.0 * 1.5 + 30.0)  # as end_of_path bounds a line


# --------------------------------------------------------------------------- sweeps


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("sweep") / "local"
    status = cli.main(["sweep", str(SMOKE), "--out", str(out), "--workers", "2", "--quiet"])
    return out, status


def test_local_sweep_writes_table_report_plots_and_summaries(local_sweep):
    out, status = local_sweep
    recs = records(out)
    assert sorted(recs) == [0, 1, 2, 3]
    assert status == (0 if all(r["status"] == "passed" for r in recs.values()) else 1)
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert [row["sample"] for row in table] == [0, 1, 2, 3]
    for row in table:
        record = recs[row["sample"]]
        summary = record["summary"]
        assert row["status"] == record["status"] and row["seed"] == record["seed"]
        assert row["passed"] == bool(summary["passed"])
        assert row["sim_time_s"] == summary["sim_time_s"]
        for metric in METRICS:
            assert row[metric.column] == metric_value(summary, metric)
        for name, check in summary["checks"].items():
            assert row[f"check_{name}"] == check_status(check)
        for name, value in record["parameters"].items():
            assert row[name] == value
        assert row["wall_time_s"] > 0.0
    assert "fleet.count" in table[0] and "path.type" in table[0]
    csv_header = (out / "results.csv").read_text().splitlines()[0]
    assert '"sample"' in csv_header and '"path_rms_outside_m"' in csv_header
    report = (out / "report.md").read_text()
    assert "Success rate:" in report and "### `path.type`" in report and "## Worst cases" in report
    assert (out / "plots" / "path_rms_outside_m.png").stat().st_size > 1000
    assert not (out / "runs").exists()  # summaries only without --keep
    assert all(r["summary"]["message_counts"] == {} for r in recs.values())  # and no bag written
    failed = {p.name for p in (out / "failed").glob("*.yaml")}
    assert failed == {f"sample-{k:05d}.yaml" for k, r in recs.items() if r["status"] != "passed"}


def test_dask_local_cluster_gives_the_same_results(local_sweep, tmp_path):
    distributed = pytest.importorskip("distributed")
    out_local, _ = local_sweep
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        out = tmp_path / "dask"
        status = cli.main(
            [
                "sweep",
                str(SMOKE),
                "--out",
                str(out),
                "--scheduler",
                cluster.scheduler_address,
                "--keep",
                "--quiet",
                "--no-plot",
            ]
        )
    assert status in (0, 1)
    for k in range(4):  # --keep: whole run directories, bag included (the local sweep wrote none)
        run_dir = out / "runs" / f"sample-{k:05d}"
        assert (run_dir / "bag" / "metadata.yaml").is_file() and (run_dir / "summary.json").is_file()
    local, remote = records(out_local), records(out)
    assert sorted(remote) == [0, 1, 2, 3]
    for k in remote:  # a sample run twice (other process, backend, with a bag) gives the same summary
        assert remote[k]["scenario"] == local[k]["scenario"]
        a, b = local[k]["summary"], remote[k]["summary"]
        for key in (
            "path_error_m",
            "formation_error_m",
            "load_share_error_pp",
            "distance",
            "checks",
            "sim_time_s",
        ):
            assert a[key] == b[key], key


def test_failed_sample_file_reruns_with_nsb_transport_run(tmp_path):
    # 4 s are too short for the 20 m line: path_completed fails.
    family = write_family(
        tmp_path, {"name": "short", "samples": 1, "base": BASE, "parameters": {"duration": 4.0}}
    )
    out = tmp_path / "out"
    assert cli.main(["sweep", str(family), "--out", str(out), "--workers", "1", "--quiet", "--no-plot"]) == 1
    record = records(out)[0]
    assert record["status"] == "failed" and record["exit_status"] == 1
    scenario_file = out / "failed" / "sample-00000.yaml"
    assert "nsb-transport run failed/sample-00000.yaml" in scenario_file.read_text()
    run_dir = tmp_path / "rerun"
    done = subprocess.run(
        [*NSB_TRANSPORT, "run", str(scenario_file), "--out", str(run_dir), "--no-plot", "--quiet"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert done.returncode == 1, done.stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    for key in ("path_progress", "path_error_m", "distance", "checks"):
        assert summary[key] == record["summary"][key], key


def test_ctrl_c_keeps_finished_samples_and_resume_runs_only_the_rest(tmp_path):
    out = tmp_path / "out"
    arguments = ["sweep", str(SMOKE), "--out", str(out), "--samples", "2", "--workers", "1", "--no-plot"]
    process = subprocess.Popen(
        [*NSB_TRANSPORT, *arguments], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60.0
    while not list((out / "summaries").glob("*.json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 130, err
    first = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "summaries").glob("*.json")}
    assert len(first) == 1  # one worker: the second sample was running
    assert len(pq.read_table(out / "results.parquet")) == 1  # tabled what finished
    assert not list(out.glob("summaries/*.partial"))
    assert cli.main([*arguments, "--resume", "--quiet"]) in (0, 1)
    after = {p.name: p for p in (out / "summaries").glob("*.json")}
    assert sorted(after) == ["sample-00000.json", "sample-00001.json"]
    for name, (mtime, content) in first.items():  # finished samples were not run again
        assert after[name].stat().st_mtime_ns == mtime and after[name].read_bytes() == content
    assert [row["sample"] for row in pq.read_table(out / "results.parquet").to_pylist()] == [0, 1]


def test_progress_line_shows_counts_and_eta_on_a_terminal_only():
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    terminal, pipe = Terminal(), io.StringIO()
    for stream in (terminal, pipe):
        progress = SweepProgress(stream, "smoke", total=4, done=1)
        progress.update(force=True)
        progress.finished(passed=False)
        progress.close()
    lines = terminal.getvalue().split("\r")
    assert "1/4 samples" in lines[1] and "ETA --:--" in lines[1]  # nothing finished in this session yet
    assert "2/4 samples, 1 not passed" in lines[2] and "ETA 0:00" in lines[2]
    assert pipe.getvalue() == ""


def test_obstacle_gap_places_the_near_face_beside_the_band_the_fleet_sweeps(tmp_path):
    family = {
        "base": BASE,
        "generate": {
            "path": {"type": "line", "length": 40.0, "heading": 0.0},
            "obstacles": {"count": 1, "lateral": {"choice": [-1.0, 1.0]}, "gap": 2.0, "box_width": 3.0},
        },
    }
    fam = load_family(write_family(tmp_path, family))
    sides = set()
    for k in range(6):
        scenario = build_sample(fam, k).scenario
        loaded = load_scenario(write_family(tmp_path, scenario, "s.yaml"))
        reach = float(np.max(np.linalg.norm(loaded.formation.offsets_m(0.0), axis=1)))
        box = scenario["obstacles"][0]["box"]
        near_face = abs(box["center"][1]) - box["size"][1] / 2.0  # the line runs along +x at y = 0
        assert near_face == pytest.approx(reach + loaded.lidar.vehicle_radius_m + 2.0)
        sides.add(math.copysign(1.0, box["center"][1]))
    assert sides == {-1.0, 1.0}


def test_obstacles_facing_each_other_across_the_path_go_to_one_side(tmp_path):
    """Three towers drawn at the same station on random sides would leave a slot narrower than
    the fleet's band; the family puts them on one side, and leaves apart ones on their sides."""
    family = {
        "base": BASE,
        "generate": {
            "path": {"type": "line", "length": 100.0, "heading": 0.0},
            "obstacles": {
                "count": 3,
                "kind": "cylinder",
                "lateral": {"choice": [-1.0, 1.0]},
                "gap": -1.0,
                "at": {"uniform": [0.5, 0.52]},
                "cylinder_radius": 1.0,
            },
        },
    }
    fam = load_family(write_family(tmp_path, family))
    mixed = 0
    for k in range(8):
        scenario = build_sample(fam, k).scenario
        sides = {math.copysign(1.0, o["cylinder"]["center"][1]) for o in scenario["obstacles"]}
        assert len(sides) == 1
    spread = json.loads(json.dumps(family))
    spread["generate"]["obstacles"]["at"] = {"choice": [0.1, 0.9]}
    fam = load_family(write_family(tmp_path, spread, "spread.yaml"))
    for k in range(8):
        scenario = build_sample(fam, k).scenario
        by_station: dict[float, set[float]] = {}
        for o in scenario["obstacles"]:
            x, y = o["cylinder"]["center"]
            by_station.setdefault(round(x), set()).add(math.copysign(1.0, y))
        assert all(len(s) == 1 for s in by_station.values())
        mixed += len({next(iter(s)) for s in by_station.values()}) > 1
    assert mixed > 0  # stations 80 m apart keep their own sides


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (b"base: {vehicles: {count: 2}}\nname: caf\xe9\n", "line 2: not UTF-8 text"),
        (b"base: {vehicles: {count: 2}}\n\0", "NUL byte"),
        (b"a: " + b"[" * 40 + b"]" * 40 + b"\n", "YAML beyond a limit"),
        (b"base: {vehicles: {count: 2}}\n# " + b"x" * 300_000 + b"\n", "larger than"),
    ],
)
def test_hostile_family_files_give_one_line_and_exit_2(tmp_path, capsys, content, problem):
    """Family files are read as scenario files are (issue 13): binary, deep or huge input is
    one clear line, not a traceback."""
    path = tmp_path / "fam.yaml"
    path.write_bytes(content)
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and problem in err and "fam.yaml" in err
    assert not (tmp_path / "out").exists()
