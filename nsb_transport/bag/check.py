"""Checking a run's bag record by record, and rebuilding one whose writer was killed.

``check_bag(bag_dir)`` walks the MCAP file from its magic to its footer without trusting its
index: every record must fit in the file, every chunk must decompress to its stated size and
match its CRC-32 (a chunk written with CRC 0, as rosbags does, is counted as unchecked), the
summary and footer must be there, and metadata.yaml must exist and count the messages the chunks
index. ``BagCheck.damage`` says in words what is wrong, empty for a sound bag.

``recover_bag(bag_dir)`` rebuilds a bag from the chunks that are whole (a writer killed with -9
leaves the chunks it had flushed, no index, summary, footer or metadata.yaml): the messages of
those chunks are written again, in file order, into a new bag of the same layout (channels,
QoS, type hashes), which then replaces the old file and gets a metadata.yaml with
``nsb_transport.complete: 'false'`` and ``nsb_transport.recovered`` (what was damaged).
"""

from __future__ import annotations

import re
import shutil
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from backports import zstd
from rosbags.rosbag2.metadata import parse_qos

from nsb_transport.bag.types import BagError
from nsb_transport.bag.writer import VEHICLES_KEY, RunBagWriter

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, OP_FOOTER = 0x03, 0x04, 0x05, 0x06, 0x07, 0x02
RECOVERED_KEY = "nsb_transport.recovered"
_WRITER_VEHICLES = 64  # vehicle slots of the rebuilding writer: any fleet's topics fit
_HEAD = struct.Struct("<BQ")  # record opcode and length
_CHUNK_HEAD = struct.Struct("<QQQI")  # start and end time, uncompressed size, CRC
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log and publish time
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's: 20x faster on big metadata
_DECOMPRESS: dict[str, Callable[[bytes], bytes]] = {"": lambda data: data, "zstd": zstd.decompress}


@dataclass
class BagCheck:
    """What ``check_bag`` found: ``damage`` (one sentence each; empty: sound), chunks read
    whole, those of them whose CRC was checked, and messages those chunks index."""

    path: Path
    damage: list[str] = field(default_factory=list)
    chunks: int = 0
    crc_checked: int = 0
    messages: int = 0
    finished: bool = False  # summary and footer present


@dataclass
class Channel:
    """An MCAP channel: topic, schema name (the message type) and definition, metadata."""

    topic: str
    typename: str
    metadata: dict[str, str]


def mcap_file(bag_dir: Path) -> Path:
    """The MCAP file of ``bag_dir`` (BagError if there is none)."""
    files = sorted(Path(bag_dir).glob("*.mcap"))
    if not files:
        raise BagError(f"no MCAP file in {bag_dir}")
    return files[0]


def _string(data: bytes | memoryview, at: int) -> tuple[str, int]:
    size = _U32.unpack_from(data, at)[0]
    return bytes(data[at + 4 : at + 4 + size]).decode(), at + 4 + size


def _channel(record: memoryview, schemas: dict[int, str]) -> tuple[int, Channel]:
    channel_id, schema_id = struct.unpack_from("<HH", record)
    topic, at = _string(record, 4)
    _, at = _string(record, at)  # message encoding (cdr)
    end = at + 4 + _U32.unpack_from(record, at)[0]
    at += 4
    metadata = {}
    while at < end:
        key, at = _string(record, at)
        metadata[key], at = _string(record, at)
    return channel_id, Channel(topic, schemas.get(schema_id, "?"), metadata)


class _Scan:
    """One pass over an MCAP file; ``records(inner)`` yields (opcode, record body) of the records
    outside chunks, and with ``inner`` of those inside every whole chunk, noting damage on the
    way."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data = memoryview(path.read_bytes())
        self.check = BagCheck(path.parent)
        self.indexed_messages = 0

    def records(self, inner: bool) -> Iterator[tuple[int, memoryview]]:
        data, check = self.data, self.check
        if bytes(data[:8]) != MAGIC:
            check.damage.append(f"{self.path.name} is not an MCAP file (no magic at its start)")
            return
        at, chunk = 8, 0
        while at < len(data):
            if at + _HEAD.size > len(data):
                check.damage.append(self._truncated(at))
                return
            op, size = _HEAD.unpack_from(data, at)
            body_at = at + _HEAD.size
            if body_at + size > len(data):
                check.damage.append(self._truncated(at))
                return
            body = data[body_at : body_at + size]
            if op == OP_CHUNK:
                chunk += 1
                records = self._chunk(body, chunk, at)
                if records is not None:
                    check.chunks += 1
                    if inner:
                        yield from self._inner(records)
            else:
                if op == OP_MESSAGE_INDEX:
                    self.indexed_messages += _U32.unpack_from(body, 2)[0] // 16
                yield op, body
            at = body_at + size
            if op == OP_FOOTER:
                check.finished = bytes(data[at : at + 8]) == MAGIC
                if not check.finished:
                    check.damage.append(f"{self.path.name}: no closing magic after the footer")
                return
        check.damage.append(self._truncated(at))

    def _truncated(self, at: int) -> str:
        where = f"inside the record at byte {at}" if at < len(self.data) else "after its last whole record"
        return (
            f"{self.path.name} ends at byte {len(self.data)} {where}: no summary, index or footer "
            "(the writer stopped before closing the bag, e.g. killed)"
        )

    def _chunk(self, body: memoryview, k: int, at: int) -> memoryview | None:
        """The records of chunk ``k`` (at file offset ``at``), or None (damage noted)."""
        start_ns, end_ns, size, crc = _CHUNK_HEAD.unpack_from(body)
        where = f"chunk {k} at byte {at} (messages {start_ns / 1e9:.3f}..{end_ns / 1e9:.3f} s)"
        try:
            compression, pos = _string(body, _CHUNK_HEAD.size)
            records = _DECOMPRESS[compression](
                bytes(body[pos + 8 : pos + 8 + _U64.unpack_from(body, pos)[0]])
            )
        except (KeyError, UnicodeDecodeError, struct.error, zstd.ZstdError) as exc:
            self.check.damage.append(f"{where}: cannot be decompressed ({exc})")
            return None
        if len(records) != size:
            self.check.damage.append(f"{where}: {len(records)} bytes decompressed, {size} stated")
            return None
        if crc:
            if zlib.crc32(records) != crc:
                self.check.damage.append(f"{where}: CRC mismatch (its bytes changed after writing)")
                return None
            self.check.crc_checked += 1
        return memoryview(records)

    def _inner(self, records: memoryview) -> Iterator[tuple[int, memoryview]]:
        at = 0
        while at + _HEAD.size <= len(records):
            op, size = _HEAD.unpack_from(records, at)
            yield op, records[at + _HEAD.size : at + _HEAD.size + size]
            at += _HEAD.size + size


def check_bag(bag_dir: Path | str) -> BagCheck:
    """Check the bag in ``bag_dir`` (see the module docstring); BagError if it has no MCAP file."""
    scan = _Scan(mcap_file(Path(bag_dir)))
    for _ in scan.records(inner=False):
        pass
    check = scan.check
    check.messages = scan.indexed_messages
    meta = Path(bag_dir) / "metadata.yaml"
    if not meta.is_file():
        check.damage.append("metadata.yaml is missing (the writer did not close the bag)")
        return check
    try:
        info = yaml.load(meta.read_text(), Loader=_YAML_LOADER)["rosbag2_bagfile_information"]
        count = int(info["message_count"])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        check.damage.append(f"metadata.yaml is unreadable ({type(exc).__name__}: {exc})")
        return check
    if check.finished and count != check.messages:
        check.damage.append(f"metadata.yaml counts {count} messages, the chunks index {check.messages}")
    return check


@dataclass
class Recovery:
    """What ``recover_bag`` did: the damage it found, messages and topics written back."""

    damage: list[str]
    messages: int
    topics: int


def recover_bag(bag_dir: Path | str) -> Recovery:
    """Rebuild the bag in ``bag_dir`` from its whole chunks (module docstring); a sound bag is
    left as it is (``damage`` empty). BagError if it has no MCAP file or nothing to recover."""
    bag_dir = Path(bag_dir)
    if not check_bag(bag_dir).damage:
        return Recovery([], 0, 0)
    old = mcap_file(bag_dir)
    scan = _Scan(old)
    work = bag_dir.parent / f".{bag_dir.name}.recovering"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    writer = None
    written = 0
    try:
        for op, body in scan.records(inner=True):
            if op == OP_SCHEMA:
                schemas[_U16.unpack_from(body)[0]] = _string(body, 2)[0]
            elif op == OP_CHANNEL:
                channel_id, channel = _channel(body, schemas)
                if channel_id in channels:
                    continue  # the summary section repeats the channels
                channels[channel_id] = channel
                writer = writer or RunBagWriter(work / bag_dir.name, _WRITER_VEHICLES).open()
                qos = parse_qos(channel.metadata.get("offered_qos_profiles", "[]"))
                writer.declare_topic(channel.topic, channel.typename, qos)
            elif op == OP_MESSAGE and writer is not None:
                channel_id, _, log_ns, _ = _MESSAGE_HEAD.unpack_from(body)
                known = channels.get(channel_id)
                if known is not None:
                    writer.write_serialized(log_ns, known.topic, known.typename, body[_MESSAGE_HEAD.size :])
                    written += 1
        if not written:
            raise BagError(
                f"bag {bag_dir}: no whole chunk with messages to recover ({'; '.join(scan.check.damage)})"
            )
        assert writer is not None  # it wrote the messages
        vehicles = [int(m.group(1)) for c in channels.values() if (m := re.match(r"/uav(\d+)/", c.topic))]
        writer.set_custom_data(VEHICLES_KEY, str(max(vehicles, default=1)))
        writer.set_custom_data(RECOVERED_KEY, "; ".join(scan.check.damage))
        writer.close(complete=False)
        new = work / bag_dir.name
        new_file = mcap_file(new)
        new_file.replace(bag_dir / new_file.name)
        if old.name != new_file.name:
            old.unlink()
        (new / "metadata.yaml").replace(bag_dir / "metadata.yaml")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return Recovery(scan.check.damage, written, len(channels))
