"""Figures 5 and 6 from a synthetic run directory: three vehicles in a triangle flying a circle
with the payload below, written with RunBagWriter, plus the summary.json of RunMetrics."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from nsb_transport.analysis.metrics import RunMetrics
from nsb_transport.bag import RunBagWriter, TopicNotFoundError
from nsb_transport.figures import (
    BAG_DIRNAME,
    FIG5_FILENAME,
    FIG6_FILENAME,
    SUMMARY_FILENAME,
    figure_topics,
    load_run,
    plot_run,
)
from nsb_transport.world import Box, Cylinder, World

N = 3
RADIUS_M = 30.0
SPEED_M_S = 3.0
ALTITUDE_M = 20.0
CABLE_M = 6.0
FORMATION_M = 3.0
WIND_ONSET_S = 25.0
WORLD = World(
    (
        Box((RADIUS_M + 9.0, 0.0, 6.0), (4.0, 6.0, 12.0)),  # beside the circle at angle 0
        Cylinder((0.0, RADIUS_M + 10.0), 2.0, height_m=18.0),  # beside it at angle pi/2
    )
)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def centre(t_s: np.ndarray) -> np.ndarray:
    angle = SPEED_M_S / RADIUS_M * t_s
    return np.stack((RADIUS_M * np.cos(angle), RADIUS_M * np.sin(angle), np.full_like(t_s, ALTITUDE_M)), -1)


def write_run(run_dir: Path, duration_s: float = 40.0, state_rate_hz: float = 20.0, omit: str = "") -> Path:
    """A run directory with a bag of ``duration_s`` and its summary.json; topic ``omit`` is not
    written. Returns run_dir."""
    run_dir.mkdir()
    metrics = RunMetrics(
        N, 2.5, WORLD, 0.9, 0.5, WIND_ONSET_S, wind_settle_s=10.0,
        obstacle_margin_before_s=2.0, obstacle_margin_after_s=2.0,
    )  # fmt: skip
    offsets = FORMATION_M * np.array([[math.cos(a), math.sin(a), 0.0] for a in 2 * np.pi * np.arange(N) / N])
    rng = np.random.default_rng(4)
    t_state = np.arange(0.0, duration_s, 1.0 / state_rate_hz)
    t_status = np.arange(0.0, duration_s, 1.0 / 60.0)
    path_points = centre(np.linspace(0.0, 2 * np.pi * RADIUS_M / SPEED_M_S, 400)) - [0.0, 0.0, CABLE_M]
    with RunBagWriter(run_dir / BAG_DIRNAME, N) as bag:

        def write(topic: str, method: str, *args) -> None:
            if topic != omit:
                getattr(bag, method)(*args)

        for t in t_state:
            c = centre(np.array(t))
            swing = 0.3 * math.sin(0.8 * t) + (
                0.8 * math.exp(-(t - WIND_ONSET_S) / 3.0) if t > WIND_ONSET_S else 0.0
            )
            payload = c - [0.0, 0.0, CABLE_M] + [swing, 0.5 * swing, 0.0]
            vehicles = c + offsets + 0.1 * rng.standard_normal((N, 3))
            velocity = SPEED_M_S * np.array(
                [-math.sin(SPEED_M_S / RADIUS_M * t), math.cos(SPEED_M_S / RADIUS_M * t), 0.0]
            )
            write("/payload/state", "write_payload_state", t, payload, velocity)
            for i in range(1, N + 1):
                write(
                    f"/uav{i}/state",
                    "write_vehicle_state",
                    t,
                    i,
                    vehicles[i - 1],
                    [1, 0, 0, 0],
                    velocity,
                    [0, 0, 0],
                )
                norm = 16.0 + 0.4 * math.sin(t + i) + 0.3 * rng.standard_normal()
                write(
                    f"/uav{i}/cable_force_reading", "write_cable_force", t, i, [0, 0, -norm], norm, norm - 0.1
                )
            cables = np.linspace(vehicles, np.broadcast_to(payload, (N, 3)), 5, axis=1)
            bag.write_markers(t, cables, payload, 0.5, path_points, WORLD.boxes, WORLD.cylinders)
            metrics.on_physics(t, vehicles, cables, payload)
        for t in t_status:
            c = centre(np.array(t))
            near = (
                np.min(np.linalg.norm(np.array([[RADIUS_M + 9, 0.0], [0.0, RADIUS_M + 10]]) - c[:2], axis=1))
                < 12.0
            )
            path_error = 0.1 + 0.05 * math.sin(t) + (0.6 if near else 0.0)
            formation = 0.08 + 0.03 * np.sin(t + np.arange(N)) + (0.3 if near else 0.0)
            shares = np.full(N, 1.0 / N) + 0.01 * np.sin(t + np.arange(N))
            shares /= shares.sum()
            force = np.zeros((N, 3))
            force[0, 1] = 0.5 if near else 0.0
            metrics.on_controller(
                t,
                SimpleNamespace(
                    path_error_m=path_error,
                    formation_error_m=formation,
                    measured_shares=shares,
                    load_shares=np.full(N, 1.0 / N),
                    pair_distance_m=np.full(3, FORMATION_M * math.sqrt(3.0)),
                    path_offset_m=np.zeros(3),
                    fictitious_force_world=force,
                ),
            )
            write(
                "/controller/status",
                "write_status",
                t,
                path_error,
                formation,
                SPEED_M_S * t,
                SPEED_M_S,
                shares,
                np.full(N, 1.0 / N),
                np.zeros((0, 2)),
                FORMATION_M * math.sqrt(3.0),
                [1] if near else [],
            )
            for i in range(1, N + 1):
                command = [
                    -SPEED_M_S * math.sin(SPEED_M_S / RADIUS_M * t),
                    SPEED_M_S * math.cos(SPEED_M_S / RADIUS_M * t),
                ]
                write(f"/uav{i}/cmd_vel", "write_cmd_vel", t, i, [*command, 0.1 * math.sin(t), 0.1])
    summary = metrics.summary(True, duration_s, 1.0, 1.0, path_points_m=path_points)
    (run_dir / SUMMARY_FILENAME).write_text(json.dumps(summary, allow_nan=False), encoding="utf-8")
    return run_dir


def png_size(path: Path) -> tuple[int, int]:
    """Width and height [px] from the IHDR chunk of a PNG file."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_run(tmp_path_factory.mktemp("figures") / "run")


def test_plot_run_writes_both_figures_as_valid_pngs(run_dir: Path):
    paths = plot_run(run_dir)
    assert [p.name for p in paths] == [FIG5_FILENAME, FIG6_FILENAME]
    for path in paths:
        width, height = png_size(path)
        assert 1200 <= width <= 4000 and 1200 <= height <= 4000
        assert path.stat().st_size > 50_000  # drawn content, not an empty canvas


def test_the_run_data_are_the_recorded_ones(run_dir: Path):
    data = load_run(run_dir)
    assert data.vehicle_pos_m.shape == (N, 800, 3)
    # Vehicles fly their triangle about the circle, the payload hangs a cable length below.
    centroid = data.vehicle_pos_m.mean(axis=0)
    np.testing.assert_allclose(centroid, centre(data.t_vehicle_s), atol=0.3)
    np.testing.assert_allclose(centroid[:, 2] - data.payload_pos_m[:, 2], CABLE_M, atol=0.3)
    kinds = [zone["kind"] for zone in data.summary["zones"]]
    assert kinds.count("obstacle") == 2 and kinds.count("wind") == 1


def test_all_vehicles_in_the_command_panel_and_another_output_dir(run_dir: Path, tmp_path: Path):
    paths = plot_run(run_dir, out_dir=tmp_path / "figs", cmd_vel_vehicle=None, formation_every_s=4.0, dpi=80)
    assert all(p.parent == tmp_path / "figs" and png_size(p)[0] > 600 for p in paths)
    with pytest.raises(ValueError, match="cmd_vel_vehicle"):
        plot_run(run_dir, out_dir=tmp_path, cmd_vel_vehicle=N + 1)


@pytest.mark.parametrize("topic", ["/uav2/cmd_vel", "/controller/status", "/payload/state"])
def test_a_missing_topic_is_named(tmp_path: Path, topic: str):
    assert topic in figure_topics(N)
    run = write_run(tmp_path / "run", duration_s=3.0, omit=topic)
    with pytest.raises(TopicNotFoundError, match=topic):
        plot_run(run)
    assert not (run / FIG5_FILENAME).exists()


def test_a_run_directory_without_summary_is_refused(tmp_path: Path):
    run = write_run(tmp_path / "run", duration_s=2.0)
    (run / SUMMARY_FILENAME).unlink()
    with pytest.raises(FileNotFoundError, match=SUMMARY_FILENAME):
        plot_run(run)
