"""The paper's Fig. 5 (3D, XY and YZ views) and Fig. 6 (time series) redrawn from a run directory.

A run directory holds (the runner writes it so):

- ``bag/``: the rosbag2 MCAP bag of ``RunBagWriter``. The figures read ``/payload/state``,
  ``/uav{i}/state`` (positions), ``/controller/status`` (path and formation errors, load-share
  targets), ``/uav{i}/cable_force_reading`` (f_i) and ``/uav{i}/cmd_vel`` (v_c), i = 1..n.
- ``summary.json``: ``RunMetrics.summary(...)`` as JSON. The figures read ``n_vehicles``,
  ``zones`` (obstacle and wind zones, shaded in Fig. 6), ``wind_onset_s`` and ``scene``: the
  obstacles (``boxes`` (b, 6) ``[min xyz, max xyz]``, ``cylinders`` (c, 5) ``[cx, cy, r, z_min,
  z_max]``) and the reference path samples ``path_points_m`` (k, 3) [m]. The runner must pass
  ``path_points_m`` to ``summary`` (e.g. ``path.position(np.linspace(0, path.length_m, 2000))``).

Path and obstacles come from summary.json, not from ``/markers``: the static markers may be sent
only once (or not at all), and decoding every MarkerArray of a long run to find them is slow.

Everything is drawn on ``matplotlib.figure.Figure`` objects with the Agg canvas (no pyplot, no
display). World frame ENU [m], times are sim times [s].
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle
from matplotlib.transforms import blended_transform_factory
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from mpl_toolkits.mplot3d.axes3d import Axes3D

from nsb_transport.bag import TopicNotFoundError, read_run

BAG_DIRNAME = "bag"
SUMMARY_FILENAME = "summary.json"
FIG5_FILENAME = "fig5_views.png"
FIG6_FILENAME = "fig6_timeseries.png"

PATH_COLOR = "#1f3b73"
PAYLOAD_COLOR = "#ff7f0e"
FORMATION_COLOR = "#555555"
OBSTACLE_FACE = "#c0392b"
ZONE_COLORS = {"obstacle": "#e74c3c", "wind": "#3498db"}
AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # x, y, z
_CYLINDER_SIDES = 48
LEGEND_RIGHT = {"loc": "upper left", "bbox_to_anchor": (1.005, 1.0), "fontsize": 8.5, "frameon": False}


class RunData(NamedTuple):
    """What the figures draw, from a run directory.

    t_vehicle_s (k,) and vehicle_pos_m (n, k, 3); t_payload_s (p,) and payload_pos_m (p, 3);
    t_status_s (m,), path_error_m (m,), formation_error_m (m, n), rho (m, n); t_force_s (n, f)
    and force_n (n, f) (filtered norms f_i); t_cmd_s (n, c) and cmd_vel_m_s (n, c, 3) (linear
    part of v_c); summary (the parsed summary.json).
    """

    t_vehicle_s: np.ndarray
    vehicle_pos_m: np.ndarray
    t_payload_s: np.ndarray
    payload_pos_m: np.ndarray
    t_status_s: np.ndarray
    path_error_m: np.ndarray
    formation_error_m: np.ndarray
    rho: np.ndarray
    t_force_s: list[np.ndarray]
    force_n: list[np.ndarray]
    t_cmd_s: list[np.ndarray]
    cmd_vel_m_s: list[np.ndarray]
    summary: dict[str, Any]


def figure_topics(n_vehicles: int) -> list[str]:
    """The bag topics the figures need for ``n_vehicles`` vehicles."""
    per_vehicle = [
        f"/uav{i}/{name}"
        for i in range(1, n_vehicles + 1)
        for name in ("state", "cable_force_reading", "cmd_vel")
    ]
    return ["/payload/state", "/controller/status", *per_vehicle]


def load_run(run_dir: Path | str) -> RunData:
    """Read the bag and summary.json of ``run_dir`` (layout in the module docstring).

    FileNotFoundError without summary.json; the bag's errors (``nsb_transport.bag.BagError``) as
    they are, a missing topic as TopicNotFoundError naming it; ValueError if a topic is empty or
    the summary lacks a key.
    """
    run = Path(run_dir)
    summary_path = run / SUMMARY_FILENAME
    if not summary_path.is_file():
        raise FileNotFoundError(f"run directory {run} has no {SUMMARY_FILENAME} (zones, path and obstacles)")
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    missing = [key for key in ("n_vehicles", "zones", "scene") if key not in summary]
    if missing:
        raise ValueError(f"{summary_path} lacks the key(s) {missing} the figures need")
    n = int(summary["n_vehicles"])
    try:
        bag = read_run(run / BAG_DIRNAME, figure_topics(n))
    except TopicNotFoundError as exc:
        raise TopicNotFoundError(f"cannot draw the figures of {run}: {exc}") from exc
    for topic in figure_topics(n):
        if len(bag[topic]) == 0:
            raise ValueError(f"cannot draw the figures of {run}: topic {topic} has no messages")

    states = [bag[f"/uav{i}/state"] for i in range(1, n + 1)]
    t_vehicle = states[0].stamp_s
    # Vehicles are recorded together; resample the others onto vehicle 1's stamps if not.
    vehicle_pos = np.stack(
        [
            np.column_stack([np.interp(t_vehicle, s.stamp_s, s["position_m"][:, a]) for a in range(3)])
            for s in states
        ]
    )
    status = bag["/controller/status"]
    forces = [bag[f"/uav{i}/cable_force_reading"] for i in range(1, n + 1)]
    commands = [bag[f"/uav{i}/cmd_vel"] for i in range(1, n + 1)]
    return RunData(
        t_vehicle_s=t_vehicle,
        vehicle_pos_m=vehicle_pos,
        t_payload_s=bag["/payload/state"].stamp_s,
        payload_pos_m=bag["/payload/state"]["position_m"],
        t_status_s=status.stamp_s,
        path_error_m=status["path_error_m"],
        formation_error_m=status["formation_error_m"],
        rho=status["load_share_target"],
        t_force_s=[f.stamp_s for f in forces],
        force_n=[f["filtered_norm_n"] for f in forces],
        t_cmd_s=[c.stamp_s for c in commands],
        cmd_vel_m_s=[c["linear_m_s"] for c in commands],
        summary=summary,
    )


# -- Fig. 5 -------------------------------------------------------------------------------------


def _box_faces(row: np.ndarray) -> list[np.ndarray]:
    (x0, y0, z0), (x1, y1, z1) = row[:3], row[3:]
    corners = np.array([[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)])
    faces = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [corners[list(face)] for face in faces]


def _cylinder_faces(row: np.ndarray) -> list[np.ndarray]:
    cx, cy, radius, z0, z1 = row
    angle = np.linspace(0.0, 2.0 * np.pi, _CYLINDER_SIDES + 1)
    x, y = cx + radius * np.cos(angle), cy + radius * np.sin(angle)
    sides = [
        np.array([[x[k], y[k], z0], [x[k + 1], y[k + 1], z0], [x[k + 1], y[k + 1], z1], [x[k], y[k], z1]])
        for k in range(_CYLINDER_SIDES)
    ]
    caps = [np.column_stack((x, y, np.full_like(x, z))) for z in (z0, z1)]
    return sides + caps


def _draw_obstacles_3d(ax: Axes3D, boxes: np.ndarray, cylinders: np.ndarray) -> None:
    faces = [f for row in boxes for f in _box_faces(row)] + [
        f for row in cylinders for f in _cylinder_faces(row)
    ]
    # One collection per vertex count: matplotlib 3.11 reads past the end of ragged face lists.
    for count in sorted({len(f) for f in faces}):
        ax.add_collection3d(
            Poly3DCollection(
                [f for f in faces if len(f) == count], facecolor=OBSTACLE_FACE, edgecolor="none", alpha=0.35
            )
        )
    for row in boxes:  # box edges, so the boxes read as solids
        for face in _box_faces(row)[:2]:
            closed = np.vstack((face, face[:1]))
            ax.plot(*closed.T, color="#7b241c", lw=0.6)
        for k in range(4):
            ax.plot(*np.array([_box_faces(row)[0][k], _box_faces(row)[1][k]]).T, color="#7b241c", lw=0.6)


def _draw_obstacles_2d(ax: Axes, boxes: np.ndarray, cylinders: np.ndarray, axes: tuple[int, int]) -> None:
    style: dict[str, Any] = {
        "facecolor": OBSTACLE_FACE,
        "edgecolor": "#7b241c",
        "alpha": 0.45,
        "lw": 0.8,
        "zorder": 1,
    }
    a, b = axes
    for row in boxes:
        ax.add_patch(Rectangle((row[a], row[b]), row[a + 3] - row[a], row[b + 3] - row[b], **style))
    for cx, cy, radius, z0, z1 in cylinders:
        if axes == (0, 1):
            ax.add_patch(Circle((cx, cy), radius, **style))
        else:  # side view: the cylinder's silhouette, its axis at cx or cy
            centre = (cx, cy)[a]
            ax.add_patch(Rectangle((centre - radius, z0), 2.0 * radius, z1 - z0, **style))


def _polygon_order(points_xy: np.ndarray) -> np.ndarray:
    """Indices that walk the vehicles around their centroid (so the polygon does not cross)."""
    offset = points_xy - points_xy.mean(axis=0)
    return np.argsort(np.arctan2(offset[:, 1], offset[:, 0]))


def _snapshots(data: RunData, every_s: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(vehicles (n, 3), payload (3,)) every ``every_s`` [s] from the first vehicle sample."""
    t = data.t_vehicle_s
    times = np.arange(t[0], t[-1] + 1e-9, every_s)
    out = []
    for t_snap in times:
        k = min(int(np.searchsorted(t, t_snap)), len(t) - 1)
        j = min(int(np.searchsorted(data.t_payload_s, t_snap)), len(data.t_payload_s) - 1)
        out.append((data.vehicle_pos_m[:, k], data.payload_pos_m[j]))
    return out


def _bounds(
    data: RunData, reference: np.ndarray, boxes: np.ndarray, cylinders: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (3,) [m] of everything Fig. 5 draws, padded by 4 % (at least 1 m)."""
    corners = [reference, data.payload_pos_m, data.vehicle_pos_m.reshape(-1, 3), boxes.reshape(-1, 3)]
    for cx, cy, radius, z0, z1 in cylinders:
        corners.append(np.array([[cx - radius, cy - radius, z0], [cx + radius, cy + radius, z1]]))
    points = np.concatenate(corners)
    low, high = points.min(axis=0), points.max(axis=0)
    pad = max(0.04 * float(np.max(high - low)), 1.0)
    return low - pad, high + pad


def _vehicle_colors(n: int) -> list:
    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def draw_fig5(data: RunData, path: Path, *, formation_every_s: float = 8.0, dpi: int = 150) -> Path:
    """Fig. 5: 3D view (left), XY view and YZ view (right, equal scales) of the run: desired path, payload
    track, the formation every ``formation_every_s`` [s] (vehicles joined as a polygon, a line
    from each vehicle to the payload) and the obstacles. Writes ``path`` (PNG) and returns it."""
    if not formation_every_s > 0.0:
        raise ValueError(f"formation_every_s must be > 0 [s], got {formation_every_s}")
    scene = data.summary["scene"]
    boxes = np.asarray(scene.get("boxes", []), dtype=float).reshape(-1, 6)
    cylinders = np.asarray(scene.get("cylinders", []), dtype=float).reshape(-1, 5)
    reference = np.asarray(scene.get("path_points_m", []), dtype=float).reshape(-1, 3)
    n = data.vehicle_pos_m.shape[0]
    colors = _vehicle_colors(n)
    snapshots = _snapshots(data, formation_every_s)

    low, high = _bounds(data, reference, boxes, cylinders)
    span = high - low
    # Right column: XY over YZ, each as tall as its equal-aspect data (YZ at least a quarter).
    ratios = (span[1] / span[0], max(span[2] / span[1], 0.25))
    fig = Figure(figsize=(17.0, float(np.clip(6.2 * sum(ratios) + 2.2, 7.0, 15.0))), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1.0), height_ratios=ratios)
    ax3 = fig.add_subplot(grid[:, 0], projection="3d")
    ax_xy = fig.add_subplot(grid[0, 1])
    ax_yz = fig.add_subplot(grid[1, 1])

    # 3D view.
    _draw_obstacles_3d(ax3, boxes, cylinders)
    if len(reference):
        ax3.plot(*reference.T, color=PATH_COLOR, lw=1.2, ls="--")
    ax3.plot(*data.payload_pos_m.T, color=PAYLOAD_COLOR, lw=1.6)
    for vehicles, payload in snapshots:
        ring = vehicles[np.append(order := _polygon_order(vehicles[:, :2]), order[0])]
        ax3.plot(*ring.T, color=FORMATION_COLOR, lw=0.8)
        for i in range(n):
            ax3.plot(*np.array([vehicles[i], payload]).T, color="#999999", lw=0.5)
        ax3.scatter(*vehicles.T, c=colors, s=9, depthshade=False)
        ax3.scatter(*payload, color=PAYLOAD_COLOR, s=10, marker="s", depthshade=False)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set(xlim=(low[0], high[0]), ylim=(low[1], high[1]), zlim=(low[2], high[2]))
    ax3.set_box_aspect(span, zoom=1.05)  # equal scale on the three axes
    ax3.view_init(elev=28.0, azim=-60.0)
    ax3.set_title(f"3D view (formation every {formation_every_s:g} s)")

    # XY and YZ views.
    for ax, (a, b), title in ((ax_xy, (0, 1), "XY view"), (ax_yz, (1, 2), "YZ view")):
        _draw_obstacles_2d(ax, boxes, cylinders, (a, b))
        if len(reference):
            ax.plot(reference[:, a], reference[:, b], color=PATH_COLOR, lw=1.2, ls="--")
        for vehicles, payload in snapshots:
            ring = vehicles[np.append(order := _polygon_order(vehicles[:, :2]), order[0])]
            ax.plot(ring[:, a], ring[:, b], color=FORMATION_COLOR, lw=0.7)
            for i in range(n):
                ax.plot([vehicles[i, a], payload[a]], [vehicles[i, b], payload[b]], color="#999999", lw=0.4)
            ax.scatter(vehicles[:, a], vehicles[:, b], c=colors, s=7, zorder=3)
        ax.plot(data.payload_pos_m[:, a], data.payload_pos_m[:, b], color=PAYLOAD_COLOR, lw=1.4, zorder=2)
        ax.plot(*data.payload_pos_m[0, [a, b]], marker="o", color="k", ms=5, zorder=4)
        ax.plot(*data.payload_pos_m[-1, [a, b]], marker="X", color="k", ms=6, zorder=4)
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
        ax.set(xlim=(low[a], high[a]), ylim=(low[b], high[b]))
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.set_title(title)

    line: dict[str, Any] = {"xdata": [], "ydata": []}
    handles = [
        *(
            [Line2D(**line, color=PATH_COLOR, lw=1.2, ls="--", label="desired path $\\xi^*$")]
            if len(reference)
            else []
        ),
        Line2D(**line, color=PAYLOAD_COLOR, lw=1.6, label="payload $\\xi_l$"),
        Patch(facecolor=OBSTACLE_FACE, alpha=0.45, label="obstacles"),
        *[Line2D(**line, ls="", marker="o", color=colors[i], ms=5, label=f"UAV {i + 1}") for i in range(n)],
        Line2D(**line, color=FORMATION_COLOR, lw=0.8, label="formation polygon"),
        Line2D(**line, color="#999999", lw=0.6, label="vehicle to payload"),
        Line2D(**line, ls="", marker="o", color="k", ms=5, label="start"),
        Line2D(**line, ls="", marker="X", color="k", ms=6, label="end"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 7), frameon=False)
    fig.suptitle("Cooperative payload transport: views of the run (cf. paper Fig. 5)")
    fig.savefig(path, dpi=dpi)
    return path


# -- Fig. 6 -------------------------------------------------------------------------------------


def _shade_zones(axes: list[Axes], zones: list[dict[str, Any]], wind_onset_s: float | None) -> None:
    counts = {"obstacle": 0, "wind": 0}
    top = axes[0]
    label_at = blended_transform_factory(top.transData, top.transAxes)
    for zone in zones:
        kind = zone["kind"]
        counts[kind] += 1
        for ax in axes:
            ax.axvspan(zone["start_s"], zone["end_s"], color=ZONE_COLORS[kind], alpha=0.13, lw=0, zorder=0)
        name = f"obstacle {counts[kind]}" if kind == "obstacle" else "wind"
        top.text(
            0.5 * (zone["start_s"] + zone["end_s"]),
            1.02,
            name,
            transform=label_at,
            ha="center",
            va="bottom",
            fontsize=9,
            color=ZONE_COLORS[kind],
            fontweight="bold",
        )
    if wind_onset_s is not None:
        for ax in axes:
            ax.axvline(wind_onset_s, color=ZONE_COLORS["wind"], lw=1.0, ls="--", zorder=1)


def _annotate(ax: Axes, stats: dict[str, Any], key: str, text: str) -> None:
    """The summary's statistic ``stats[key]`` [m] as a note right of the panel, below its legend."""
    value = stats.get(key)
    if value is not None:
        note = f"{text}:\n{value:.3f} m"
        if stats.get("max") is not None:
            note += f"\nmax (whole run):\n{stats['max']:.3f} m"
        ax.text(
            1.012,
            0.02,
            note,
            transform=ax.transAxes,
            ha="left",
            va="bottom",
            fontsize=8.5,
            bbox={"facecolor": "white", "edgecolor": "#cccccc", "alpha": 0.85, "boxstyle": "round"},
        )


def draw_fig6(data: RunData, path: Path, *, cmd_vel_vehicle: int | None = 1, dpi: int = 150) -> Path:
    """Fig. 6: payload path-following error, formation error per vehicle, force per vehicle f_i
    (filtered norms, with the targets rho_i sum f dashed) and the xyz velocity commands of vehicle
    ``cmd_vel_vehicle`` (from 1; None: all vehicles, one line per vehicle and axis), over time,
    with the obstacle and wind zones of summary.json shaded and labelled. Writes ``path``."""
    n = data.vehicle_pos_m.shape[0]
    if cmd_vel_vehicle is not None and not 1 <= cmd_vel_vehicle <= n:
        raise ValueError(f"cmd_vel_vehicle must be in 1..{n} or None, got {cmd_vel_vehicle}")
    colors = _vehicle_colors(n)
    fig = Figure(figsize=(11.0, 11.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(4, 1, sharex=True))
    ax_path, ax_formation, ax_force, ax_cmd = axes

    ax_path.plot(data.t_status_s, data.path_error_m, color="k", lw=1.0, label="payload")
    ax_path.set_ylabel("path error\n$\\|\\xi_l - \\xi^*(s)\\|$ [m]")

    for i in range(n):
        ax_formation.plot(
            data.t_status_s, data.formation_error_m[:, i], color=colors[i], lw=0.9, label=f"UAV {i + 1}"
        )
    ax_formation.set_ylabel("formation error [m]")
    ax_formation.legend(**LEGEND_RIGHT)

    # Targets rho_i sum_j f_j on vehicle 1's force stamps; equal targets drawn once.
    t_force = data.t_force_s[0]
    total = np.sum(
        [np.interp(t_force, t, f) for t, f in zip(data.t_force_s, data.force_n, strict=True)], axis=0
    )
    rows = np.clip(np.searchsorted(data.t_status_s, t_force, side="right") - 1, 0, len(data.t_status_s) - 1)
    rho = data.rho[rows]
    equal = np.allclose(rho, rho[:, :1])
    for i in range(n):
        ax_force.plot(data.t_force_s[i], data.force_n[i], color=colors[i], lw=0.9, label=f"$f_{i + 1}$")
    for i in range(1 if equal else n):
        ax_force.plot(
            t_force,
            rho[:, i] * total,
            color="k" if equal else colors[i],
            lw=0.8,
            ls="--",
            label="$\\rho_i \\sum_j f_j$" if equal else f"$\\rho_{i + 1} \\sum_j f_j$",
        )
    ax_force.set_ylabel("cable force $f_i$ [N]")
    ax_force.legend(**LEGEND_RIGHT)

    vehicles = range(n) if cmd_vel_vehicle is None else [cmd_vel_vehicle - 1]
    for i in vehicles:
        for a in range(3):
            ax_cmd.plot(
                data.t_cmd_s[i],
                data.cmd_vel_m_s[i][:, a],
                color=AXIS_COLORS[a],
                lw=0.8 if cmd_vel_vehicle is not None else 0.5,
                alpha=1.0 if cmd_vel_vehicle is not None else 0.6,
                label=f"$\\dot{{{'xyz'[a]}}}_c$" if i == vehicles[0] else None,
            )
    who = "all UAVs" if cmd_vel_vehicle is None else f"UAV {cmd_vel_vehicle}"
    ax_cmd.set_ylabel(f"velocity command\n{who} [m/s]")
    ax_cmd.legend(**LEGEND_RIGHT)
    ax_cmd.set_xlabel("time t [s]")

    ax_path.legend(**LEGEND_RIGHT)
    _annotate(ax_path, data.summary.get("path_error_m", {}), "rms_outside_zones", "RMS outside zones")
    _annotate(ax_formation, data.summary.get("formation_error_m", {}), "rms", "RMS, all UAVs")
    _shade_zones(axes, data.summary["zones"], data.summary.get("wind_onset_s"))
    for ax in axes:
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.margins(x=0.0)
    for ax in (ax_path, ax_formation):
        ax.set_ylim(bottom=0.0)
    fig.suptitle("Errors, cable forces and velocity commands (cf. paper Fig. 6)")
    fig.savefig(path, dpi=dpi)
    return path


def plot_run(
    run_dir: Path | str,
    *,
    out_dir: Path | str | None = None,
    formation_every_s: float = 8.0,
    cmd_vel_vehicle: int | None = 1,
    dpi: int = 150,
) -> list[Path]:
    """Draw Fig. 5 (``fig5_views.png``) and Fig. 6 (``fig6_timeseries.png``) of the run in
    ``run_dir`` into ``out_dir`` (default ``run_dir``); returns the two paths. See
    ``draw_fig5``/``draw_fig6`` for the options and ``load_run`` for the errors."""
    data = load_run(run_dir)
    out = Path(run_dir if out_dir is None else out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        draw_fig5(data, out / FIG5_FILENAME, formation_every_s=formation_every_s, dpi=dpi),
        draw_fig6(data, out / FIG6_FILENAME, cmd_vel_vehicle=cmd_vel_vehicle, dpi=dpi),
    ]
