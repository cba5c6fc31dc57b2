"""The LiDAR scans as sensor_msgs/PointCloud2, one layout for the embedded bag and the node graph.

A point is 40 bytes, little-endian: ``x``, ``y``, ``z`` float32 [m] in the sensor frame
``uav{i}/lidar`` at offsets 0, 4, 8 (what Foxglove and RViz draw), 4 bytes of padding, then
``range`` [m], ``azimuth`` and ``elevation`` [rad] as float64 at 16, 24, 32: the very numbers
the LiDAR model gives the controller, so a controller in another process, or one fed from the
bag (``replay --check-controller``), computes what the embedded one does.
"""

from __future__ import annotations

import numpy as np
from rosbags.typesys.store import Typestore

from nsb_transport.bag.transforms import lidar_frame
from nsb_transport.bag.types import POINT_CLOUD2, STAMP_PATHS, FixedLayout, default_typestore

FLOAT32, FLOAT64 = 7, 8  # sensor_msgs/PointField datatypes
# (name, offset [bytes], PointField datatype) of each point field.
CLOUD_FIELDS = (
    ("x", 0, FLOAT32),
    ("y", 4, FLOAT32),
    ("z", 8, FLOAT32),
    ("range", 16, FLOAT64),
    ("azimuth", 24, FLOAT64),
    ("elevation", 32, FLOAT64),
)
CLOUD_POINT_STEP = 40
CLOUD_DTYPE = np.dtype(
    {
        "names": [name for name, _, _ in CLOUD_FIELDS],
        "formats": ["<f4" if kind == FLOAT32 else "<f8" for _, _, kind in CLOUD_FIELDS],
        "offsets": [offset for _, offset, _ in CLOUD_FIELDS],
        "itemsize": CLOUD_POINT_STEP,
    }
)
_NS_PER_S = 1_000_000_000


class ScanClouds:
    """Serialised clouds from a per-vehicle template (stamp, width and row_step packed, the point
    bytes spliced in; built at a vehicle's first cloud): ~10 us a cloud."""

    def __init__(self, store: Typestore | None = None) -> None:
        self.store = store or default_typestore()
        types = self.store.types
        self._fields = [types["sensor_msgs/msg/PointField"](n, o, d, 1) for n, o, d in CLOUD_FIELDS]
        self._layouts: dict[int, FixedLayout] = {}

    def _layout(self, i: int) -> FixedLayout:
        layout = self._layouts.get(i)
        if layout is None:
            types = self.store.types
            cloud = types[POINT_CLOUD2](
                header=types["std_msgs/msg/Header"](
                    types["builtin_interfaces/msg/Time"](0, 0), lidar_frame(i)
                ),
                height=1,
                width=0,
                fields=self._fields,
                is_bigendian=False,
                point_step=CLOUD_POINT_STEP,
                row_step=0,
                data=np.zeros(0, dtype=np.uint8),
                is_dense=True,
            )
            layout = FixedLayout(self.store, POINT_CLOUD2, cloud, (*STAMP_PATHS, "width", "row_step"))
            self._layouts[i] = layout
        return layout

    def pack(
        self,
        time_ns: int,
        i: int,
        points_sensor: np.ndarray,
        range_m: np.ndarray,
        azimuth_rad: np.ndarray,
        elevation_rad: np.ndarray,
    ) -> bytes:
        """Vehicle ``i``'s (from 1) cloud stamped ``time_ns`` [ns] of k hits: points (k, 3) [m] in
        the sensor frame, range (k,) [m], azimuth and elevation (k,) [rad]."""
        if int(i) != i or i < 1:
            raise ValueError(f"vehicle index i must be an integer >= 1, got {i!r}")
        points = np.asarray(points_sensor, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points_sensor must have shape (k, 3) [m], got {points.shape}")
        count = points.shape[0]
        table = np.zeros(count, dtype=CLOUD_DTYPE)
        for k, axis in enumerate("xyz"):
            table[axis] = points[:, k]
        for name, values in (("range", range_m), ("azimuth", azimuth_rad), ("elevation", elevation_rad)):
            array = np.asarray(values, dtype=float).ravel()
            if array.shape != (count,):
                raise ValueError(f"{name} must have shape ({count},) like points_sensor, got {array.shape}")
            table[name] = array
        data = table.tobytes()
        prefix = self._layout(int(i)).pack((*divmod(int(time_ns), _NS_PER_S), count, len(data)))
        # The template ends with the empty data's length word and is_dense: splice the data in.
        return b"".join((prefix[:-5], len(data).to_bytes(4, "little"), data, prefix[-1:]))
