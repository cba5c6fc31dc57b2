"""Recording a run as a rosbag2 MCAP bag (rosbag2 version 9, as Jazzy writes it) with rosbags.

``RunBagWriter`` offers one typed method per topic of the run, taking plain numbers and arrays
and the sim time ``t_s`` [s], which becomes both the header stamp and the bag (log) time.
Topics, with vehicles numbered from 1:

==============================  ====================================  =========================
topic                           type                                  method
==============================  ====================================  =========================
/uav{i}/state                   nav_msgs/Odometry                     write_vehicle_state
/uav{i}/state_compact           nsb_transport_msgs/VehicleState       write_compact_state
/uav{i}/cable_force             geometry_msgs/WrenchStamped           write_cable_force
/uav{i}/cable_force_reading     nsb_transport_msgs/CableForce         write_cable_force
/uav{i}/cmd_vel                 geometry_msgs/TwistStamped            write_cmd_vel
/uav{i}/servo_cmd               nsb_transport_msgs/ActuatorCommand    write_actuator_cmd
/uav{i}/lidar/points            sensor_msgs/PointCloud2               write_scan
/payload/state                  nav_msgs/Odometry                     write_payload_state
/controller/status              nsb_transport_msgs/ControllerStatus   write_status
/markers                        visualization_msgs/MarkerArray        write_viewer, _markers
/scene                          visualization_msgs/MarkerArray        write_viewer
/tf, /tf_static                 tf2_msgs/TFMessage                    write_viewer
/clock                          rosgraph_msgs/Clock                   write_clock
==============================  ====================================  =========================

The project's messages carry the run's id (``run_id``) and, the vehicle ones, the vehicle's kind
(``kinds``; an ActuatorCommand's ``command`` as long as its kind's ``command_size``).
A connection is added on the first message of its topic, so topics never written are absent.
metadata.yaml and the MCAP channels hold what ``ros2 bag record`` (Jazzy) writes for the same
messages: start, duration and counts over every message, the type hashes, and per topic the
QoS its publishers offer as a recorder sees them (``GRAPH_OFFERED_QOS`` for the run's topics,
``LATCHED_OFFERED_QOS`` for /tf_static and /scene,
the QoS of every topic of the node graph; ``declare_topic`` for others); the MCAP channels also
carry ``topic_type_hash`` as rosbag2's MCAP plugin writes it.
The fixed-size messages are not built as objects: their bytes come from a per-topic template
with the changing fields packed in (``FixedLayout``), about ten times cheaper than rosbags'
build-and-serialise. The bag is closed properly (chunk indexes, summary, metadata.yaml) also
when the ``with`` block exits on an exception or Ctrl-C; metadata ``custom_data`` then says
``nsb_transport.complete: 'false'``. Every chunk carries the CRC-32 of its uncompressed records
(MCAP's ``uncompressed_crc``; rosbags writes 0, "not computed"), which readers check. ``flush``
puts what was written so far on disk as whole chunks: after a ``kill -9`` of the writer
``nsb_transport.bag.check.recover_bag`` rebuilds the bag from them.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence
from io import BytesIO
from pathlib import Path
from types import TracebackType
from typing import Any, Final, Protocol, TypeVar, cast

import numpy as np
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.typesys.store import Typestore

from nsb_transport.bag import markers as mk
from nsb_transport.bag import scene
from nsb_transport.bag.clouds import ScanClouds
from nsb_transport.bag.mcap_append import MessageAppender, set_zstd_level
from nsb_transport.bag.scene import ViewerMessage
from nsb_transport.bag.transforms import PAYLOAD_FRAME, WORLD_FRAME, vehicle_frame
from nsb_transport.bag.types import (
    ACTUATOR_COMMAND,
    CABLE_FORCE,
    CLOCK,
    CONTROLLER_STATUS,
    ODOMETRY,
    OWN_TYPES,
    POINT_CLOUD2,
    STAMP_PATHS,
    TWIST_STAMPED,
    VEHICLE_STATE,
    WRENCH_STAMPED,
    BagError,
    FixedLayout,
    default_message,
    default_typestore,
    fixed_paths,
)

BAG_VERSION: Final = 9
COMPRESSIONS = ("none", "zstd")
ZSTD_LEVEL = 1  # chunk compression level: as small as rosbags' default 3 within 1 %, 2.4x faster
COMPLETE_KEY = "nsb_transport.complete"
VEHICLES_KEY = "nsb_transport.n_vehicles"
KINDS_KEY = "nsb_transport.vehicle_kinds"  # comma-separated, vehicle 1 first
RUN_ID_KEY = "nsb_transport.run_id"
DEFAULT_KIND = "xcell60"  # the vehicles' kind when a writer is not told (``kinds``)
_NS_PER_S = 1_000_000_000
_STATUS_LAYOUTS_KEPT = 64  # (active pair, obstacle vehicle) counts seen: few in a run
# ControllerStatus fields after the header, in message order.
STATUS_FIELDS = (
    "path_error_m",
    "formation_error_m",
    "s_m",
    "nu_m_s",
    "load_share",
    "load_share_target",
    "active_pairs",
    "min_distance_m",
    "obstacle_active_vehicles",
    "min_obstacle_distance_m",
)
# Chunk record: opcode (1), length (8), start and end time (8 + 8), uncompressed size (8), CRC.
CHUNK_CRC_OFFSET = 33
_U32, _U64 = struct.Struct("<I"), struct.Struct("<Q")
_CHECKED_WRITES = 1  # messages per topic written through rosbags' fully checked Writer.write
# rmw's infinite duration (RMW_DURATION_INFINITE), as rosbag2 writes an unset deadline etc.
QOS_INFINITE = QosTime(9_223_372_036, 854_775_807)
# What a recorder is offered by a publisher of nsb_ros.lockstep.graph_qos() (reliable, volatile,
# keep-last 1000): the graph reports no history or depth of remote endpoints (rmw_fastrtps).
GRAPH_OFFERED_QOS = (
    Qos(
        QosHistory.UNKNOWN,
        0,
        QosReliability.RELIABLE,
        QosDurability.VOLATILE,
        QOS_INFINITE,
        QOS_INFINITE,
        QosLiveliness.AUTOMATIC,
        QOS_INFINITE,
        False,
    ),
)
# What a recorder is offered on a latched topic of the graph (/tf_static, /scene: reliable,
# transient local, keep-last 1, as tf2's static broadcaster).
LATCHED_OFFERED_QOS = (
    Qos(
        QosHistory.UNKNOWN,
        0,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL,
        QOS_INFINITE,
        QOS_INFINITE,
        QosLiveliness.AUTOMATIC,
        QOS_INFINITE,
        False,
    ),
)


class SinkChannel(Protocol):
    """What a sink reads of a channel: its topic and type name."""

    @property
    def topic(self) -> str: ...

    @property
    def typename(self) -> str: ...


class MessageSink(Protocol):
    """A second consumer of the writer's stream. ``advertise``: a topic the writer may write
    (each channel has ``topic`` and ``typename``), before its first message; ``write_many``: one
    call per batch of messages, their channels, log times [ns] and CDR bytes (valid during the
    call)."""

    def advertise(self, channel: SinkChannel) -> None: ...

    def write_many(
        self, channels: Sequence[SinkChannel], times_ns: Sequence[int], datas: Sequence
    ) -> None: ...


class BagExistsError(BagError, FileExistsError):
    """The bag directory to write exists already."""


def stamp_ns(t_s: float) -> int:
    """Sim time [s] -> integer nanoseconds; ValueError unless finite and >= 0."""
    if not t_s >= 0.0 or t_s == math.inf:
        raise ValueError(f"sim time t_s must be finite and >= 0 [s], got {t_s}")
    return round(t_s * _NS_PER_S)


class _Channel:
    """One topic: its type, its fixed layout (None for variable-size messages) and its rosbags
    connection once the first message has been written."""

    __slots__ = ("connection", "layout", "offered_qos", "topic", "typename", "written")

    def __init__(self, topic: str, typename: str, layout: FixedLayout | None = None) -> None:
        self.topic = topic
        self.typename = typename
        self.layout = layout
        self.offered_qos: tuple[Qos, ...] = GRAPH_OFFERED_QOS
        self.connection: Connection | None = None
        self.written = 0


class _FixedChannel(_Channel):
    """A topic of fixed-size messages, packed by its layout."""

    __slots__ = ()
    layout: FixedLayout


ChannelT = TypeVar("ChannelT", bound=_Channel)


class _Rosbag2McapWriter(McapWriter):
    """rosbags' MCAP storage whose channels also hold ``topic_type_hash``, as rosbag2's MCAP
    plugin writes them (rosbags writes only ``offered_qos_profiles``). ``add_connection`` is
    rosbags 0.11.9's (``SUPPORTED_ROSBAGS``, pinned) with that key added."""

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        for key, value in (
            ("offered_qos_profiles", offered_qos_profiles),
            ("topic_type_hash", connection.digest),
        ):
            write_string(metadata, key)
            write_string(metadata, value)
        ext = connection.ext
        assert isinstance(ext, ConnectionExtRosbag2)  # what a rosbag2 Writer.add_connection makes
        channel = Channel(
            connection.id, connection.msgtype, connection.topic, ext.serialization_format, metadata.getvalue()
        )
        self.channels.append(channel)
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, channel, self.schemas)

    def close_chunk(self) -> None:
        """rosbags' chunk, then its CRC written into the record's crc field."""
        with self.chunk.bio.getbuffer() as records:
            crc = zlib.crc32(records)
        super().close_chunk()
        # The chunk index just made holds the chunk record's file offset after the two times.
        chunk_offset = _U64.unpack_from(self.chunks[-1].getbuffer(), 16)[0]
        end = self.bio.tell()
        self.bio.seek(chunk_offset + CHUNK_CRC_OFFSET)
        self.bio.write(_U32.pack(crc))
        self.bio.seek(end)

    def flush(self) -> None:
        """Close the open chunk if it holds messages and hand the file's buffers to the kernel."""
        if self.chunk.msgs:
            self.close_chunk()
        self.bio.flush()


class _Rosbag2Writer(Writer):
    """rosbags' Writer with the storage above and ``append_many``: the short append path with
    the Writer's own bookkeeping (counts, first and last message time for metadata.yaml)."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _Rosbag2McapWriter}

    def open(self) -> None:
        super().open()
        self.appender = MessageAppender(self.storage)

    def append_many(
        self, connections: Sequence[Connection], times_ns: Sequence[int], datas: Sequence
    ) -> None:
        """``write`` of each (connection, time [ns], data) in order, for registered connections
        (rosbags' per-message linear ``connection in self.connections`` check skipped: dataclass
        equality against every connection, ~30 here) and no per-message compression."""
        self.appender.write_many(connections, times_ns, datas)
        counts = self.counts
        for connection in connections:
            counts[connection.id] += 1
        self.min_timestamp = min(self.min_timestamp, *times_ns)
        self.max_timestamp = max(self.max_timestamp, *times_ns)


def message_template(
    store: Typestore,
    typename: str,
    frame_id: str = WORLD_FRAME,
    child_frame_id: str | None = None,
    *,
    run_id: str = "",
    kind: str | None = None,
    command_size: int = 0,
) -> object:
    """A message of ``typename`` with every number zero, as the graph and the bag send it: in
    ``frame_id`` (and ``child_frame_id``), the project's types with ``run_id``, the vehicle ones
    with ``kind``, an ActuatorCommand with ``command_size`` commands."""
    template: Any = default_message(store, typename)
    if typename != CLOCK:
        template.header.frame_id = frame_id
    if child_frame_id is not None:
        template.child_frame_id = child_frame_id
    if typename in OWN_TYPES:
        template.run_id = run_id
    if typename in (VEHICLE_STATE, ACTUATOR_COMMAND):
        template.kind = kind or DEFAULT_KIND
    if typename == ACTUATOR_COMMAND:
        template.command = np.zeros(command_size)
    return template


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


def _table(n: int, *columns: tuple[str, object, int]) -> list[list[float]]:
    """The inputs ``(name, values, width)`` side by side as n rows of floats: each ``values``
    holds n * width numbers ((n, width), or (width,) when n = 1); ValueError naming it if not."""
    parts = []
    for name, values, width in columns:
        array = np.asarray(values, dtype=float)
        if array.size != n * width:
            shape = f"({width},)" if n == 1 else f"({n}, {width})"
            raise ValueError(f"{name} must hold {shape} numbers, got shape {array.shape}")
        parts.append(array.reshape(n, width))
    return np.concatenate(parts, axis=1).tolist()


class RunBagWriter:
    """Writes one run of ``n_vehicles`` vehicles to the rosbag2 MCAP bag ``bag_dir``.

    ``bag_dir`` must not exist (BagExistsError). ``compression`` is ``'zstd'`` (MCAP chunk
    compression, default: smaller and as fast) or ``'none'``. ``kinds``: each vehicle's kind (a
    ``vehicles.registry`` name; default all ``DEFAULT_KIND``); ``run_id``: the run's id, in every
    project message (``nsb_ros.run_id``). Use as a context manager, or call ``open()`` and
    ``close()``.
    """

    def __init__(
        self,
        bag_dir: Path | str,
        n_vehicles: int,
        *,
        compression: str = "zstd",
        typestore: Typestore | None = None,
        kinds: Sequence[str] | None = None,
        run_id: str = "",
    ) -> None:
        from nsb_transport.vehicles.registry import vehicle_kind  # not at import: bag stays light

        if int(n_vehicles) != n_vehicles or n_vehicles < 1:
            raise ValueError(f"n_vehicles must be an integer >= 1, got {n_vehicles!r}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        self.bag_dir = Path(bag_dir)
        self.n_vehicles = int(n_vehicles)
        self.kinds = tuple(kinds) if kinds is not None else (DEFAULT_KIND,) * self.n_vehicles
        if len(self.kinds) != self.n_vehicles:
            raise ValueError(f"kinds must name one kind per vehicle ({self.n_vehicles}), got {self.kinds}")
        command_sizes = [vehicle_kind(k).command_size for k in self.kinds]
        self.run_id = str(run_id)
        self.compression = compression
        self.store = typestore or default_typestore()
        self._bag: _Rosbag2Writer | None = None
        self._topics: dict[str, _Channel] = {}
        self._status_layouts: dict[tuple[int, int], FixedLayout] = {}
        self._sinks: list[MessageSink] = []

        vehicles = range(1, self.n_vehicles + 1)
        self._state = [self._fixed(f"/uav{i}/state", ODOMETRY, vehicle_frame(i)) for i in vehicles]
        self._compact = [
            self._fixed(f"/uav{i}/state_compact", VEHICLE_STATE, kind=self.kinds[i - 1]) for i in vehicles
        ]
        self._wrench = [self._fixed(f"/uav{i}/cable_force", WRENCH_STAMPED) for i in vehicles]
        self._reading = [self._fixed(f"/uav{i}/cable_force_reading", CABLE_FORCE) for i in vehicles]
        self._cmd_vel = [self._fixed(f"/uav{i}/cmd_vel", TWIST_STAMPED) for i in vehicles]
        self._actuator = [
            self._fixed(
                f"/uav{i}/servo_cmd", ACTUATOR_COMMAND, frame=vehicle_frame(i), kind=self.kinds[i - 1],
                command_size=command_sizes[i - 1],
            )
            for i in vehicles
        ]  # fmt: skip
        self._scan = [self._variable(f"/uav{i}/lidar/points", POINT_CLOUD2) for i in vehicles]
        self._payload = self._fixed("/payload/state", ODOMETRY, PAYLOAD_FRAME)
        self._status = self._variable("/controller/status", CONTROLLER_STATUS)
        # The viewer's streams (scene.TOPICS), known from the start like every run topic.
        for topic, (typename, latched) in scene.TOPICS.items():
            channel = _Channel(topic, typename)
            if latched:
                channel.offered_qos = LATCHED_OFFERED_QOS
            self._add_topic(channel)
        self._markers = self._topics[scene.MARKERS_TOPIC]
        self._clock = self._fixed("/clock", CLOCK)
        self._clouds = ScanClouds(self.store)
        self._cable_markers = mk.CableMarkerLayouts(self.store)

    # -- set-up ---------------------------------------------------------------------------------

    def _fixed(
        self,
        topic: str,
        typename: str,
        child_frame: str | None = None,
        frame: str = WORLD_FRAME,
        kind: str | None = None,
        command_size: int = 0,
    ) -> _FixedChannel:
        template = message_template(
            self.store, typename, frame, child_frame, run_id=self.run_id, kind=kind, command_size=command_size
        )
        channel = _FixedChannel(
            topic, typename, FixedLayout(self.store, typename, template, fixed_paths(typename, command_size))
        )
        self._add_topic(channel)
        return channel

    def _variable(self, topic: str, typename: str) -> _Channel:
        channel = _Channel(topic, typename)
        self._add_topic(channel)
        return channel

    def _add_topic(self, channel: _Channel) -> None:
        self._topics[channel.topic] = channel
        for sink in self._sinks:
            sink.advertise(channel)

    def open(self) -> RunBagWriter:
        """Create ``bag_dir`` and start the MCAP file."""
        if self._bag is not None:
            raise BagError(f"bag {self.bag_dir} is already open")
        try:
            bag = _Rosbag2Writer(self.bag_dir, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        except WriterError as exc:
            raise BagExistsError(f"cannot write bag {self.bag_dir}: {exc}") from exc
        if self.compression == "zstd":
            bag.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        bag.set_custom_data(VEHICLES_KEY, str(self.n_vehicles))
        bag.set_custom_data(KINDS_KEY, ",".join(self.kinds))
        bag.set_custom_data(RUN_ID_KEY, self.run_id)
        try:
            bag.open()
        except WriterError as exc:
            raise BagExistsError(f"cannot write bag {self.bag_dir}: {exc}") from exc
        self._bag = bag
        set_zstd_level(bag.storage, ZSTD_LEVEL)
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

    def flush(self) -> None:
        """Put every message written so far on disk (closing the open chunk): what a ``kill -9``
        of this process leaves can be recovered (``nsb_transport.bag.check.recover_bag``)."""
        storage = self._open_bag().storage
        if isinstance(storage, _Rosbag2McapWriter):
            storage.flush()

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

    def _open_bag(self) -> _Rosbag2Writer:
        if self._bag is None:
            raise BagError(f"bag {self.bag_dir} is not open")
        return self._bag

    def add_sink(self, sink: MessageSink) -> None:
        """Hand every message written from now on also to ``sink`` (e.g. the live view,
        ``nsb_transport.live``): one place makes the records, the bag and the sinks take them.
        The sink is told every topic the writer has, and each new one, before its messages."""
        self._sinks.append(sink)
        for channel in self._topics.values():
            sink.advertise(channel)

    def _emit(self, channel: _Channel, time_ns: int, data: bytes | bytearray | memoryview) -> None:
        self._emit_many((channel,), (time_ns,), (data,))

    def _emit_many(self, channels: Sequence[_Channel], times_ns: Sequence[int], datas: Sequence) -> None:
        """Write one message per (channel, time [ns], data), in order, in one append once every
        channel has had its first, checked write."""
        bag = self._open_bag()
        for sink in self._sinks:
            sink.write_many(channels, times_ns, datas)
        if all(c.written >= _CHECKED_WRITES for c in channels):
            self._append(channels, times_ns, datas)
            return
        for channel, time_ns, data in zip(channels, times_ns, datas, strict=True):
            if channel.connection is None:
                channel.connection = bag.add_connection(
                    channel.topic,
                    channel.typename,
                    typestore=self.store,
                    offered_qos_profiles=channel.offered_qos,
                )
            if channel.written < _CHECKED_WRITES:
                bag.write(channel.connection, time_ns, data)
                channel.written += 1
            else:
                self._append((channel,), (time_ns,), (data,))

    def _append(self, channels: Sequence[_Channel], times_ns: Sequence[int], datas: Sequence) -> None:
        assert self._bag is not None  # open: every write method checks it
        # A channel is appended to only after its first writes, which made its connection.
        self._bag.append_many(cast(list[Connection], [c.connection for c in channels]), times_ns, datas)
        for channel in channels:
            channel.written += 1

    def _vehicle(self, channels: list[ChannelT], i: int) -> ChannelT:
        if not 1 <= i <= self.n_vehicles:
            raise ValueError(f"vehicle index i must be in 1..{self.n_vehicles}, got {i}")
        return channels[i - 1]

    @staticmethod
    def _rows(
        channels: list[ChannelT], t_s: float | np.ndarray, *columns: tuple[str, object, int]
    ) -> tuple[list[ChannelT], list[int], list[tuple[int, int]], list[list[float]]]:
        """One message per channel at the time t_s [s], or per channel and time for k times
        t_s (k,) (``columns`` then hold (k, n, width) numbers): the channels, log times [ns],
        (sec, nanosec) stamps and rows of numbers of the messages, time-major."""
        if np.ndim(t_s) > 1:
            raise ValueError(f"t_s must be a time or a 1-D array of times [s], got shape {np.shape(t_s)}")
        times = [stamp_ns(t) for t in np.atleast_1d(np.asarray(t_s, dtype=float)).tolist()]
        n = len(channels)
        rows = _table(len(times) * n, *columns)
        row_times = [ns for ns in times for _ in range(n)]
        return channels * len(times), row_times, [divmod(ns, _NS_PER_S) for ns in row_times], rows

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
        """/uav{i}/state (Odometry, frame world, child uav{i}/base_link): position (3,) [m, ENU],
        attitude (4,) (scalar-first quaternion, body FLU -> ENU), velocity (3,) [m/s, ENU] and
        body rates (3,) [rad/s, FLU]. As nav_msgs/Odometry requires, the twist is stored in the
        child (body) frame: linear = R(q)^T vel_enu."""
        self._vehicle_states(
            [self._vehicle(self._state, i)], t_s, pos_enu, quat_wxyz_enu_flu, vel_enu, rates_flu
        )

    def write_vehicle_states(
        self,
        t_s: float | np.ndarray,
        pos_enu: np.ndarray,
        quat_wxyz_enu_flu: np.ndarray,
        vel_enu: np.ndarray,
        rates_flu: np.ndarray,
    ) -> None:
        """``write_vehicle_state`` for every vehicle at once: arrays (n, 3), (n, 4), (n, 3), (n, 3);
        or for k samples at once: t_s (k,) and arrays (k, n, .)."""
        self._vehicle_states(self._state, t_s, pos_enu, quat_wxyz_enu_flu, vel_enu, rates_flu)

    def _vehicle_states(
        self,
        channels: list[_FixedChannel],
        t_s: float | np.ndarray,
        pos: object,
        quat: object,
        vel: object,
        rates: object,
    ) -> None:
        columns = (
            ("pos_enu", pos, 3),
            ("quat_wxyz_enu_flu", quat, 4),
            ("vel_enu", vel, 3),
            ("rates_flu", rates, 3),
        )
        channels, times, stamps, rows = self._rows(channels, t_s, *columns)
        datas = []
        for channel, stamp, r in zip(channels, stamps, rows, strict=True):
            q = r[3:7]
            values = (*stamp, *r[:3], q[1], q[2], q[3], q[0], *_rotate_inverse(q, r[7:10]), *r[10:])
            datas.append(channel.layout.pack(values))
        self._emit_many(channels, times, datas)

    def write_compact_state(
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
        """/uav{i}/state_compact (VehicleState of the vehicle's kind): position (3,) [m, ENU],
        velocity (3,) [m/s, ENU], attitude (4,) (scalar-first, FLU -> ENU), body rates (3,)
        [rad/s, FLU], rotor speed [rad/s], the flapping angles a1, b1 [rad] and the (roll, pitch,
        yaw) of ``VehicleState`` [rad]."""
        self._compact_states(
            [self._vehicle(self._compact, i)], t_s, pos_enu, vel_enu, quat_wxyz_enu_flu, rates_flu,
            rotor_speed_rad_s, flap_a1_rad, flap_b1_rad, euler_rad,
        )  # fmt: skip

    def write_compact_states(
        self,
        t_s: float | np.ndarray,
        pos_enu: np.ndarray,
        vel_enu: np.ndarray,
        quat_wxyz_enu_flu: np.ndarray,
        rates_flu: np.ndarray,
        rotor_speed_rad_s: np.ndarray,
        flap_a1_rad: np.ndarray,
        flap_b1_rad: np.ndarray,
        euler_rad: np.ndarray,
    ) -> None:
        """``write_compact_state`` for every vehicle at once: arrays (n, 3), (n, 3), (n, 4),
        (n, 3), (n,), (n,), (n,), (n, 3); or for k samples at once: t_s (k,), arrays (k, n, .)."""
        self._compact_states(
            self._compact, t_s, pos_enu, vel_enu, quat_wxyz_enu_flu, rates_flu,
            rotor_speed_rad_s, flap_a1_rad, flap_b1_rad, euler_rad,
        )  # fmt: skip

    def _compact_states(
        self,
        channels: list[_FixedChannel],
        t_s: float | np.ndarray,
        pos: object,
        vel: object,
        quat: object,
        rates: object,
        rotor: object,
        flap_a1: object,
        flap_b1: object,
        euler: object,
    ) -> None:
        channels, times, stamps, rows = self._rows(
            channels,
            t_s,
            ("pos_enu", pos, 3),
            ("vel_enu", vel, 3),
            ("quat_wxyz_enu_flu", quat, 4),
            ("rates_flu", rates, 3),
            ("rotor_speed_rad_s", rotor, 1),
            ("flap_a1_rad", flap_a1, 1),
            ("flap_b1_rad", flap_b1, 1),
            ("euler_rad", euler, 3),
        )
        datas = [
            channel.layout.pack((*stamp, *r[:6], r[7], r[8], r[9], r[6], *r[10:]))
            for channel, stamp, r in zip(channels, stamps, rows, strict=True)
        ]
        self._emit_many(channels, times, datas)

    def write_payload_state(self, t_s: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """/payload/state (Odometry, frame world, child payload): payload position [m, ENU] and
        velocity [m/s, ENU]; the point-mass payload keeps the identity attitude, so its child
        frame is parallel to world and the twist is the world velocity."""
        channels, times, stamps, rows = self._rows([self._payload], t_s, ("pos", pos, 3), ("vel", vel, 3))
        datas = [
            c.layout.pack((*stamp, *r[:3], 0.0, 0.0, 0.0, 1.0, *r[3:], 0.0, 0.0, 0.0))
            for c, stamp, r in zip(channels, stamps, rows, strict=True)
        ]
        self._emit_many(channels, times, datas)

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
        """/uav{i}/cable_force_reading (CableForce): the force (3,) of cable i on its vehicle
        [N, ENU], its norm f_i [N] and the filtered norm [N]; with ``wrench`` also
        /uav{i}/cable_force (WrenchStamped, frame world, zero torque) for viewers."""
        self._vehicle(self._reading, i)  # checks i
        self._cable_forces(slice(i - 1, i), t_s, force_enu, norm, filtered, wrench)

    def write_cable_forces(
        self,
        t_s: float | np.ndarray,
        force_enu: np.ndarray,
        norm: np.ndarray,
        filtered: np.ndarray,
        *,
        wrench: bool = True,
        reading: bool = True,
    ) -> None:
        """``write_cable_force`` for every vehicle at once: arrays (n, 3), (n,), (n,) [N]; or for
        k samples at once: t_s (k,), arrays (k, n, .). ``reading`` False leaves out the
        CableForce messages (only the viewer copies, with ``wrench``)."""
        self._cable_forces(slice(0, self.n_vehicles), t_s, force_enu, norm, filtered, wrench, reading)

    def _cable_forces(
        self,
        vehicles: slice,
        t_s: float | np.ndarray,
        force: object,
        norm: object,
        filtered: object,
        wrench: bool,
        reading: bool = True,
    ) -> None:
        columns = (("force_enu", force, 3), ("norm", norm, 1), ("filtered", filtered, 1))
        readings, times, stamps, rows = self._rows(self._reading[vehicles], t_s, *columns)
        if reading:
            datas = [c.layout.pack((*st, *r)) for c, st, r in zip(readings, stamps, rows, strict=True)]
            self._emit_many(readings, times, datas)
        if wrench:
            wrenches = self._wrench[vehicles] * (len(readings) // len(self._reading[vehicles]))
            datas = [
                c.layout.pack((*st, *r[:3], 0.0, 0.0, 0.0))
                for c, st, r in zip(wrenches, stamps, rows, strict=True)
            ]
            self._emit_many(wrenches, times, datas)

    def write_cmd_vel(self, t_s: float, i: int, vc4: np.ndarray) -> None:
        """/uav{i}/cmd_vel (TwistStamped, frame world): v_c = [vx, vy, vz [m/s, ENU], yaw rate
        [rad/s]] as linear x, y, z and angular z."""
        self._cmd_vels([self._vehicle(self._cmd_vel, i)], t_s, vc4)

    def write_cmd_vels(self, t_s: float | np.ndarray, v_c: np.ndarray) -> None:
        """``write_cmd_vel`` for every vehicle at once: v_c (n, 4); or for k samples at once: t_s
        (k,), v_c (k, n, 4)."""
        self._cmd_vels(self._cmd_vel, t_s, v_c)

    def _cmd_vels(self, channels: list[_FixedChannel], t_s: float | np.ndarray, v_c: object) -> None:
        channels, times, stamps, rows = self._rows(channels, t_s, ("vc4", v_c, 4))
        datas = [
            c.layout.pack((*st, r[0], r[1], r[2], 0.0, 0.0, r[3]))
            for c, st, r in zip(channels, stamps, rows, strict=True)
        ]
        self._emit_many(channels, times, datas)

    def write_actuator_cmd(self, t_s: float, i: int, command: np.ndarray) -> None:
        """/uav{i}/servo_cmd (ActuatorCommand): the commands of vehicle i's kind, (command_size,)
        in its order (``msg_defs/nsb_transport_msgs/msg/ActuatorCommand.msg``)."""
        channel = self._vehicle(self._actuator, i)
        size = len(channel.layout.paths) - 2
        self._actuator_cmds([channel], t_s, np.asarray(command, dtype=float).reshape(-1), size)

    def write_actuator_cmds(self, t_s: float | np.ndarray, commands: np.ndarray) -> None:
        """``write_actuator_cmd`` for every vehicle at once: commands (n, width), width the
        fleet's longest kind's (each vehicle's row cut to its own kind's); or for k samples at
        once: t_s (k,), commands (k, n, width)."""
        commands = np.asarray(commands, dtype=float)
        self._actuator_cmds(self._actuator, t_s, commands, commands.shape[-1])

    def _actuator_cmds(
        self, channels: list[_FixedChannel], t_s: float | np.ndarray, commands: np.ndarray, width: int
    ) -> None:
        channels, times, stamps, rows = self._rows(channels, t_s, ("commands", commands, width))
        datas = []
        for c, st, r in zip(channels, stamps, rows, strict=True):
            size = len(c.layout.paths) - 2
            if size > width:
                raise ValueError(f"{c.topic}: {c.typename} of a {size}-command kind, got rows of {width}")
            datas.append(c.layout.pack((*st, *r[:size])))
        self._emit_many(channels, times, datas)

    # -- variable-size topics -----------------------------------------------------------------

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
        sensor frame as float32 and range [m], azimuth, elevation [rad] as float64
        (``clouds.CLOUD_FIELDS``, 40 bytes a point)."""
        channel = self._vehicle(self._scan, i)
        ns = stamp_ns(t_s)
        self._emit(channel, ns, self._clouds.pack(ns, i, points_sensor, range_m, azimuth_rad, elevation_rad))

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
        it). The bytes come from ``markers.CableMarkerLayouts`` (a template per static content).
        A run records its path and obstacles on /scene instead (``write_viewer``)."""
        ns = stamp_ns(t_s)
        data = self._cable_markers.pack(ns, cables, payload_pos, payload_edge, path_points, boxes, cylinders)
        self._emit(self._markers, ns, data)

    def write_viewer(self, messages: Sequence[ViewerMessage]) -> None:
        """Write the viewer streams' messages (``scene.ViewerStreams``: /tf, /tf_static,
        /markers, /scene), the latched topics with the transient-local QoS their publishers
        offer in the node graph."""
        for message in messages:
            self._emit(self._channel(message.topic, message.typename), message.time_ns, message.data)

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
        obstacle_active_vehicles: np.ndarray | Sequence[int] = (),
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
        layout = self._status_layout(pairs.size, vehicles.size)
        fields = [*divmod(ns, _NS_PER_S), float(path_error_m), *per_vehicle["formation_error_m"].tolist()]
        fields += (float(s_m), float(nu_m_s), *per_vehicle["load_share"].tolist())
        fields += (*per_vehicle["load_share_target"].tolist(), *pairs.tolist(), float(min_distance_m))
        fields += (*vehicles.tolist(), float(min_obstacle_distance_m))
        self._emit(self._status, ns, layout.pack(fields))

    def _status_layout(self, pair_numbers: int, obstacle_vehicles: int) -> FixedLayout:
        """Layout of a ControllerStatus with these sequence lengths; every number is packed, in
        the message's field order."""
        key = (pair_numbers, obstacle_vehicles)
        layout = self._status_layouts.get(key)
        if layout is not None:
            return layout
        n = self.n_vehicles
        template = message_template(self.store, CONTROLLER_STATUS, run_id=self.run_id)
        lengths = {
            "formation_error_m": n,
            "load_share": n,
            "load_share_target": n,
            "active_pairs": pair_numbers,
            "obstacle_active_vehicles": obstacle_vehicles,
        }
        paths = list(STAMP_PATHS)
        for name in STATUS_FIELDS:
            if name in lengths:
                setattr(template, name, np.zeros(lengths[name], dtype=getattr(template, name).dtype))
                paths += [f"{name}[{k}]" for k in range(lengths[name])]
            else:
                paths.append(name)
        if len(self._status_layouts) >= _STATUS_LAYOUTS_KEPT:
            self._status_layouts.clear()
        layout = FixedLayout(self.store, CONTROLLER_STATUS, template, paths)
        self._status_layouts[key] = layout
        return layout

    # -- already serialised messages ------------------------------------------------------------

    def declare_topic(self, topic: str, typename: str, offered_qos: Sequence[Qos]) -> None:
        """Record ``topic`` of ``typename`` with the QoS profiles its publishers offer (one per
        publisher, as a recorder discovers them), before its first message; without this a
        topic gets ``GRAPH_OFFERED_QOS``. BagError for an unknown type, another type than the
        topic has, or a topic already written."""
        channel = self._channel(topic, typename)
        if channel.connection is not None:
            raise BagError(f"topic {topic}: QoS declared after its first message")
        channel.offered_qos = tuple(offered_qos)

    def write_serialized(self, time_ns: int, topic: str, typename: str, data: bytes | memoryview) -> None:
        """Write a CDR message ``data`` of ``typename`` (e.g. ``'nav_msgs/msg/Odometry'``) on
        ``topic`` at bag time ``time_ns`` [ns], as a recorder receives it. A topic keeps one type."""
        self._emit(self._channel(topic, typename), int(time_ns), data)

    def _channel(self, topic: str, typename: str) -> _Channel:
        channel = self._topics.get(topic)
        if channel is None:
            if typename not in self.store.fielddefs:
                raise BagError(f"topic {topic}: unknown message type {typename!r}")
            channel = self._variable(topic, typename)
        elif channel.typename != typename:
            raise BagError(f"topic {topic} has type {channel.typename}, not {typename}")
        return channel
