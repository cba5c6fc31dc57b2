"""Recording a run as a rosbag2 MCAP bag (rosbag2 version 9, as Jazzy writes it) with rosbags.

``RunBagWriter`` offers one typed method per topic of the run, taking plain numbers and arrays
and the sim time ``t_s`` [s], which becomes both the header stamp and the bag (log) time.
Topics, with vehicles numbered from 1:

==============================  ====================================  =========================
topic                           type                                  method
==============================  ====================================  =========================
/uav{i}/state                   nav_msgs/Odometry                     write_vehicle_state
/uav{i}/state_compact           nsb_transport_msgs/HelicopterState    write_helicopter_state
/uav{i}/cable_force             geometry_msgs/WrenchStamped           write_cable_force
/uav{i}/cable_force_reading     nsb_transport_msgs/CableForce         write_cable_force
/uav{i}/cmd_vel                 geometry_msgs/TwistStamped            write_cmd_vel
/uav{i}/servo_cmd               nsb_transport_msgs/ServoCommand       write_servo_cmd
/uav{i}/lidar/points            sensor_msgs/PointCloud2               write_scan
/payload/state                  nav_msgs/Odometry                     write_payload_state
/controller/status              nsb_transport_msgs/ControllerStatus   write_status
/markers                        visualization_msgs/MarkerArray        write_markers
/clock                          rosgraph_msgs/Clock                   write_clock
==============================  ====================================  =========================

A connection is added on the first message of its topic, so topics never written are absent.
The fixed-size messages are not built as objects: their bytes come from a per-topic template
with the changing fields packed in (``FixedLayout``), about ten times cheaper than rosbags'
build-and-serialise. The bag is closed properly (chunk indexes, summary, metadata.yaml) also
when the ``with`` block exits on an exception or Ctrl-C; metadata ``custom_data`` then says
``nsb_transport.complete: 'false'``.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import TracebackType

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys.store import Typestore

from nsb_transport.bag import markers as mk
from nsb_transport.bag.types import (
    CABLE_FORCE,
    CLOCK,
    CONTROLLER_STATUS,
    HELICOPTER_STATE,
    MARKER_ARRAY,
    ODOMETRY,
    POINT_CLOUD2,
    SERVO_COMMAND,
    TWIST_STAMPED,
    WRENCH_STAMPED,
    BagError,
    FixedLayout,
    default_message,
    default_typestore,
    fixed_paths,
)

BAG_VERSION = 9
WORLD_FRAME = "world"
PAYLOAD_FRAME = "payload"
COMPRESSIONS = ("none", "zstd")
MODE_THROTTLE, MODE_ROTOR_SPEED = 0, 1  # ServoCommand.mode values
SCAN_FIELDS = ("x", "y", "z", "range", "azimuth", "elevation")  # PointCloud2 float32 fields
COMPLETE_KEY = "nsb_transport.complete"
VEHICLES_KEY = "nsb_transport.n_vehicles"
_NS_PER_S = 1_000_000_000
_MARKER_LAYOUTS_KEPT = 8
_CHECKED_WRITES = 1  # messages per topic written through rosbags' fully checked Writer.write


class BagExistsError(BagError, FileExistsError):
    """The bag directory to write exists already."""


def vehicle_frame(i: int) -> str:
    """Body frame id of vehicle ``i`` (from 1): ``uav{i}/base_link``."""
    return f"uav{i}/base_link"


def lidar_frame(i: int) -> str:
    """LiDAR frame id of vehicle ``i`` (from 1): ``uav{i}/lidar``."""
    return f"uav{i}/lidar"


def stamp_ns(t_s: float) -> int:
    """Sim time [s] -> integer nanoseconds; ValueError unless finite and >= 0."""
    if not t_s >= 0.0 or t_s == math.inf:
        raise ValueError(f"sim time t_s must be finite and >= 0 [s], got {t_s}")
    return round(t_s * _NS_PER_S)


class _Channel:
    """One topic: its type, its fixed layout (None for variable-size messages) and its rosbags
    connection once the first message has been written."""

    __slots__ = ("connection", "layout", "topic", "typename", "written")

    def __init__(self, topic: str, typename: str, layout: FixedLayout | None = None) -> None:
        self.topic = topic
        self.typename = typename
        self.layout = layout
        self.connection = None
        self.written = 0


def _rotate_inverse(q_wxyz: list[float], v: list[float]) -> tuple[float, float, float]:
    """R(q)^T v: a world vector in the body frame of the scalar-first unit quaternion q."""
    w, x, y, z = q_wxyz
    x, y, z = -x, -y, -z  # conjugate
    vx, vy, vz = v
    # v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    return (
        vx + 2.0 * (w * cx + y * cz - z * cy),
        vy + 2.0 * (w * cy + z * cx - x * cz),
        vz + 2.0 * (w * cz + x * cy - y * cx),
    )


def _floats(values: object, count: int, name: str) -> list[float]:
    out = np.asarray(values, dtype=float).ravel().tolist()
    if len(out) != count:
        raise ValueError(f"{name} must hold {count} numbers, got {len(out)}")
    return out


class RunBagWriter:
    """Writes one run of ``n_vehicles`` helicopters to the rosbag2 MCAP bag ``bag_dir``.

    ``bag_dir`` must not exist (BagExistsError). ``compression`` is ``'zstd'`` (MCAP chunk
    compression, default: smaller and as fast) or ``'none'``. Use as a context manager, or call
    ``open()`` and ``close()``.
    """

    def __init__(
        self,
        bag_dir: Path | str,
        n_vehicles: int,
        *,
        compression: str = "zstd",
        typestore: Typestore | None = None,
    ) -> None:
        if int(n_vehicles) != n_vehicles or n_vehicles < 1:
            raise ValueError(f"n_vehicles must be an integer >= 1, got {n_vehicles!r}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        self.bag_dir = Path(bag_dir)
        self.n_vehicles = int(n_vehicles)
        self.compression = compression
        self.store = typestore or default_typestore()
        self._bag: Writer | None = None
        self._topics: dict[str, _Channel] = {}
        self._marker_layouts: dict[tuple, FixedLayout] = {}

        vehicles = range(1, self.n_vehicles + 1)
        self._state = [self._fixed(f"/uav{i}/state", ODOMETRY, vehicle_frame(i)) for i in vehicles]
        self._compact = [self._fixed(f"/uav{i}/state_compact", HELICOPTER_STATE) for i in vehicles]
        self._wrench = [self._fixed(f"/uav{i}/cable_force", WRENCH_STAMPED) for i in vehicles]
        self._reading = [self._fixed(f"/uav{i}/cable_force_reading", CABLE_FORCE) for i in vehicles]
        self._cmd_vel = [self._fixed(f"/uav{i}/cmd_vel", TWIST_STAMPED) for i in vehicles]
        self._servo = [
            self._fixed(f"/uav{i}/servo_cmd", SERVO_COMMAND, frame=vehicle_frame(i)) for i in vehicles
        ]
        self._scan = [self._variable(f"/uav{i}/lidar/points", POINT_CLOUD2) for i in vehicles]
        self._payload = self._fixed("/payload/state", ODOMETRY, PAYLOAD_FRAME)
        self._status = self._variable("/controller/status", CONTROLLER_STATUS)
        self._markers = self._variable("/markers", MARKER_ARRAY)
        self._clock = self._fixed("/clock", CLOCK)
        self._point_fields = self._scan_point_fields()

    # -- set-up ---------------------------------------------------------------------------------

    def _fixed(
        self, topic: str, typename: str, child_frame: str | None = None, frame: str = WORLD_FRAME
    ) -> _Channel:
        template = default_message(self.store, typename)
        if typename != CLOCK:
            template.header.frame_id = frame
        if child_frame is not None:
            template.child_frame_id = child_frame
        channel = _Channel(
            topic, typename, FixedLayout(self.store, typename, template, fixed_paths(typename))
        )
        self._topics[topic] = channel
        return channel

    def _variable(self, topic: str, typename: str) -> _Channel:
        channel = _Channel(topic, typename)
        self._topics[topic] = channel
        return channel

    def _scan_point_fields(self) -> list:
        point_field = self.store.types["sensor_msgs/msg/PointField"]
        return [point_field(name, 4 * k, point_field.FLOAT32, 1) for k, name in enumerate(SCAN_FIELDS)]

    def open(self) -> RunBagWriter:
        """Create ``bag_dir`` and start the MCAP file."""
        if self._bag is not None:
            raise BagError(f"bag {self.bag_dir} is already open")
        try:
            bag = Writer(self.bag_dir, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        except WriterError as exc:
            raise BagExistsError(f"cannot write bag {self.bag_dir}: {exc}") from exc
        if self.compression == "zstd":
            bag.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        bag.set_custom_data(VEHICLES_KEY, str(self.n_vehicles))
        try:
            bag.open()
        except WriterError as exc:
            raise BagExistsError(f"cannot write bag {self.bag_dir}: {exc}") from exc
        self._bag = bag
        return self

    def set_custom_data(self, key: str, value: str) -> None:
        """Store a string ``value`` under ``key`` in metadata.yaml's custom_data."""
        self._open_bag().set_custom_data(key, str(value))

    def close(self, *, complete: bool = True) -> None:
        """Finish the bag: chunk indexes, summary and metadata.yaml (``complete`` recorded in
        custom_data). If finishing fails, the MCAP file is left aborted and the error raised."""
        bag = self._open_bag()
        self._bag = None
        bag.set_custom_data(COMPLETE_KEY, "true" if complete else "false")
        try:
            bag.close()
        except BaseException:
            bag.abort()
            raise

    def __enter__(self) -> RunBagWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._bag is not None:
            self.close(complete=exc_type is None)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far per topic (topics with at least one)."""
        bag = self._open_bag()
        return {
            c.topic: bag.counts[c.connection.id] for c in self._topics.values() if c.connection is not None
        }

    def _open_bag(self) -> Writer:
        if self._bag is None:
            raise BagError(f"bag {self.bag_dir} is not open")
        return self._bag

    def _emit(self, channel: _Channel, time_ns: int, data: bytes | bytearray | memoryview) -> None:
        bag = self._bag
        if bag is None:
            raise BagError(f"bag {self.bag_dir} is not open")
        if channel.connection is None:
            channel.connection = bag.add_connection(channel.topic, channel.typename, typestore=self.store)
        if channel.written < _CHECKED_WRITES:
            bag.write(channel.connection, time_ns, data)
        else:
            # The connection is known to be registered: skip rosbags' per-message linear
            # `connection in self.connections` check (dataclass equality against every
            # connection, ~30 here), the largest cost of a write. Same storage call and count
            # as Writer.write of the pinned rosbags 0.11.9 (no per-message compression used).
            bag.storage.write(channel.connection, time_ns, data)
            bag.counts[channel.connection.id] += 1
        channel.written += 1

    def _vehicle(self, channels: list[_Channel], i: int) -> _Channel:
        if not 1 <= i <= self.n_vehicles:
            raise ValueError(f"vehicle index i must be in 1..{self.n_vehicles}, got {i}")
        return channels[i - 1]

    # -- fixed-size topics --------------------------------------------------------------------

    def write_clock(self, t_s: float) -> None:
        """/clock: the sim time t_s [s]."""
        ns = stamp_ns(t_s)
        self._emit(self._clock, ns, self._clock.layout.pack(divmod(ns, _NS_PER_S)))

    def write_vehicle_state(
        self,
        t_s: float,
        i: int,
        pos_enu: np.ndarray,
        quat_wxyz_enu_flu: np.ndarray,
        vel_enu: np.ndarray,
        rates_flu: np.ndarray,
    ) -> None:
        """/uav{i}/state (Odometry, frame world, child uav{i}/base_link): position [m, ENU],
        attitude (scalar-first quaternion, body FLU -> ENU), velocity [m/s, ENU] and body rates
        [rad/s, FLU]. As nav_msgs/Odometry requires, the twist is stored in the child (body)
        frame: linear = R(q)^T vel_enu."""
        channel = self._vehicle(self._state, i)
        ns = stamp_ns(t_s)
        q = _floats(quat_wxyz_enu_flu, 4, "quat_wxyz_enu_flu")
        values = [
            *divmod(ns, _NS_PER_S),
            *_floats(pos_enu, 3, "pos_enu"),
            q[1],
            q[2],
            q[3],
            q[0],
            *_rotate_inverse(q, _floats(vel_enu, 3, "vel_enu")),
            *_floats(rates_flu, 3, "rates_flu"),
        ]
        self._emit(channel, ns, channel.layout.pack(values))

    def write_helicopter_state(
        self,
        t_s: float,
        i: int,
        pos_enu: np.ndarray,
        vel_enu: np.ndarray,
        quat_wxyz_enu_flu: np.ndarray,
        rates_flu: np.ndarray,
        rotor_speed_rad_s: float,
        flap_a1_rad: float,
        flap_b1_rad: float,
        euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """/uav{i}/state_compact (HelicopterState): position [m, ENU], velocity [m/s, ENU],
        attitude (scalar-first, FLU -> ENU), body rates [rad/s, FLU], rotor speed [rad/s], the
        flapping angles a1, b1 [rad] and the (roll, pitch, yaw) of ``VehicleState`` [rad]."""
        channel = self._vehicle(self._compact, i)
        ns = stamp_ns(t_s)
        q = _floats(quat_wxyz_enu_flu, 4, "quat_wxyz_enu_flu")
        values = [
            *divmod(ns, _NS_PER_S),
            *_floats(pos_enu, 3, "pos_enu"),
            *_floats(vel_enu, 3, "vel_enu"),
            q[1],
            q[2],
            q[3],
            q[0],
            *_floats(rates_flu, 3, "rates_flu"),
            rotor_speed_rad_s,
            flap_a1_rad,
            flap_b1_rad,
            *_floats(euler_rad, 3, "euler_rad"),
        ]
        self._emit(channel, ns, channel.layout.pack(values))

    def write_payload_state(self, t_s: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """/payload/state (Odometry, frame world, child payload): payload position [m, ENU] and
        velocity [m/s, ENU]; the point-mass payload keeps the identity attitude, so its child
        frame is parallel to world and the twist is the world velocity."""
        ns = stamp_ns(t_s)
        values = [
            *divmod(ns, _NS_PER_S),
            *_floats(pos, 3, "pos"),
            0.0,
            0.0,
            0.0,
            1.0,
            *_floats(vel, 3, "vel"),
            0.0,
            0.0,
            0.0,
        ]
        self._emit(self._payload, ns, self._payload.layout.pack(values))

    def write_cable_force(
        self,
        t_s: float,
        i: int,
        force_enu: np.ndarray,
        norm: float,
        filtered: float,
        *,
        wrench: bool = True,
    ) -> None:
        """/uav{i}/cable_force_reading (CableForce): the force of cable i on its vehicle
        [N, ENU], its norm f_i [N] and the filtered norm [N]; with ``wrench`` also
        /uav{i}/cable_force (WrenchStamped, frame world, zero torque) for viewers."""
        reading = self._vehicle(self._reading, i)
        ns = stamp_ns(t_s)
        stamp = divmod(ns, _NS_PER_S)
        force = _floats(force_enu, 3, "force_enu")
        self._emit(reading, ns, reading.layout.pack([*stamp, *force, norm, filtered]))
        if wrench:
            channel = self._wrench[i - 1]
            self._emit(channel, ns, channel.layout.pack([*stamp, *force, 0.0, 0.0, 0.0]))

    def write_cmd_vel(self, t_s: float, i: int, vc4: np.ndarray) -> None:
        """/uav{i}/cmd_vel (TwistStamped, frame world): v_c = [vx, vy, vz [m/s, ENU], yaw rate
        [rad/s]] as linear x, y, z and angular z."""
        channel = self._vehicle(self._cmd_vel, i)
        ns = stamp_ns(t_s)
        vx, vy, vz, yaw_rate = _floats(vc4, 4, "vc4")
        values = (*divmod(ns, _NS_PER_S), vx, vy, vz, 0.0, 0.0, yaw_rate)
        self._emit(channel, ns, channel.layout.pack(values))

    def write_servo_cmd(self, t_s: float, i: int, cmd5: np.ndarray, mode: int) -> None:
        """/uav{i}/servo_cmd (ServoCommand): [collective, lon cyclic, lat cyclic, tail pitch
        [rad], throttle [-] or rotor-speed reference [rad/s]]; ``mode`` is MODE_THROTTLE (0) or
        MODE_ROTOR_SPEED (1) and says which."""
        channel = self._vehicle(self._servo, i)
        if mode not in (MODE_THROTTLE, MODE_ROTOR_SPEED):
            raise ValueError(f"servo mode must be MODE_THROTTLE (0) or MODE_ROTOR_SPEED (1), got {mode!r}")
        ns = stamp_ns(t_s)
        values = (*divmod(ns, _NS_PER_S), *_floats(cmd5, 5, "cmd5"), int(mode))
        self._emit(channel, ns, channel.layout.pack(values))

    # -- variable-size topics -----------------------------------------------------------------

    def _header(self, ns: int, frame: str) -> object:
        types = self.store.types
        sec, nanosec = divmod(ns, _NS_PER_S)
        return types["std_msgs/msg/Header"](types["builtin_interfaces/msg/Time"](sec, nanosec), frame)

    def _serialize(self, message: object, typename: str) -> memoryview:
        return self.store.serialize_cdr(message, typename, little_endian=True)

    def write_scan(
        self,
        t_s: float,
        i: int,
        points_sensor: np.ndarray,
        range_m: np.ndarray,
        azimuth_rad: np.ndarray,
        elevation_rad: np.ndarray,
    ) -> None:
        """/uav{i}/lidar/points (PointCloud2, frame uav{i}/lidar): k hits with x, y, z [m] in the
        sensor frame and range [m], azimuth, elevation [rad], all float32, 24 bytes a point."""
        channel = self._vehicle(self._scan, i)
        ns = stamp_ns(t_s)
        points = np.asarray(points_sensor, dtype=np.float32)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points_sensor must have shape (k, 3) [m], got {points.shape}")
        count = points.shape[0]
        table = np.empty((count, len(SCAN_FIELDS)), dtype="<f4")
        table[:, :3] = points
        for column, (name, values) in enumerate(
            (("range_m", range_m), ("azimuth_rad", azimuth_rad), ("elevation_rad", elevation_rad)), start=3
        ):
            array = np.asarray(values, dtype=np.float32).ravel()
            if array.shape != (count,):
                raise ValueError(f"{name} must have shape ({count},) like points_sensor, got {array.shape}")
            table[:, column] = array
        step = 4 * len(SCAN_FIELDS)
        cloud = self.store.types[POINT_CLOUD2](
            header=self._header(ns, lidar_frame(i)),
            height=1,
            width=count,
            fields=self._point_fields,
            is_bigendian=False,
            point_step=step,
            row_step=step * count,
            data=table.view(np.uint8).ravel(),
            is_dense=True,
        )
        self._emit(channel, ns, self._serialize(cloud, POINT_CLOUD2))

    def _marker_layout(
        self,
        cables: np.ndarray,
        payload_edge: float,
        path_points: np.ndarray | None,
        boxes: np.ndarray | None,
        cylinders: np.ndarray | None,
    ) -> FixedLayout:
        """Layout of a MarkerArray with this many cables and points, this payload size and these
        static parts; the stamps, cable points and payload position are its packed fields."""
        statics = [
            None if a is None else np.ascontiguousarray(a, dtype=float)
            for a in (path_points, boxes, cylinders)
        ]
        key = (
            cables.shape,
            float(payload_edge),
            *(None if a is None else (a.shape, a.tobytes()) for a in statics),
        )
        layout = self._marker_layouts.get(key)
        if layout is not None:
            return layout
        path, box_rows, cylinder_rows = statics
        markers = [
            *mk.cable_markers(cables, (0, 0), store=self.store),
            mk.payload_marker(np.zeros(3), payload_edge, (0, 0), store=self.store),
            *([] if path is None else [mk.path_marker(path, store=self.store)]),
            *([] if box_rows is None else mk.box_markers(box_rows, store=self.store)),
            *([] if cylinder_rows is None else mk.cylinder_markers(cylinder_rows, store=self.store)),
        ]
        paths = []
        for k, cable in enumerate(cables):
            paths += [f"markers[{k}].header.stamp.sec", f"markers[{k}].header.stamp.nanosec"]
            for j in range(len(cable)):
                paths += [f"markers[{k}].points[{j}].{axis}" for axis in "xyz"]
        payload = f"markers[{len(cables)}]"
        paths += [f"{payload}.header.stamp.sec", f"{payload}.header.stamp.nanosec"]
        paths += [f"{payload}.pose.position.{axis}" for axis in "xyz"]
        if len(self._marker_layouts) >= _MARKER_LAYOUTS_KEPT:  # static parts that keep changing
            self._marker_layouts.clear()
        layout = FixedLayout(self.store, MARKER_ARRAY, mk.marker_array(markers, store=self.store), paths)
        self._marker_layouts[key] = layout
        return layout

    def write_markers(
        self,
        t_s: float,
        cables: np.ndarray,
        payload_pos: np.ndarray,
        payload_edge: float,
        path_points: np.ndarray | None = None,
        boxes: np.ndarray | None = None,
        cylinders: np.ndarray | None = None,
    ) -> None:
        """/markers (MarkerArray, frame world): cables (n, m, 3) [m] as LINE_STRIPs (ns cables,
        id = vehicle), the payload as a CUBE of edge payload_edge [m] at payload_pos (3,) [m];
        optionally the path (k, 3) [m] as a LINE_STRIP and obstacles as CUBEs (boxes (b, 6)
        ``[min xyz, max xyz]``) and CYLINDERs (cylinders (c, 5) ``[cx, cy, r, z_min, z_max]``),
        stamped 0. Pass None to leave a static part out of this message (viewers keep showing
        it). The message bytes come from a layout built once per distinct static content, so
        repeating the same path and obstacles costs nothing extra."""
        ns = stamp_ns(t_s)
        sec, nanosec = divmod(ns, _NS_PER_S)
        cables = np.asarray(cables, dtype=float)
        if cables.ndim != 3 or cables.shape[2] != 3:
            raise ValueError(f"cables must have shape (n, m, 3) [m], got {cables.shape}")
        layout = self._marker_layout(cables, payload_edge, path_points, boxes, cylinders)
        values: list = []
        for cable in cables.reshape(len(cables), -1).tolist():
            values += (sec, nanosec, *cable)
        values += (sec, nanosec, *_floats(payload_pos, 3, "payload_pos"))
        self._emit(self._markers, ns, layout.pack(values))

    def write_status(
        self,
        t_s: float,
        path_error_m: float,
        formation_error_m: np.ndarray,
        s_m: float,
        nu_m_s: float,
        load_share: np.ndarray,
        load_share_target: np.ndarray,
        active_pairs: np.ndarray,
        min_distance_m: float,
        obstacle_active_vehicles: np.ndarray = (),
        min_obstacle_distance_m: float = math.inf,
    ) -> None:
        """/controller/status (ControllerStatus): payload path error [m], per-vehicle formation
        error (n,) [m], path arc length s [m] and speed nu [m/s], measured and desired load shares
        (n,) [-], active collision-avoidance pairs (p, 2) of vehicle numbers from 1, smallest
        inter-vehicle distance [m], vehicles (from 1) with an active obstacle task and the
        smallest obstacle range [m] (inf: none seen)."""
        ns = stamp_ns(t_s)
        n = self.n_vehicles
        per_vehicle = {}
        for name, values in (
            ("formation_error_m", formation_error_m),
            ("load_share", load_share),
            ("load_share_target", load_share_target),
        ):
            array = np.asarray(values, dtype=np.float64).ravel()
            if array.shape != (n,):
                raise ValueError(f"{name} must have one entry per vehicle ({n}), got {array.shape}")
            per_vehicle[name] = array
        pairs = np.asarray(active_pairs, dtype=np.int64).reshape(-1)
        if pairs.size % 2 or np.any((pairs < 1) | (pairs > n)):
            raise ValueError(f"active_pairs must be (p, 2) vehicle numbers in 1..{n}, got {active_pairs!r}")
        vehicles = np.asarray(obstacle_active_vehicles, dtype=np.int64).ravel()
        if np.any((vehicles < 1) | (vehicles > n)):
            raise ValueError(
                f"obstacle_active_vehicles must be vehicle numbers in 1..{n}, got {vehicles.tolist()}"
            )
        status = self.store.types[CONTROLLER_STATUS](
            header=self._header(ns, WORLD_FRAME),
            path_error_m=float(path_error_m),
            s_m=float(s_m),
            nu_m_s=float(nu_m_s),
            active_pairs=pairs.astype(np.uint32),
            min_distance_m=float(min_distance_m),
            obstacle_active_vehicles=vehicles.astype(np.uint32),
            min_obstacle_distance_m=float(min_obstacle_distance_m),
            **per_vehicle,
        )
        self._emit(self._status, ns, self._serialize(status, CONTROLLER_STATUS))

    # -- already serialised messages ------------------------------------------------------------

    def write_serialized(self, time_ns: int, topic: str, typename: str, data: bytes | memoryview) -> None:
        """Write a CDR message ``data`` of ``typename`` (e.g. ``'nav_msgs/msg/Odometry'``) on
        ``topic`` at bag time ``time_ns`` [ns], as a recorder receives it. A topic keeps one type."""
        channel = self._topics.get(topic)
        if channel is None:
            if typename not in self.store.fielddefs:
                raise BagError(f"topic {topic}: unknown message type {typename!r}")
            channel = self._variable(topic, typename)
        elif channel.typename != typename:
            raise BagError(f"topic {topic} has type {channel.typename}, not {typename}")
        self._emit(channel, int(time_ns), data)
