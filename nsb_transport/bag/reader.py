"""Reading a run's rosbag2 MCAP bag back into numpy arrays.

``read_run(bag_dir)`` returns a ``RunBag``: a mapping topic -> ``TopicSeries`` with the stamps
[s] and, per message type, the arrays that matter (all in the frames and units of the writer):

=====================================  ==================================================
type                                   fields
=====================================  ==================================================
nav_msgs/Odometry                      position_m (n, 3) ENU, quat_wxyz (n, 4) child->world,
                                       velocity_m_s (n, 3) world ENU, rates_rad_s (n, 3) child
nsb_transport_msgs/VehicleState        position_m, velocity_m_s, quat_wxyz, rates_rad_s,
                                       rotor_speed_rad_s (n,), flap_a1_rad, flap_b1_rad,
                                       roll_rad, pitch_rad, yaw_rad, kind, run_id (n,) str
geometry_msgs/TwistStamped             linear_m_s (n, 3), angular_rad_s (n, 3),
                                       v_c (n, 4) = [vx, vy, vz, yaw rate]
geometry_msgs/WrenchStamped            force_n (n, 3), torque_n_m (n, 3)
nsb_transport_msgs/CableForce          force_n (n, 3), norm_n (n,), filtered_norm_n (n,),
                                       run_id (n,) str
nsb_transport_msgs/ActuatorCommand     command (n, the kind's command_size), kind, run_id
                                       (n,) str
nsb_transport_msgs/ControllerStatus    path_error_m, s_m, nu_m_s, min_distance_m,
                                       min_obstacle_distance_m (n,); formation_error_m,
                                       load_share, load_share_target (n, vehicles); messages
rosgraph_msgs/Clock                    (stamps only)
sensor_msgs/PointCloud2, MarkerArray   messages (``decode_scan`` turns a cloud into arrays)
=====================================  ==================================================

Fixed-size messages are decoded all at once from their bytes (``FixedLayout``); a topic whose
messages do not share one layout (other writers, changing frame ids) falls back to rosbags'
per-message deserialisation with the same result. Bags of the old, X-Cell-only messages
(``types.OLD_TYPES``) are refused with ``OldBagLayoutError``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys.store import Typestore

from nsb_transport.bag.types import (
    ACTUATOR_COMMAND,
    CONTROLLER_STATUS,
    FIXED_FIELDS,
    ODOMETRY,
    OLD_TYPES,
    STRING_FIELDS,
    TWIST_STAMPED,
    BagError,
    FixedLayout,
    Message,
    default_typestore,
    fixed_fields,
    fixed_paths,
)
from nsb_transport.bag.writer import COMPLETE_KEY, VEHICLES_KEY


class BagNotFoundError(BagError, FileNotFoundError):
    """No rosbag2 bag (directory with metadata.yaml) at the given path."""


class CorruptBagError(BagError):
    """The bag exists but its metadata or MCAP data cannot be read."""


class OldBagLayoutError(BagError):
    """The bag holds the old X-Cell-only messages (HelicopterState, ServoCommand)."""


class TopicNotFoundError(BagError, KeyError):
    """The bag has no such topic."""

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True)
class TopicSeries:
    """All messages of one topic.

    stamp_s: header stamp of each message (n,) [s]: the clock value for /clock, the first
        transform's or marker's for TFMessage and MarkerArray, else the bag time.
    log_time_s: bag (receive) time of each message (n,) [s].
    fields: arrays by name, first axis n (see the module table).
    messages: the deserialised messages for types without a fixed layout, else empty.
    """

    topic: str
    msgtype: str
    stamp_s: np.ndarray
    log_time_s: np.ndarray
    fields: Mapping[str, np.ndarray] = field(default_factory=dict)
    messages: tuple = ()

    def __len__(self) -> int:
        return len(self.stamp_s)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.fields[name]
        except KeyError:
            raise KeyError(
                f"topic {self.topic} ({self.msgtype}) has no field {name!r}; has {sorted(self.fields)}"
            ) from None


class RunBag(Mapping[str, TopicSeries]):
    """A read run: topic -> TopicSeries, plus the bag's metadata: custom_data, the time of its
    first message ``start_ns`` and the span to its last ``duration_ns`` [ns] (bag time)."""

    def __init__(
        self,
        path: Path,
        series: dict[str, TopicSeries],
        custom_data: dict[str, str],
        start_ns: int = 0,
        duration_ns: int = 0,
    ) -> None:
        self.path = path
        self._series = series
        self.custom_data = custom_data
        self.start_ns = start_ns
        self.duration_ns = duration_ns

    def __getitem__(self, topic: str) -> TopicSeries:
        try:
            return self._series[topic]
        except KeyError:
            raise TopicNotFoundError(
                f"bag {self.path} has no topic {topic!r}; it has {sorted(self._series)}"
            ) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._series)

    def __len__(self) -> int:
        return len(self._series)

    @property
    def complete(self) -> bool:
        """False if the writer was interrupted (exception or Ctrl-C) before the run ended."""
        return self.custom_data.get(COMPLETE_KEY, "true") == "true"

    @property
    def n_vehicles(self) -> int | None:
        """Number of vehicles the writer was made for, if it recorded it."""
        value = self.custom_data.get(VEHICLES_KEY)
        return None if value is None else int(value)


class Scan(NamedTuple):
    """One LiDAR scan: points (k, 3) [m] in the sensor frame, range (k,) [m], azimuth and
    elevation (k,) [rad]."""

    points_m: np.ndarray
    range_m: np.ndarray
    azimuth_rad: np.ndarray
    elevation_rad: np.ndarray


def decode_scan(cloud: Message) -> Scan:
    """The arrays of a sensor_msgs/PointCloud2 with fields x, y, z, range, azimuth and elevation,
    each float32 or float64 (``clouds.CLOUD_FIELDS``; bags before it had all six float32), as
    float64. BagError if a field is missing."""
    sizes = {7: 4, 8: 8}  # PointField FLOAT32, FLOAT64
    fields = {f.name: (f.offset, f.datatype) for f in cloud.fields if f.datatype in sizes and f.count == 1}
    missing = [n for n in ("x", "y", "z", "range", "azimuth", "elevation") if n not in fields]
    if missing:
        raise BagError(f"point cloud in {cloud.header.frame_id} lacks float fields {missing}")
    order = ">" if cloud.is_bigendian else "<"
    rows = np.asarray(cloud.data, dtype=np.uint8).reshape(cloud.height * cloud.width, cloud.point_step)

    def column(name: str) -> np.ndarray:
        start, datatype = fields[name]
        size = sizes[datatype]
        return rows[:, start : start + size].copy().view(f"{order}f{size}")[:, 0].astype(np.float64)

    points = np.stack([column("x"), column("y"), column("z")], axis=1)
    return Scan(points, column("range"), column("azimuth"), column("elevation"))


def _command_size(message: Message) -> int:
    command = getattr(message, "command", None)
    return 0 if command is None else len(command)


def _get(message: Message, path: str) -> float:
    for name in path.split("."):
        if name.endswith("]"):
            name, index = name[:-1].split("[")
            message = getattr(message, name)[int(index)]
        else:
            message = getattr(message, name)
    return message


def _fixed_values(
    store: Typestore, typename: str, raws: list[bytes]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(n, len(fixed_paths)) values of fixed-layout messages, vectorised when they share the
    first message's layout (and strings), and their ``STRING_FIELDS`` (n,) str."""
    first = store.deserialize_cdr(raws[0], typename)
    paths = fixed_paths(typename, _command_size(first))
    names = [s for s in STRING_FIELDS if hasattr(first, s)]
    layout = FixedLayout(store, typename, first, paths)
    if all(len(r) == layout.size for r in raws):
        table = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), layout.size)
        if layout.matches(table):
            return layout.unpack(table), {s: np.full(len(raws), getattr(first, s)) for s in names}
    out = np.empty((len(raws), len(paths)))
    strings: dict[str, list[str]] = {s: [] for s in names}
    for row, raw in enumerate(raws):
        message = store.deserialize_cdr(raw, typename)
        if _command_size(message) != _command_size(first):
            raise BagError(
                f"{typename}: messages with {_command_size(first)} and {_command_size(message)} commands"
            )
        out[row] = [_get(message, p) for p in paths]
        for s in names:
            strings[s].append(getattr(message, s))
    return out, {s: np.array(v) for s, v in strings.items()}


def _quat_rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q) v row by row: body vectors (n, 3) to the world frame."""
    w = q_wxyz[:, :1]
    u = q_wxyz[:, 1:]
    c = np.cross(u, v)
    return v + 2.0 * (w * c + np.cross(u, c))


def _fixed_series(
    store: Typestore, topic: str, typename: str, raws: list[bytes], log_ns: np.ndarray
) -> TopicSeries:
    values, strings = _fixed_values(store, typename, raws)
    stamp_s = values[:, 0] + 1e-9 * values[:, 1]
    fields: dict[str, np.ndarray] = dict(strings)
    column = 2
    for name, paths in fixed_fields(typename, values.shape[1] - 2):
        block = values[:, column : column + len(paths)]
        keep_2d = len(paths) != 1 or typename == ACTUATOR_COMMAND
        fields[name] = block.copy() if keep_2d else block[:, 0].copy()
        column += len(paths)
    if "orientation_xyzw" in fields:
        fields["quat_wxyz"] = np.roll(fields.pop("orientation_xyzw"), 1, axis=1)
    if typename == ODOMETRY:
        fields["velocity_m_s"] = _quat_rotate(fields["quat_wxyz"], fields.pop("velocity_child_m_s"))
        fields["rates_rad_s"] = fields.pop("rates_child_rad_s")
    if typename == TWIST_STAMPED:
        fields["v_c"] = np.column_stack((fields["linear_m_s"], fields["angular_rad_s"][:, 2]))
    return TopicSeries(topic, typename, stamp_s, log_ns * 1e-9, fields)


_STATUS_SCALARS = ("path_error_m", "s_m", "nu_m_s", "min_distance_m", "min_obstacle_distance_m")
_STATUS_VECTORS = ("formation_error_m", "load_share", "load_share_target")


def _content_header(message: Message) -> Message | None:
    """The header that stamps a message: its own, or that of the first transform of a
    TFMessage or the first marker of a MarkerArray; None if it has none."""
    header = getattr(message, "header", None)
    if header is None:
        items = getattr(message, "transforms", None) or getattr(message, "markers", None)
        header = items[0].header if items else None
    return header


def _message_series(
    store: Typestore, topic: str, typename: str, raws: list[bytes], log_ns: np.ndarray
) -> TopicSeries:
    messages = tuple(store.deserialize_cdr(r, typename) for r in raws)
    headers = [_content_header(m) for m in messages]
    if all(h is not None for h in headers):
        stamp_s = np.array([h.stamp.sec + 1e-9 * h.stamp.nanosec for h in headers if h is not None])
    else:
        stamp_s = log_ns * 1e-9
    fields: dict[str, np.ndarray] = {}
    if typename == CONTROLLER_STATUS:
        for name in _STATUS_SCALARS:
            fields[name] = np.array([getattr(m, name) for m in messages], dtype=float)
        for name in _STATUS_VECTORS:
            rows = [np.asarray(getattr(m, name), dtype=float) for m in messages]
            if len({r.shape for r in rows}) == 1:
                fields[name] = np.stack(rows)
    return TopicSeries(topic, typename, stamp_s, log_ns * 1e-9, fields, messages)


def refuse_old_layout(path: Path, msgtypes: Iterable[str], store: Typestore | None = None) -> None:
    """OldBagLayoutError, in one line, if the bag ``path`` holds the old X-Cell-only messages
    (``types.OLD_TYPES``) that ``store`` (default: the project's) does not know."""
    known = (store or default_typestore()).fielddefs
    old = sorted({t for t in msgtypes if t in OLD_TYPES and t not in known})
    if old:
        raise OldBagLayoutError(
            f"bag {path} is of the old message layout ({', '.join(old)}, before vehicle kinds and run"
            " ids): this version cannot read it; run its scenario again to record it anew"
        )


def _damage(path: Path) -> str:
    """``check_bag``'s account of what is damaged, as a sentence to append."""
    from nsb_transport.bag.check import check_bag

    try:
        damage = check_bag(path).damage
    except (BagError, OSError) as exc:
        return f" ({exc})"
    return f" ({'; '.join(damage)})" if damage else ""


def read_run(
    bag_dir: Path | str,
    topics: Sequence[str] | None = None,
    *,
    typestore: Typestore | None = None,
) -> RunBag:
    """Read the rosbag2 bag ``bag_dir`` (all topics, or only ``topics``).

    Raises BagNotFoundError (no bag there), CorruptBagError (unreadable metadata or MCAP data,
    e.g. a writer killed before closing, or a chunk whose CRC does not match, with what
    ``check_bag`` finds damaged) or TopicNotFoundError (a requested topic is absent).
    """
    path = Path(bag_dir)
    store = typestore or default_typestore()
    if not (path / "metadata.yaml").is_file():
        hint = (
            " (an .mcap without metadata.yaml: the writer was killed before closing;"
            " `nsb-transport recover RUN_DIR` rebuilds it from the records on disk)"
            if any(path.glob("*.mcap"))
            else ""
        )
        raise BagNotFoundError(f"no rosbag2 bag at {path}: metadata.yaml missing{hint}")
    try:
        info = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))[
            "rosbag2_bagfile_information"
        ]
        custom_data = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
        start_ns = int(info["starting_time"]["nanoseconds_since_epoch"])
        duration_ns = int(info["duration"]["nanoseconds"])
    except (yaml.YAMLError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise CorruptBagError(f"bag {path}: unreadable metadata.yaml: {exc}") from exc
    raws: dict[str, list[bytes]] = {}
    times: dict[str, list[int]] = {}
    try:
        with Reader(path) as reader:
            present = {c.topic: c.msgtype for c in reader.connections}
            refuse_old_layout(path, present.values(), store)
            wanted = list(present) if topics is None else list(topics)
            missing = [t for t in wanted if t not in present]
            if missing:
                raise TopicNotFoundError(f"bag {path} has no topic(s) {missing}; it has {sorted(present)}")
            connections = [c for c in reader.connections if c.topic in wanted]
            for topic in wanted:
                raws[topic], times[topic] = [], []
            # An empty connection list would make rosbags read every topic.
            for connection, time_ns, raw in reader.messages(connections=connections) if connections else ():
                raws[connection.topic].append(raw)
                times[connection.topic].append(time_ns)
    except (ReaderError, OSError, ValueError, KeyError) as exc:
        if isinstance(exc, BagError):
            raise
        raise CorruptBagError(f"cannot read bag {path}: {exc}{_damage(path)}") from exc

    series: dict[str, TopicSeries] = {}
    for topic in wanted:
        typename = present[topic]
        log_ns = np.asarray(times[topic], dtype=np.int64)
        if not raws[topic]:
            series[topic] = TopicSeries(topic, typename, np.empty(0), np.empty(0))
            continue
        if typename not in store.fielddefs:
            raise CorruptBagError(f"bag {path}: topic {topic} has type {typename} unknown to the type store")
        try:
            if typename in FIXED_FIELDS:
                series[topic] = _fixed_series(store, topic, typename, raws[topic], log_ns)
            else:
                series[topic] = _message_series(store, topic, typename, raws[topic], log_ns)
        except SerdeError as exc:
            raise CorruptBagError(f"bag {path}: cannot decode topic {topic} ({typename}): {exc}") from exc
    return RunBag(path, series, custom_data, start_ns, duration_ns)
