"""visualization_msgs/Marker builders for a run: cables, payload, path and obstacles in the
``world`` frame (ENU) [m], and each vehicle's body in its ``uav{i}/base_link`` frame, so that a
bag opens usefully in Foxglove or RViz.

Markers carry the sim time they are sent at (``stamp``; the static parts' default 0 reads as
"latest transform"). Lifetime 0 keeps every marker until it is replaced (same namespace and
id); body markers are ``frame_locked``, so they move with their frame's transform. Obstacles
use the packed rows of ``nsb_transport.world``: boxes ``[x_min, y_min, z_min, x_max, y_max,
z_max]`` and cylinders ``[cx, cy, radius, z_min, z_max]``. A vehicle kind's body is drawn by its
entry of ``BODY_SHAPES`` (kind name -> function of its parameter set giving ``Shape`` s).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from rosbags.typesys.store import Typestore

from nsb_transport.bag.types import MARKER_ARRAY, FixedLayout, Message, default_message, default_typestore

MARKER = "visualization_msgs/msg/Marker"
WORLD_FRAME = "world"

# RGBA colours [0..1].
CABLE_RGBA = (0.15, 0.15, 0.15, 1.0)
PAYLOAD_RGBA = (1.0, 0.55, 0.0, 1.0)
PATH_RGBA = (0.1, 0.4, 1.0, 1.0)
OBSTACLE_RGBA = (0.8, 0.1, 0.1, 0.6)

BODY_RGBA = (0.2, 0.2, 0.25, 1.0)
ROTOR_RGBA = (0.3, 0.6, 0.9, 0.45)

# visualization_msgs/Marker type constants.
CUBE, CYLINDER, LINE_STRIP, LINE_LIST = 1, 3, 4, 5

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
    frame: str = WORLD_FRAME,
) -> Message:
    marker = default_message(store, MARKER)
    marker.header.stamp.sec, marker.header.stamp.nanosec = stamp
    marker.header.frame_id = frame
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
) -> Message:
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


def path_marker(
    points_m: np.ndarray, store: Typestore | None = None, stamp: tuple[int, int] = (0, 0)
) -> Message:
    """The reference path as a LINE_STRIP (ns ``path``, id 0) through ``points_m`` (k, 3) [m]."""
    store = store or default_typestore()
    marker = _marker(store, stamp, "path", 0, LINE_STRIP, PATH_RGBA)
    marker.scale.x = PATH_WIDTH_M
    marker.points = _points(store, points_m, "path_points")
    return marker


def box_markers(boxes: np.ndarray, store: Typestore | None = None, stamp: tuple[int, int] = (0, 0)) -> list:
    """One CUBE per box (ns ``boxes``, id from 0); ``boxes`` (b, 6) rows
    ``[x_min, y_min, z_min, x_max, y_max, z_max]`` [m]."""
    store = store or default_typestore()
    markers = []
    for k, row in enumerate(_rows(boxes, 6, "boxes")):
        low, high = np.array(row[:3]), np.array(row[3:])
        if np.any(high <= low):
            raise ValueError(f"box {k}: max corner {high.tolist()} not above min corner {low.tolist()}")
        marker = _marker(store, stamp, "boxes", k, CUBE, OBSTACLE_RGBA)
        pos, scale = marker.pose.position, marker.scale
        pos.x, pos.y, pos.z = (0.5 * (low + high)).tolist()
        scale.x, scale.y, scale.z = (high - low).tolist()
        markers.append(marker)
    return markers


def cylinder_markers(
    cylinders: np.ndarray, store: Typestore | None = None, stamp: tuple[int, int] = (0, 0)
) -> list:
    """One vertical CYLINDER per row (ns ``cylinders``, id from 0); ``cylinders`` (c, 5) rows
    ``[center_x, center_y, radius, z_min, z_max]`` [m]."""
    store = store or default_typestore()
    markers = []
    for k, (cx, cy, radius, z_min, z_max) in enumerate(_rows(cylinders, 5, "cylinders")):
        if radius <= 0.0 or z_max <= z_min:
            raise ValueError(
                f"cylinder {k}: needs radius > 0 and z_max > z_min, got {radius}, {z_min}, {z_max}"
            )
        marker = _marker(store, stamp, "cylinders", k, CYLINDER, OBSTACLE_RGBA)
        pos, scale = marker.pose.position, marker.scale
        pos.x, pos.y, pos.z = cx, cy, 0.5 * (z_min + z_max)
        scale.x = scale.y = 2.0 * radius
        scale.z = z_max - z_min
        markers.append(marker)
    return markers


def marker_array(markers: Sequence[Message], store: Typestore | None = None) -> Message:
    """A visualization_msgs/MarkerArray of ``markers``."""
    store = store or default_typestore()
    return store.types[MARKER_ARRAY](markers=list(markers))


# -- vehicle bodies ------------------------------------------------------------------------------


class Shape(NamedTuple):
    """One part of a vehicle's body marker in its body frame (FLU) [m]: a Marker type (CUBE,
    CYLINDER, LINE_LIST), the part's centre, its orientation (w, x, y, z), its scale (for a
    LINE_LIST x is the line width) and, for a LINE_LIST, the points (k, 3) in pairs."""

    marker_type: int
    position_m: tuple[float, float, float]
    scale_m: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    orientation_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    points_m: tuple[tuple[float, float, float], ...] = ()


ROTOR_DISC_THICKNESS_M = 0.02  # drawn thickness of a rotor disc
XCELL_FUSELAGE_M = (0.8, 0.2, 0.3)  # drawn fuselage box (length, width, height) about the c.g.
XCELL_TAIL_BOOM_WIDTH_M = 0.04
QUADROTOR_BODY_M = (0.15, 0.15, 0.08)  # drawn central body box
QUADROTOR_ARM_WIDTH_M = 0.02
_QUARTER_TURN_ABOUT_X = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)  # disc axis z -> y


def xcell_body(params: Any) -> list[Shape]:
    """The X-Cell .60 (``XCellParams``): main-rotor disc (radius R at the hub height h_mr), tail
    rotor disc (radius r in the x-z plane at l_tr behind, h_tr above the c.g.), tail boom and
    fuselage."""
    radius, hub = params.main_rotor_radius_m, params.hub_height_m
    tail_radius, tail_x, tail_z = (
        params.tail_rotor_radius_m,
        -params.tail_rotor_arm_m,
        params.tail_rotor_height_m,
    )
    return [
        Shape(CYLINDER, (0.0, 0.0, hub), (2 * radius, 2 * radius, ROTOR_DISC_THICKNESS_M), ROTOR_RGBA),
        Shape(
            CYLINDER,
            (tail_x, 0.0, tail_z),
            (2 * tail_radius, 2 * tail_radius, ROTOR_DISC_THICKNESS_M),
            ROTOR_RGBA,
            _QUARTER_TURN_ABOUT_X,
        ),  # fmt: skip
        Shape(
            CUBE,
            (0.5 * tail_x, 0.0, 0.5 * tail_z),
            (-tail_x, XCELL_TAIL_BOOM_WIDTH_M, XCELL_TAIL_BOOM_WIDTH_M),
            BODY_RGBA,
        ),  # fmt: skip
        Shape(CUBE, (0.0, 0.0, 0.0), XCELL_FUSELAGE_M, BODY_RGBA),
    ]


def quadrotor_body(params: Any) -> list[Shape]:
    """A quadrotor in X (``QuadrotorParams``: hubs at (+-rotor_arm_x_m, +-rotor_arm_y_m,
    rotor_height_m)): the two arms, a disc per rotor (radius 0.9 of the hub spacing's half, so
    neighbours do not overlap) and the body box."""
    ax, ay, h = params.rotor_arm_x_m, params.rotor_arm_y_m, params.rotor_height_m
    hubs = [(ax, ay, h), (-ax, -ay, h), (ax, -ay, h), (-ax, ay, h)]
    radius = 0.9 * min(ax, ay)
    shapes = [
        Shape(LINE_LIST, (0.0, 0.0, 0.0), (QUADROTOR_ARM_WIDTH_M, 0.0, 0.0), BODY_RGBA, points_m=tuple(hubs)),
        Shape(CUBE, (0.0, 0.0, 0.0), QUADROTOR_BODY_M, BODY_RGBA),
    ]
    shapes += [
        Shape(CYLINDER, hub, (2 * radius, 2 * radius, ROTOR_DISC_THICKNESS_M), ROTOR_RGBA) for hub in hubs
    ]
    return shapes


# Vehicle kind (the scenario's ``vehicles.type``) -> its body shapes from its parameter set.
BODY_SHAPES: dict[str, Callable[[Any], list[Shape]]] = {
    "xcell60": xcell_body,
    "quadrotor": quadrotor_body,
}


def body_markers(
    i: int, kind: str, params: Any, stamp: tuple[int, int], store: Typestore | None = None
) -> list:
    """Vehicle ``i``'s (from 1) body as frame-locked markers in ``uav{i}/base_link`` (ns
    ``uav{i}/body``, ids from 0), drawn by ``BODY_SHAPES[kind]`` from its ``params``."""
    store = store or default_typestore()
    if kind not in BODY_SHAPES:
        raise ValueError(f"no body marker for vehicle kind {kind!r}; known: {sorted(BODY_SHAPES)}")
    markers = []
    for k, shape in enumerate(BODY_SHAPES[kind](params)):
        marker = _marker(store, stamp, f"uav{i}/body", k, shape.marker_type, shape.rgba, f"uav{i}/base_link")
        marker.frame_locked = True
        pos, q = marker.pose.position, marker.pose.orientation
        pos.x, pos.y, pos.z = (float(c) for c in shape.position_m)
        q.w, q.x, q.y, q.z = (float(c) for c in shape.orientation_wxyz)
        marker.scale.x, marker.scale.y, marker.scale.z = (float(c) for c in shape.scale_m)
        if shape.points_m:
            marker.points = _points(store, np.array(shape.points_m), "body points")
        markers.append(marker)
    return markers


# -- the dynamic markers as bytes ----------------------------------------------------------------

_MARKER_LAYOUTS_KEPT = 8


class CableMarkerLayouts:
    """Serialised /markers messages (cables and payload, optionally path and obstacles) from
    templates: one ``FixedLayout`` per distinct shape and static content, so repeating the same
    path and obstacles costs nothing extra."""

    def __init__(self, store: Typestore | None = None) -> None:
        self.store = store or default_typestore()
        self._layouts: dict[tuple, FixedLayout] = {}

    def _layout(
        self,
        cables: np.ndarray,
        payload_edge: float,
        path_points: np.ndarray | None,
        boxes: np.ndarray | None,
        cylinders: np.ndarray | None,
    ) -> FixedLayout:
        statics = [
            None if a is None else np.ascontiguousarray(a, dtype=float)
            for a in (path_points, boxes, cylinders)
        ]
        key = (
            cables.shape,
            float(payload_edge),
            *(None if a is None else (a.shape, a.tobytes()) for a in statics),
        )
        layout = self._layouts.get(key)
        if layout is not None:
            return layout
        path, box_rows, cylinder_rows = statics
        store = self.store
        markers = [
            *cable_markers(cables, (0, 0), store=store),
            payload_marker(np.zeros(3), payload_edge, (0, 0), store=store),
            *([] if path is None else [path_marker(path, store=store)]),
            *([] if box_rows is None else box_markers(box_rows, store=store)),
            *([] if cylinder_rows is None else cylinder_markers(cylinder_rows, store=store)),
        ]
        paths = []
        for k, cable in enumerate(cables):
            paths += [f"markers[{k}].header.stamp.sec", f"markers[{k}].header.stamp.nanosec"]
            for j in range(len(cable)):
                paths += [f"markers[{k}].points[{j}].{axis}" for axis in "xyz"]
        payload = f"markers[{len(cables)}]"
        paths += [f"{payload}.header.stamp.sec", f"{payload}.header.stamp.nanosec"]
        paths += [f"{payload}.pose.position.{axis}" for axis in "xyz"]
        if len(self._layouts) >= _MARKER_LAYOUTS_KEPT:  # static parts that keep changing
            self._layouts.clear()
        layout = FixedLayout(store, MARKER_ARRAY, marker_array(markers, store=store), paths)
        self._layouts[key] = layout
        return layout

    def pack(
        self,
        time_ns: int,
        cables: np.ndarray,
        payload_pos: np.ndarray,
        payload_edge: float,
        path_points: np.ndarray | None = None,
        boxes: np.ndarray | None = None,
        cylinders: np.ndarray | None = None,
    ) -> bytearray:
        """The MarkerArray stamped ``time_ns`` [ns] (see ``RunBagWriter.write_markers``)."""
        cables = np.asarray(cables, dtype=float)
        if cables.ndim != 3 or cables.shape[2] != 3:
            raise ValueError(f"cables must have shape (n, m, 3) [m], got {cables.shape}")
        payload = np.asarray(payload_pos, dtype=float)
        if payload.size != 3:
            raise ValueError(f"payload_pos must hold (3,) numbers, got shape {payload.shape}")
        layout = self._layout(cables, payload_edge, path_points, boxes, cylinders)
        sec, nanosec = divmod(int(time_ns), 1_000_000_000)
        values: list = []
        for cable in cables.reshape(len(cables), -1).tolist():
            values += (sec, nanosec, *cable)
        values += (sec, nanosec, *payload.reshape(3).tolist())
        return layout.pack(values)
