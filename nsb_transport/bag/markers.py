"""visualization_msgs/Marker builders for a run: cables, payload, path and obstacles, all in the
``world`` frame (ENU) [m], so that a bag opens usefully in Foxglove or RViz.

Static markers (path, obstacles) carry stamp 0, which viewers read as "latest transform"; the
dynamic ones carry the sim time. Lifetime 0 keeps every marker until it is replaced (same
namespace and id). Obstacles use the packed rows of ``nsb_transport.world``: boxes
``[x_min, y_min, z_min, x_max, y_max, z_max]`` and cylinders ``[cx, cy, radius, z_min, z_max]``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rosbags.typesys.store import Typestore

from nsb_transport.bag.types import MARKER_ARRAY, default_message, default_typestore

MARKER = "visualization_msgs/msg/Marker"
WORLD_FRAME = "world"

# RGBA colours [0..1].
CABLE_RGBA = (0.15, 0.15, 0.15, 1.0)
PAYLOAD_RGBA = (1.0, 0.55, 0.0, 1.0)
PATH_RGBA = (0.1, 0.4, 1.0, 1.0)
OBSTACLE_RGBA = (0.8, 0.1, 0.1, 0.6)

# visualization_msgs/Marker type constants.
CUBE, CYLINDER, LINE_STRIP = 1, 3, 4

CABLE_WIDTH_M = 0.05
PATH_WIDTH_M = 0.15


def _points(store: Typestore, points_m: np.ndarray, name: str) -> list:
    array = np.asarray(points_m, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (k, 3) [m], got {array.shape}")
    point = store.types["geometry_msgs/msg/Point"]
    return [point(x, y, z) for x, y, z in array.tolist()]


def _rows(values: np.ndarray, width: int, name: str) -> list[list[float]]:
    array = np.asarray(values, dtype=float)
    if array.size == 0:
        return []
    if array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"{name} must have shape (k, {width}), got {array.shape}")
    return array.tolist()


def _marker(
    store: Typestore,
    stamp: tuple[int, int],
    ns: str,
    marker_id: int,
    marker_type: int,
    rgba: Sequence[float],
) -> object:
    marker = default_message(store, MARKER)
    marker.header.stamp.sec, marker.header.stamp.nanosec = stamp
    marker.header.frame_id = WORLD_FRAME
    marker.ns = ns
    marker.id = marker_id
    marker.type = marker_type
    marker.pose.orientation.w = 1.0
    marker.color.r, marker.color.g, marker.color.b, marker.color.a = (float(c) for c in rgba)
    return marker


def cable_markers(cables_m: np.ndarray, stamp: tuple[int, int], store: Typestore | None = None) -> list:
    """One LINE_STRIP per cable (ns ``cables``, id = vehicle index from 1) through its points
    ``cables_m`` (n, m, 3) [m, ENU], vehicle end first or last as given."""
    store = store or default_typestore()
    cables = np.asarray(cables_m, dtype=float)
    if cables.ndim != 3 or cables.shape[2] != 3:
        raise ValueError(f"cables_m must have shape (n, m, 3) [m], got {cables.shape}")
    markers = []
    for i, cable in enumerate(cables, start=1):
        marker = _marker(store, stamp, "cables", i, LINE_STRIP, CABLE_RGBA)
        marker.scale.x = CABLE_WIDTH_M
        marker.points = _points(store, cable, "cable points")
        markers.append(marker)
    return markers


def payload_marker(
    position_m: np.ndarray, edge_m: float, stamp: tuple[int, int], store: Typestore | None = None
) -> object:
    """The payload as a CUBE (ns ``payload``, id 0) of edge ``edge_m`` [m] centred at
    ``position_m`` (3,) [m, ENU]."""
    store = store or default_typestore()
    if not edge_m > 0.0:
        raise ValueError(f"payload edge_m must be > 0, got {edge_m}")
    marker = _marker(store, stamp, "payload", 0, CUBE, PAYLOAD_RGBA)
    pos = marker.pose.position
    pos.x, pos.y, pos.z = (float(c) for c in np.asarray(position_m, dtype=float).reshape(3))
    marker.scale.x = marker.scale.y = marker.scale.z = float(edge_m)
    return marker


def path_marker(points_m: np.ndarray, store: Typestore | None = None) -> object:
    """The reference path as a LINE_STRIP (ns ``path``, id 0) through ``points_m`` (k, 3) [m]."""
    store = store or default_typestore()
    marker = _marker(store, (0, 0), "path", 0, LINE_STRIP, PATH_RGBA)
    marker.scale.x = PATH_WIDTH_M
    marker.points = _points(store, points_m, "path_points")
    return marker


def box_markers(boxes: np.ndarray, store: Typestore | None = None) -> list:
    """One CUBE per box (ns ``boxes``, id from 0); ``boxes`` (b, 6) rows
    ``[x_min, y_min, z_min, x_max, y_max, z_max]`` [m]."""
    store = store or default_typestore()
    markers = []
    for k, row in enumerate(_rows(boxes, 6, "boxes")):
        low, high = np.array(row[:3]), np.array(row[3:])
        if np.any(high <= low):
            raise ValueError(f"box {k}: max corner {high.tolist()} not above min corner {low.tolist()}")
        marker = _marker(store, (0, 0), "boxes", k, CUBE, OBSTACLE_RGBA)
        pos, scale = marker.pose.position, marker.scale
        pos.x, pos.y, pos.z = (0.5 * (low + high)).tolist()
        scale.x, scale.y, scale.z = (high - low).tolist()
        markers.append(marker)
    return markers


def cylinder_markers(cylinders: np.ndarray, store: Typestore | None = None) -> list:
    """One vertical CYLINDER per row (ns ``cylinders``, id from 0); ``cylinders`` (c, 5) rows
    ``[center_x, center_y, radius, z_min, z_max]`` [m]."""
    store = store or default_typestore()
    markers = []
    for k, (cx, cy, radius, z_min, z_max) in enumerate(_rows(cylinders, 5, "cylinders")):
        if radius <= 0.0 or z_max <= z_min:
            raise ValueError(
                f"cylinder {k}: needs radius > 0 and z_max > z_min, got {radius}, {z_min}, {z_max}"
            )
        marker = _marker(store, (0, 0), "cylinders", k, CYLINDER, OBSTACLE_RGBA)
        pos, scale = marker.pose.position, marker.scale
        pos.x, pos.y, pos.z = cx, cy, 0.5 * (z_min + z_max)
        scale.x = scale.y = 2.0 * radius
        scale.z = z_max - z_min
        markers.append(marker)
    return markers


def marker_array(markers: Sequence[object], store: Typestore | None = None) -> object:
    """A visualization_msgs/MarkerArray of ``markers``."""
    store = store or default_typestore()
    return store.types[MARKER_ARRAY](markers=list(markers))
