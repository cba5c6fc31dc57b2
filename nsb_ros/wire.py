"""Fixed-size messages of the node graph as CDR bytes, without rclpy message objects.

Building an rclpy message costs ~40-110 us and ``publish(msg)`` ~30 us; a ``FixedLayout`` of the
bag layer packs the same message into a CDR template in ~2 us and ``publish(bytes)`` costs ~4 us.
Raw subscriptions (``raw=True``) hand over the bytes, read here with one ``struct`` call. A
message whose size or byte order differs from the template (another frame id, a big-endian
writer) is deserialised by rclpy instead, so any publisher of the type is understood.

Every value crosses as the float64 (or integer) it was packed from: the graph's nodes get the
very numbers of the embedded loop.
"""

from __future__ import annotations

import functools
import operator
import struct
from collections.abc import Sequence

from rclpy.serialization import deserialize_message

from nsb_transport.bag.types import (
    CABLE_FORCE,
    CLOCK,
    HELICOPTER_STATE,
    ODOMETRY,
    SERVO_COMMAND,
    TWIST_STAMPED,
    WRENCH_STAMPED,
    FixedLayout,
    default_message,
    default_typestore,
    fixed_paths,
)
from nsb_transport.bag.writer import PAYLOAD_FRAME, WORLD_FRAME, vehicle_frame

NS_PER_S = 1_000_000_000


class Codec:
    """Bytes <-> values of one fixed-layout message type with given frame ids.

    ``pack(values)`` takes one value per path of ``fixed_paths(typename)`` (stamp sec and
    nanosec first), ``unpack(data)`` returns them as a tuple in the same order; ``msg_class``
    is the rclpy class (for subscriptions and the fallback deserialisation)."""

    def __init__(
        self, typename: str, msg_class: type, frame_id: str = WORLD_FRAME, child_frame_id: str | None = None
    ) -> None:
        store = default_typestore()
        template = default_message(store, typename)
        if typename != CLOCK:
            template.header.frame_id = frame_id
        if child_frame_id is not None:
            template.child_frame_id = child_frame_id
        self.typename = typename
        self.msg_class = msg_class
        self.paths = fixed_paths(typename)
        self.layout = FixedLayout(store, typename, template, self.paths)
        self.size = self.layout.size
        # Fast DDS pads a serialised message to a multiple of 4 bytes (ServoCommand: 77 -> 80):
        # such a message has the template's layout when its strings have the template's lengths.
        self._padded_size = -(-self.size // 4) * 4
        self._string_words = tuple(
            (offset, length.to_bytes(4, "little")) for offset, length in self.layout.string_words
        )
        # One struct for every path, padding between them: the fields' offsets grow with the paths.
        fmt, pos = "<", 0
        for offset, code in self.layout.fields:  # (offset in the message, struct code) per path
            if offset < pos:
                raise ValueError(f"{typename}: paths not in byte order at offset {offset}")
            fmt += "x" * (offset - pos) + code
            pos = offset + struct.calcsize("<" + code)
        self._reader = struct.Struct(fmt)
        self._getters = [operator.attrgetter(p) for p in self.paths]

    def pack(self, values: Sequence[float | int]) -> bytes:
        """Serialised message with ``values`` (one per path, in order)."""
        return bytes(self.layout.pack(values))

    def unpack(self, data: bytes) -> tuple:
        """The path values of a serialised message of this type."""
        size = len(data)
        if (
            data[1] == 1
            and (  # little-endian CDR of the template's layout
                size == self.size
                or (
                    size == self._padded_size
                    and all(data[i : i + 4] == word for i, word in self._string_words)
                )
            )
        ):
            return self._reader.unpack_from(data)
        msg = deserialize_message(data, self.msg_class)
        return tuple(get(msg) for get in self._getters)


def stamp_values(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of integer nanoseconds."""
    return divmod(int(ns), NS_PER_S)


def stamp_of(values: Sequence) -> int:
    """Integer nanoseconds of unpacked values (sec, nanosec first)."""
    return values[0] * NS_PER_S + values[1]


@functools.cache
def _classes() -> dict[str, type]:
    from geometry_msgs.msg import TwistStamped, WrenchStamped
    from nav_msgs.msg import Odometry
    from nsb_transport_msgs.msg import CableForce, HelicopterState, ServoCommand
    from rosgraph_msgs.msg import Clock

    return {
        HELICOPTER_STATE: HelicopterState,
        SERVO_COMMAND: ServoCommand,
        CABLE_FORCE: CableForce,
        TWIST_STAMPED: TwistStamped,
        WRENCH_STAMPED: WrenchStamped,
        ODOMETRY: Odometry,
        CLOCK: Clock,
    }


@functools.cache
def codec(typename: str, frame_id: str = WORLD_FRAME, child_frame_id: str | None = None) -> Codec:
    """The (cached) codec of ``typename`` with these frame ids."""
    return Codec(typename, _classes()[typename], frame_id, child_frame_id)


# The graph's fixed-size messages. Value order: stamp (sec, nanosec), then the fields of
# ``nsb_transport.bag.types.FIXED_FIELDS`` (quaternions x, y, z, w as ROS orders them).
def helicopter_state() -> Codec:
    """HelicopterState (frame world): stamp, position, velocity, orientation xyzw, body rates,
    rotor speed, flaps a1, b1, roll, pitch, yaw."""
    return codec(HELICOPTER_STATE)


def servo_command(vehicle: int) -> Codec:
    """ServoCommand of ``vehicle`` (from 1, frame uav{i}/base_link): stamp, the five commands,
    mode."""
    return codec(SERVO_COMMAND, vehicle_frame(vehicle))


def cable_force() -> Codec:
    """CableForce (frame world): stamp, force xyz [N], norm, filtered norm [N]."""
    return codec(CABLE_FORCE)


def twist_stamped() -> Codec:
    """TwistStamped (frame world): stamp, linear xyz, angular xyz."""
    return codec(TWIST_STAMPED)


def wrench_stamped() -> Codec:
    """WrenchStamped (frame world): stamp, force xyz, torque xyz."""
    return codec(WRENCH_STAMPED)


def payload_odometry() -> Codec:
    """Odometry of the payload (world -> payload): stamp, position, orientation xyzw, twist
    linear, twist angular."""
    return codec(ODOMETRY, WORLD_FRAME, PAYLOAD_FRAME)


def vehicle_odometry(vehicle: int) -> Codec:
    """Odometry of ``vehicle`` (world -> uav{i}/base_link), values as ``payload_odometry``."""
    return codec(ODOMETRY, WORLD_FRAME, vehicle_frame(vehicle))


def clock() -> Codec:
    """rosgraph_msgs/Clock: sec, nanosec."""
    return codec(CLOCK)
