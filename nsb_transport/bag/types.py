"""Message types of a run: the ROS 2 Jazzy type store plus the project's own messages, and the
fixed byte layouts that let the writer and reader skip per-message (de)serialisation.

The project's messages are read from the ``.msg`` files of the ``nsb_transport_msgs`` interface
package: in the source tree (``msg_defs/nsb_transport_msgs/msg``) or, on an installed system,
``<prefix>/share/nsb_transport_msgs/msg`` for each prefix of ``AMENT_PREFIX_PATH`` and the
interpreter's ``sys.prefix``. No ROS import: rosbags generates the CDR code.
"""

from __future__ import annotations

import functools
import os
import re
import struct
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.base import normalize_fieldname
from rosbags.typesys.store import Typestore

# A message of the typestore: its class is made at run time from the message definitions, so a
# type checker cannot know its fields.
Message: TypeAlias = Any
MSG_PACKAGE = "nsb_transport_msgs"

# Type names (rosbags / rosbag2 spelling).
ACTUATOR_COMMAND = f"{MSG_PACKAGE}/msg/ActuatorCommand"
CABLE_FORCE = f"{MSG_PACKAGE}/msg/CableForce"
CONTROLLER_STATUS = f"{MSG_PACKAGE}/msg/ControllerStatus"
VEHICLE_STATE = f"{MSG_PACKAGE}/msg/VehicleState"
LOCKSTEP_TICK = f"{MSG_PACKAGE}/msg/LockstepTick"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
CLOCK = "rosgraph_msgs/msg/Clock"

OWN_TYPES = (ACTUATOR_COMMAND, CABLE_FORCE, CONTROLLER_STATUS, LOCKSTEP_TICK, VEHICLE_STATE)
# The X-Cell-only messages of bags written before the messages carried any vehicle kind and a
# run id (``VehicleState``, ``ActuatorCommand``): readers name them and refuse the bag.
OLD_TYPES = (f"{MSG_PACKAGE}/msg/HelicopterState", f"{MSG_PACKAGE}/msg/ServoCommand")


class BagError(Exception):
    """Base of every error of the run-bag layer."""


class MsgDefinitionError(BagError):
    """A ``.msg`` file of the project is missing, does not parse or refers to an unknown type."""


# ---------------------------------------------------------------------------------------------
# Message definitions


def find_msg_dir() -> Path:
    """Directory holding the project's ``.msg`` files: the source tree first, then the share
    directory of an installed ``nsb_transport_msgs``. Raises MsgDefinitionError if none exists."""
    candidates = [Path(__file__).resolve().parents[2] / "msg_defs" / MSG_PACKAGE / "msg"]
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    candidates += [Path(p) / "share" / MSG_PACKAGE / "msg" for p in [*prefixes, sys.prefix]]
    for candidate in candidates:
        if candidate.is_dir() and any(candidate.glob("*.msg")):
            return candidate
    searched = ", ".join(str(c) for c in candidates)
    raise MsgDefinitionError(f"no {MSG_PACKAGE} .msg files found; searched {searched}")


def _referenced_types(desc: tuple) -> list[str]:
    """Message type names a field description refers to (nested arrays included)."""
    nodetype, inner = desc
    if nodetype == Nodetype.NAME:
        return [inner]
    if nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _referenced_types(inner[0])
    return []


_FIELD_NAME = re.compile(r"[a-z](?:[a-z0-9]|_(?!_))*(?<!_)")  # ROS 2 field-name rule
_INTEGERS = {"byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}


def _check_fields(path: Path, fields: list) -> None:
    """The ROS 2 rules rosbags does not enforce: valid and unique field names."""
    names = [name for name, _ in fields]
    for name in names:
        if not _FIELD_NAME.fullmatch(name):
            raise MsgDefinitionError(f"{path}: invalid field name {name!r} (lower case, digits, single '_')")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise MsgDefinitionError(f"{path}: duplicate field names {duplicates}")


def _check_defaults(path: Path, text: str) -> None:
    """Default values of scalar numeric fields must be numbers (rosbags ignores defaults)."""
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split("#", 1)[0].split(None, 2)
        if len(parts) < 3 or "=" in parts[1] or parts[2].startswith("=") or "[" in parts[0]:
            continue
        typ, default = parts[0], parts[2].strip()
        try:
            if typ in _INTEGERS:
                int(default, 0)
            elif typ in ("float32", "float64"):
                float(default)
            elif typ == "bool" and default.lower() not in ("true", "false", "0", "1"):
                raise ValueError(default)
        except ValueError:
            raise MsgDefinitionError(
                f"{path}:{lineno}: default value {default!r} is not a valid {typ}"
            ) from None


def load_msg_types(msg_dir: Path, base: Typestore) -> dict:
    """Parse every ``*.msg`` file of ``msg_dir`` as ``nsb_transport_msgs/msg/<stem>``.

    Returns the rosbags types dictionary. Every type a field refers to must exist in ``base`` or
    among the parsed files; otherwise, or on a syntax error, MsgDefinitionError names the file.
    """
    files = sorted(Path(msg_dir).glob("*.msg"))
    if not files:
        raise MsgDefinitionError(f"no .msg files in {msg_dir}")
    types: dict = {}
    origin: dict[str, Path] = {}
    for path in files:
        name = f"{MSG_PACKAGE}/msg/{path.stem}"
        try:
            parsed = get_types_from_msg(path.read_text(encoding="utf-8"), name)
        except (TypesysError, ValueError) as exc:
            raise MsgDefinitionError(f"{path}: does not parse as a ROS 2 message: {exc}") from exc
        _check_fields(path, parsed[name][1])
        _check_defaults(path, path.read_text(encoding="utf-8"))
        types.update(parsed)
        origin.update(dict.fromkeys(parsed, path))
    for name, (_, fields) in types.items():
        for field_name, desc in fields:
            for ref in _referenced_types(desc):
                if ref not in types and ref not in base.fielddefs:
                    raise MsgDefinitionError(f"{origin[name]}: field {field_name!r} has unknown type {ref!r}")
    return types


def make_typestore(msg_dir: Path | None = None) -> Typestore:
    """A fresh Jazzy type store with the project's messages from ``msg_dir`` (default:
    ``find_msg_dir()``) registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = load_msg_types(find_msg_dir() if msg_dir is None else Path(msg_dir), store)
    try:
        store.register(types)
    except TypesysError as exc:
        raise MsgDefinitionError(f"cannot register {sorted(types)}: {exc}") from exc
    return store


@functools.cache
def default_typestore() -> Typestore:
    """The process-wide type store (Jazzy + the project's messages), built once."""
    return make_typestore()


# ---------------------------------------------------------------------------------------------
# Fixed byte layouts

# CDR primitive -> struct / numpy code (size = alignment in CDR).
_PRIMITIVES = {
    "bool": "?",
    "byte": "B",
    "char": "B",
    "int8": "b",
    "uint8": "B",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
    "float32": "f",
    "float64": "d",
}
_CDR_HEADER = 4  # encapsulation bytes before the CDR body; alignment counts from after them


def _align(pos: int, size: int) -> int:
    return pos + (-pos % size)


def _walk(store: Typestore, typename: str, msg: Message, pos: int, prefix: str, out: dict) -> int:
    """Record ``path -> (offset, code)`` of every primitive and ``path -> (offset, 'string')`` of
    every string of ``msg`` into ``out``; offsets count from the start of the CDR body.
    Returns the body position after the message."""
    desc: Any  # rosbags' description, a union tagged by nodetype (no narrowing through unpacking)
    for name, (nodetype, desc) in store.fielddefs[typename][1]:
        value = getattr(msg, normalize_fieldname(name))
        path = prefix + name
        if nodetype == Nodetype.NAME:
            pos = _walk(store, desc, value, pos, path + ".", out)
        elif nodetype == Nodetype.BASE:
            pos = _walk_base(desc[0], value, pos, path, out)
        else:
            (subtype, subdesc), _ = desc
            if nodetype == Nodetype.SEQUENCE:
                pos = _align(pos, 4) + 4
            for k, item in enumerate(value):
                if subtype == Nodetype.NAME:
                    pos = _walk(store, subdesc, item, pos, f"{path}[{k}].", out)
                else:
                    pos = _walk_base(subdesc[0], item, pos, f"{path}[{k}]", out)
    return pos


def _walk_base(primitive: str, value: object, pos: int, path: str, out: dict) -> int:
    if primitive == "string":
        pos = _align(pos, 4)
        out[path] = (pos, "string")
        return pos + 4 + len(str(value).encode()) + 1
    code = _PRIMITIVES[primitive]
    size = struct.calcsize(code)
    pos = _align(pos, size)
    out[path] = (pos, code)
    return pos + size


class FixedLayout:
    """Byte layout of one message whose serialised size is fixed once its strings and sequence
    lengths are (an Odometry with given frame ids, an ActuatorCommand of a kind, ...).

    ``template`` is a message instance fixing the strings; ``paths`` are the dotted primitive
    fields (``'pose.pose.position.x'``) that change from message to message, in the order
    ``pack`` takes their values and ``unpack`` returns them. The layout comes from rosbags'
    serialisation of the template and is checked against it.
    """

    def __init__(self, store: Typestore, typename: str, template: Message, paths: Sequence[str]) -> None:
        self.typename = typename
        self.template = bytes(store.serialize_cdr(template, typename, little_endian=True))
        offsets: dict = {}
        end = _walk(store, typename, template, 0, "", offsets)
        if end + _CDR_HEADER != len(self.template):
            raise BagError(f"{typename}: computed CDR size {end} != serialised {len(self.template)}")
        self.size = len(self.template)
        self.paths = tuple(paths)
        unknown = [p for p in self.paths if p not in offsets or offsets[p][1] == "string"]
        if unknown:
            raise BagError(f"{typename}: not primitive fields: {unknown}")
        fields = [(offsets[p][0] + _CDR_HEADER, offsets[p][1]) for p in self.paths]
        # (byte offset in the serialised message, struct code) of each path, in path order.
        self.fields = tuple(fields)
        # Strings: (offset of the length word, length word) that every message must repeat, and
        # (offset, bytes) of each string with its length word: frame ids, run id, vehicle kind.
        self.string_words = tuple(
            (off + _CDR_HEADER, int.from_bytes(self.template[off + 4 : off + 8], "little"))
            for off, code in offsets.values()
            if code == "string"
        )
        self.strings = tuple(
            (offset, self.template[offset : offset + 4 + length]) for offset, length in self.string_words
        )
        # Contiguous fields packed by one struct call each: (struct, offset, first, stop).
        runs: list[list] = []
        for index, (offset, code) in enumerate(fields):
            if runs and runs[-1][1] + struct.calcsize("<" + runs[-1][0]) == offset:
                runs[-1][0] += code
                runs[-1][3] = index + 1
            else:
                runs.append([code, offset, index, index + 1])
        self._runs = tuple((struct.Struct("<" + c), off, a, b) for c, off, a, b in runs)

    def pack(self, values: Sequence[float | int]) -> bytearray:
        """Serialised message with ``values`` (one per path, in order) put into the template."""
        buf = bytearray(self.template)
        for packer, offset, first, stop in self._runs:
            packer.pack_into(buf, offset, *values[first:stop])
        return buf

    def matches(self, raw: np.ndarray) -> bool:
        """Whether every row of ``raw`` (n, size) uint8 is a little-endian message of this layout
        (same size, the template's strings), so that ``unpack`` reads it right and its strings
        are the template's."""
        if raw.ndim != 2 or raw.shape[1] != self.size or not np.all(raw[:, 1] == 1):
            return False
        for offset, data in self.strings:
            expected = np.frombuffer(data, dtype=np.uint8)
            if not np.all(raw[:, offset : offset + len(data)] == expected):
                return False
        return True

    def unpack(self, raw: np.ndarray) -> np.ndarray:
        """Values of the paths of every row of ``raw`` (n, size) uint8, as float64 (n, len(paths))."""
        dtype = np.dtype(
            {
                "names": [f"f{k}" for k in range(len(self.fields))],
                "formats": ["<" + code for _, code in self.fields],
                "offsets": [offset for offset, _ in self.fields],
                "itemsize": self.size,
            }
        )
        records = np.ascontiguousarray(raw).view(dtype)[:, 0]
        out = np.empty((raw.shape[0], len(self.fields)))
        for k in range(len(self.fields)):
            out[:, k] = records[f"f{k}"]
        return out


def xyz(prefix: str) -> tuple[str, str, str]:
    """Paths of the x, y, z fields under ``prefix``."""
    return (f"{prefix}.x", f"{prefix}.y", f"{prefix}.z")


def xyzw(prefix: str) -> tuple[str, str, str, str]:
    """Paths of a quaternion's x, y, z, w fields under ``prefix`` (ROS order)."""
    return (f"{prefix}.x", f"{prefix}.y", f"{prefix}.z", f"{prefix}.w")


STAMP_PATHS = ("header.stamp.sec", "header.stamp.nanosec")

# Per fixed-layout type: (series field name, paths) in the order the writer packs them after the
# stamp. The reader returns each as an (n, len(paths)) array, or (n,) for a single path.
FIXED_FIELDS: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    ODOMETRY: (
        ("position_m", xyz("pose.pose.position")),
        ("orientation_xyzw", xyzw("pose.pose.orientation")),
        ("velocity_child_m_s", xyz("twist.twist.linear")),
        ("rates_child_rad_s", xyz("twist.twist.angular")),
    ),
    VEHICLE_STATE: (
        ("position_m", xyz("position")),
        ("velocity_m_s", xyz("velocity")),
        ("orientation_xyzw", xyzw("orientation")),
        ("rates_rad_s", xyz("body_rates")),
        ("rotor_speed_rad_s", ("rotor_speed_rad_s",)),
        ("flap_a1_rad", ("flap_a1_rad",)),
        ("flap_b1_rad", ("flap_b1_rad",)),
        ("roll_rad", ("roll_rad",)),
        ("pitch_rad", ("pitch_rad",)),
        ("yaw_rad", ("yaw_rad",)),
    ),
    TWIST_STAMPED: (
        ("linear_m_s", xyz("twist.linear")),
        ("angular_rad_s", xyz("twist.angular")),
    ),
    WRENCH_STAMPED: (
        ("force_n", xyz("wrench.force")),
        ("torque_n_m", xyz("wrench.torque")),
    ),
    CABLE_FORCE: (
        ("force_n", xyz("force_n")),
        ("norm_n", ("norm_n",)),
        ("filtered_norm_n", ("filtered_norm_n",)),
    ),
    ACTUATOR_COMMAND: (),  # ("command", command[0] ...): as long as its kind's (``fixed_paths``)
    CLOCK: (),
}
# The strings of the fixed-layout types that say what a message is: the reader gives each as a
# field (n,) of str, the codecs of the node graph check them.
STRING_FIELDS = ("run_id", "kind")


def command_paths(command_size: int) -> tuple[str, ...]:
    """Paths of an ActuatorCommand's ``command`` of ``command_size`` entries."""
    return tuple(f"command[{k}]" for k in range(command_size))


def fixed_fields(typename: str, command_size: int = 0) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """FIXED_FIELDS of ``typename``; an ActuatorCommand's: ("command", ``command_paths``)."""
    if typename == ACTUATOR_COMMAND:
        return (("command", command_paths(command_size)),)
    return FIXED_FIELDS[typename]


def stamp_paths(typename: str) -> tuple[str, str]:
    """Paths of the sec / nanosec stamp of a fixed-layout type."""
    return ("clock.sec", "clock.nanosec") if typename == CLOCK else STAMP_PATHS


def fixed_paths(typename: str, command_size: int = 0) -> tuple[str, ...]:
    """All packed paths of a fixed-layout type: stamp first, then its ``fixed_fields``
    (``command_size``: an ActuatorCommand's number of commands)."""
    fields = fixed_fields(typename, command_size)
    return stamp_paths(typename) + tuple(p for _, paths in fields for p in paths)


def default_message(store: Typestore, typename: str) -> Message:
    """A message of ``typename`` with every field zero, empty or default-length."""
    fields: dict[str, Any] = {}
    desc: Any  # as in _walk
    for name, (nodetype, desc) in store.fielddefs[typename][1]:
        key = normalize_fieldname(name)
        if nodetype == Nodetype.NAME:
            fields[key] = default_message(store, desc)
        elif nodetype == Nodetype.BASE:
            fields[key] = "" if desc[0] == "string" else _PY_DEFAULT.get(desc[0], 0)
        else:
            (subtype, subdesc), length = desc
            count = length if nodetype == Nodetype.ARRAY else 0
            if subtype == Nodetype.BASE and subdesc[0] != "string":
                fields[key] = np.zeros(count, dtype=_NP_TYPES[subdesc[0]])
            elif subtype == Nodetype.BASE:
                fields[key] = [""] * count
            else:
                fields[key] = [default_message(store, subdesc) for _ in range(count)]
    return store.types[typename](**fields)


_PY_DEFAULT = {"bool": False, "float32": 0.0, "float64": 0.0}
_NP_TYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}
