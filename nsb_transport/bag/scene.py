"""What a 3D viewer (Foxglove, RViz) needs of a run, as serialised messages: one producer for
the embedded bag writer, the node graph's simulator and a live view.

==============  ===============================  ================================================
topic           type                             sent
==============  ===============================  ================================================
/tf             tf2_msgs/TFMessage               at every viewer sample (``record.viewer_hz``) and
                                                 every new LiDAR scan, so each cloud's frame
                                                 resolves at its own stamp without interpolation
/tf_static      tf2_msgs/TFMessage               transient local; at the start and with /scene
/markers        visualization_msgs/MarkerArray   at every marker sample (``record.markers_hz``):
                                                 cables and payload (world frame)
/scene          visualization_msgs/MarkerArray   transient local; at the start and then at the
                                                 first marker sample at or after each multiple of
                                                 1 / ``record.scene_hz``: path, obstacles (world
                                                 frame) and each vehicle's body (frame-locked to
                                                 its base_link), so a viewer that seeks or joins
                                                 late has them within 1 / scene_hz
==============  ===============================  ================================================

Frames: ``nsb_transport.bag.transforms``. ``ViewerStreams.sample`` takes what a period needs
(copies), ``messages`` builds the bytes, so a recorder can sample as the run goes and build its
messages later in blocks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from rosbags.typesys.store import Typestore

from nsb_transport.bag import markers as mk
from nsb_transport.bag.transforms import FleetTransforms, rotate_inverse
from nsb_transport.bag.types import MARKER_ARRAY, TF_MESSAGE, FixedLayout, default_typestore

if TYPE_CHECKING:  # the engine and scenario import numba; the bag layer alone does not
    from nsb_transport.engine import LoopEngine, Period
    from nsb_transport.scenario import Scenario

TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
MARKERS_TOPIC = "/markers"
SCENE_TOPIC = "/scene"
# Topic -> (type, transient local): the latched ones keep their last message for late joiners.
TOPICS = {
    TF_TOPIC: (TF_MESSAGE, False),
    TF_STATIC_TOPIC: (TF_MESSAGE, True),
    MARKERS_TOPIC: (MARKER_ARRAY, False),
    SCENE_TOPIC: (MARKER_ARRAY, True),
}
PATH_MARKER_POINTS = 600  # samples of the desired path drawn in /scene
_NS_PER_S = 1_000_000_000


class ViewerMessage(NamedTuple):
    """One serialised message: topic, type name, stamp and bag time [ns], CDR bytes."""

    topic: str
    typename: str
    time_ns: int
    data: bytes


class ViewerSample(NamedTuple):
    """What one period start gives the viewer streams: the time [s], which streams are due, and
    the fleet's positions (n, 3) [m], attitudes (n, 4) (w, x, y, z), headings (n,) [rad], the
    payload position (3,) [m] or None, and the cable polylines (n, m, 3) [m] or None."""

    time_s: float
    transforms: bool
    markers: bool
    scene: bool
    position: np.ndarray
    attitude: np.ndarray
    yaw: np.ndarray
    payload: np.ndarray | None
    chains: np.ndarray | None


def vehicle_bodies(scenario: Scenario) -> list[tuple[str, object]]:
    """(kind, parameter set) of each vehicle of ``scenario`` (``vehicles.type``), for its body
    marker."""
    return [(vehicle.kind, vehicle.params) for vehicle in scenario.vehicles]


class ViewerStreams:
    """/tf, /tf_static, /markers and /scene of one run (module docstring) on ``engine``'s
    testbed (a ``LoopEngine``), from ``scenario`` (path, obstacles, payload size, vehicle kinds,
    ``record.scene_hz``)."""

    def __init__(self, scenario: Scenario, engine: LoopEngine, store: Typestore | None = None) -> None:
        self.store = store or default_typestore()
        self.engine = engine
        tb = engine.testbed
        self.n = tb.n_vehicles
        self.has_cables = tb.cables is not None
        quat = tb.attitude_enu()
        joints = rotate_inverse(quat, tb.joint_position_enu() - tb.position_enu())
        self.transforms = FleetTransforms(self.n, joints, tb.payload_position_enu() is not None, self.store)
        path = scenario.path
        self._path_points = path.position(np.linspace(0.0, path.length_m, PATH_MARKER_POINTS))
        self._boxes = scenario.world.boxes
        self._cylinders = scenario.world.cylinders
        self._payload_edge_m = scenario.cables.payload.edge_m
        self._bodies = vehicle_bodies(scenario)
        if len(self._bodies) != self.n:
            raise ValueError(f"{len(self._bodies)} vehicle bodies for {self.n} vehicles")
        from nsb_transport.engine import Schedule  # the engine's time rule, as for markers_hz

        self._scene_due = Schedule(1.0 / scenario.record.scene_hz, tb.time_s)
        self._cable_layouts = mk.CableMarkerLayouts(self.store)
        self._scene_layout: FixedLayout | None = None

    def sample(self, period: Period) -> ViewerSample | None:
        """What the engine's ``Period`` (at the testbed's present state) gives the viewer, None if
        nothing is due; ask once per observed period start, in order."""
        t = period.time_s
        transforms = period.viewer_sample or period.scans is not None
        markers = period.marker_sample and self.has_cables
        scene = period.marker_sample and self._scene_due.due(t)
        if not (transforms or markers or scene):
            return None
        tb = self.engine.testbed
        return ViewerSample(
            t,
            transforms,
            markers,
            scene,
            tb.position_enu(),
            tb.attitude_enu(),
            tb.yaw_enu(),
            tb.payload_position_enu(),
            self.engine.cable_chains() if markers else None,
        )

    def messages(self, sample: ViewerSample) -> list[ViewerMessage]:
        """The serialised messages of ``sample``, in the order of the module docstring's table."""
        ns = round(sample.time_s * _NS_PER_S)
        out = []
        if sample.transforms:
            data = self.transforms.dynamic_bytes(
                ns, sample.position, sample.attitude, sample.yaw, sample.payload
            )
            out.append(ViewerMessage(TF_TOPIC, TF_MESSAGE, ns, data))
        if sample.scene:
            out.append(ViewerMessage(TF_STATIC_TOPIC, TF_MESSAGE, ns, self.transforms.static_bytes(ns)))
        if sample.markers:
            assert sample.chains is not None and sample.payload is not None  # a marker sample has cables
            markers = self._cable_layouts.pack(ns, sample.chains, sample.payload, self._payload_edge_m)
            out.append(ViewerMessage(MARKERS_TOPIC, MARKER_ARRAY, ns, bytes(markers)))
        if sample.scene:
            out.append(ViewerMessage(SCENE_TOPIC, MARKER_ARRAY, ns, self.scene_bytes(ns)))
        return out

    def scene_bytes(self, time_ns: int) -> bytes:
        """/scene stamped ``time_ns`` [ns], serialised: path, obstacles, vehicle bodies (built
        once; each message packs only the stamps)."""
        if self._scene_layout is None:
            store = self.store
            markers: list = [mk.path_marker(self._path_points, store)]
            markers += mk.box_markers(self._boxes, store)
            markers += mk.cylinder_markers(self._cylinders, store)
            for i, (kind, params) in enumerate(self._bodies, start=1):
                markers += mk.body_markers(i, kind, params, (0, 0), store)
            paths = [
                f"markers[{k}].header.stamp.{part}"
                for k in range(len(markers))
                for part in ("sec", "nanosec")
            ]
            self._scene_layout = FixedLayout(store, MARKER_ARRAY, mk.marker_array(markers, store), paths)
        stamp = divmod(int(time_ns), _NS_PER_S)
        return bytes(self._scene_layout.pack(stamp * (len(self._scene_layout.paths) // 2)))
