"""Fixed-size messages of the node graph as CDR bytes, without rclpy message objects.

Building an rclpy message costs ~40-110 us and ``publish(msg)`` ~30 us; a ``FixedLayout`` of the
bag layer packs the same message into a CDR template in ~2 us and ``publish(bytes)`` costs ~4 us.
Raw subscriptions (``raw=True``) hand over the bytes, read here with one ``struct`` call. A
message whose size or byte order differs from the template (another frame id, a big-endian
writer) is deserialised by rclpy instead, so any publisher of the type is understood. The
project's messages carry the run id and the vehicle ones the vehicle kind: a codec knows the
ones it expects and a message with another run id raises ``ForeignRunError`` (another kind, or
another number of commands: ``ValueError``).

Every value crosses as the float64 (or integer) it was packed from: the graph's nodes get the
very numbers of the embedded loop.
"""

from __future__ import annotations

import functools
import operator
import struct
from collections.abc import Sequence

from rclpy.serialization import deserialize_message

from nsb_ros.run_id import ForeignRunError
from nsb_transport.bag.types import (
    ACTUATOR_COMMAND,
    CABLE_FORCE,
    CLOCK,
    ODOMETRY,
    TWIST_STAMPED,
    VEHICLE_STATE,
    WRENCH_STAMPED,
    FixedLayout,
    default_typestore,
    fixed_paths,
)
from nsb_transport.bag.writer import PAYLOAD_FRAME, WORLD_FRAME, message_template, vehicle_frame
from nsb_transport.vehicles.registry import vehicle_kind

NS_PER_S = 1_000_000_000


class Codec:
    """Bytes <-> values of one fixed-layout message type with given frame ids.

    ``pack(values)`` takes one value per path of ``fixed_paths(typename, command_size)``
    (stamp sec and nanosec first), ``unpack(data)`` returns them as a tuple in the same order;
    ``msg_class`` is the rclpy class (for subscriptions and the fallback deserialisation). The
    template's strings: frame ids, ``run_id`` (project types), ``kind`` (vehicle types)."""

    def __init__(
        self,
        typename: str,
        msg_class: type,
        frame_id: str = WORLD_FRAME,
        child_frame_id: str | None = None,
        *,
        run_id: str = "",
        kind: str | None = None,
        command_size: int = 0,
    ) -> None:
        store = default_typestore()
        template = message_template(
            store, typename, frame_id, child_frame_id, run_id=run_id, kind=kind, command_size=command_size
        )
        self.typename = typename
        self.msg_class = msg_class
        self.run_id = run_id
        self.kind = getattr(template, "kind", None)
        self.checks_run = hasattr(template, "run_id")
        self.paths = fixed_paths(typename, command_size)
        self.layout = FixedLayout(store, typename, template, self.paths)
        self.size = self.layout.size
        self._strings = tuple((offset, offset + len(data), data) for offset, data in self.layout.strings)
        # One struct for every path, padding between them: the fields' offsets grow with the paths.
        fmt, pos = "<", 0
        for offset, code in self.layout.fields:  # (offset in the message, struct code) per path
            if offset < pos:
                raise ValueError(f"{typename}: paths not in byte order at offset {offset}")
            fmt += "x" * (offset - pos) + code
            pos = offset + struct.calcsize("<" + code)
        self._reader = struct.Struct(fmt)

    def pack(self, values: Sequence[float | int]) -> bytes:
        """Serialised message with ``values`` (one per path, in order)."""
        return bytes(self.layout.pack(values))

    def unpack(self, data: bytes) -> tuple:
        """The path values of a serialised message of this type."""
        size = len(data)
        if (
            data[1] == 1  # little-endian CDR of the template's layout and strings
            and size == self.size  # every type here ends in an 8-byte field: no DDS padding
            and all(data[a:b] == text for a, b, text in self._strings)
        ):
            return self._reader.unpack_from(data)
        msg = deserialize_message(data, self.msg_class)
        if self.checks_run and msg.run_id != self.run_id:
            raise ForeignRunError(msg.run_id, self.run_id, what=f"a {self.typename.rsplit('/', 1)[-1]}")
        if self.kind is not None and msg.kind != self.kind:
            raise ValueError(f"a {self.typename} of a {msg.kind!r}, not of the {self.kind!r} expected")
        if self.typename == ACTUATOR_COMMAND and len(msg.command) != len(self.paths) - 2:
            size = len(self.paths) - 2
            raise ValueError(f"an ActuatorCommand of {len(msg.command)} commands, not a {self.kind}'s {size}")
        return tuple(_value(msg, path) for path in self.paths)


def _value(msg: object, path: str) -> float | int:
    """The value at a packed path of a message (``command[2]``: an array entry)."""
    if path.endswith("]"):
        name, index = path[:-1].split("[")
        return operator.attrgetter(name)(msg)[int(index)]
    return operator.attrgetter(path)(msg)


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
    from nsb_transport_msgs.msg import ActuatorCommand, CableForce, VehicleState
    from rosgraph_msgs.msg import Clock

    return {
        VEHICLE_STATE: VehicleState,
        ACTUATOR_COMMAND: ActuatorCommand,
        CABLE_FORCE: CableForce,
        TWIST_STAMPED: TwistStamped,
        WRENCH_STAMPED: WrenchStamped,
        ODOMETRY: Odometry,
        CLOCK: Clock,
    }


@functools.cache
def codec(
    typename: str,
    frame_id: str = WORLD_FRAME,
    child_frame_id: str | None = None,
    run_id: str = "",
    kind: str | None = None,
    command_size: int = 0,
) -> Codec:
    """The (cached) codec of ``typename`` with these frame ids, run id, kind and commands."""
    return Codec(
        typename, _classes()[typename], frame_id, child_frame_id,
        run_id=run_id, kind=kind, command_size=command_size,
    )  # fmt: skip


# The graph's fixed-size messages. Value order: stamp (sec, nanosec), then the fields of
# ``nsb_transport.bag.types.fixed_fields`` (quaternions x, y, z, w as ROS orders them).
def vehicle_state(kind: str, run_id: str = "") -> Codec:
    """VehicleState of a ``kind`` vehicle of run ``run_id`` (frame world): stamp, position,
    velocity, orientation xyzw, body rates, rotor speed, flaps a1, b1, roll, pitch, yaw."""
    return codec(VEHICLE_STATE, run_id=run_id, kind=kind)


def actuator_command(vehicle: int, kind: str, run_id: str = "") -> Codec:
    """ActuatorCommand of ``vehicle`` (from 1, frame uav{i}/base_link), a ``kind``, of run
    ``run_id``: stamp, the kind's ``command_size`` commands."""
    size = vehicle_kind(kind).command_size
    return codec(ACTUATOR_COMMAND, vehicle_frame(vehicle), run_id=run_id, kind=kind, command_size=size)


def cable_force(run_id: str = "") -> Codec:
    """CableForce (frame world) of run ``run_id``: stamp, force xyz [N], norm, filtered norm [N]."""
    return codec(CABLE_FORCE, run_id=run_id)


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
