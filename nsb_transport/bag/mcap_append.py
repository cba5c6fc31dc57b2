"""Appending message records to the open chunk of rosbags' MCAP storage writer, cheaply, and
its chunk compression level.

rosbags' ``McapWriter.write`` builds every message record in a fresh ``BytesIO`` with seven
small writes (~5-10 us a message); a run writes ~1200 messages per simulated second, so that is
a tenth of the embedded runner's time. ``MessageAppender`` appends the same bytes with one
``struct`` call and keeps the same bookkeeping (message time bounds of the file and the chunk,
per-channel statistics, chunk message index, chunk closing at 1 MiB), so the file is
byte-identical (tested). It relies on the pinned rosbags (``SUPPORTED_ROSBAGS``); with any other
version, or another storage plugin, it hands every message to the storage's own ``write``.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from importlib.metadata import version
from typing import Any

from backports import zstd
from rosbags.interfaces import Connection
from rosbags.rosbag2.storage_mcap import McapWriter

SUPPORTED_ROSBAGS = ("0.11.9",)
MESSAGE_OPCODE = 0x05
CHUNK_SIZE_BYTES = 2**20  # McapWriter closes a chunk once it has grown past this
# MCAP message record: opcode, record length, channel id, sequence, log time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS_BYTES = _MESSAGE_HEAD.size - 9  # the record length excludes opcode and length
# A rosbags storage writer (``Writer.storage``): an McapWriter where ``appender_supported``.
Storage = Any


def appender_supported(storage: Storage) -> bool:
    """Whether ``storage`` is the MCAP writer of a rosbags version whose internals we mirror."""
    return isinstance(storage, McapWriter) and version("rosbags") in SUPPORTED_ROSBAGS


def set_zstd_level(storage: Storage, level: int) -> None:
    """Compress ``storage``'s chunks at zstd ``level`` (rosbags uses the library default, 3).
    Level 1 is ~2.4x faster on our messages for a 1 % larger file; any reader decodes either.
    Ignored where ``appender_supported`` is false or the storage does not compress."""
    if appender_supported(storage) and storage.compression == "zstd":
        storage.compressor = functools.partial(zstd.compress, level=level)


class MessageAppender:
    """Writes serialised messages into ``storage`` (a rosbags storage writer) as its own
    ``write(connection, timestamp, data)`` would, by the shorter path when supported."""

    __slots__ = ("_fast", "storage")

    def __init__(self, storage: Storage) -> None:
        self.storage = storage
        self._fast = appender_supported(storage)

    def write(self, connection: Connection, timestamp_ns: int, data: bytes | bytearray | memoryview) -> None:
        """Append one message of ``connection`` at log and publish time ``timestamp_ns`` [ns]."""
        self.write_many((connection,), (timestamp_ns,), (data,))

    def write_many(self, connections: Sequence, timestamps_ns: Sequence[int], datas: Sequence) -> None:
        """Append one message per connection, in order, at its log and publish time [ns]; the
        same file as one ``write`` each (a chunk still closes after the message that overfills
        it)."""
        storage = self.storage
        if not self._fast:
            for connection, timestamp_ns, data in zip(connections, timestamps_ns, datas, strict=True):
                storage.write(connection, timestamp_ns, data)
            return
        storage.message_start_time = min(storage.message_start_time, *timestamps_ns)
        storage.message_end_time = max(storage.message_end_time, *timestamps_ns)
        stats = storage.channel_stats
        chunk = None
        parts: list = []
        for connection, timestamp_ns, data in zip(connections, timestamps_ns, datas, strict=True):
            if chunk is None:
                chunk = storage.chunk
                offset = chunk.bio.tell()
            if timestamp_ns < chunk.message_start_time:
                chunk.message_start_time = timestamp_ns
            if timestamp_ns > chunk.message_end_time:
                chunk.message_end_time = timestamp_ns
            cid = connection.id
            stats[cid] += 1
            chunk.msgs[cid].append((timestamp_ns, offset))
            size = _MESSAGE_FIELDS_BYTES + len(data)
            parts += (_MESSAGE_HEAD.pack(MESSAGE_OPCODE, size, cid, 0, timestamp_ns, timestamp_ns), data)
            offset += 9 + size
            if offset > CHUNK_SIZE_BYTES:
                chunk.bio.write(b"".join(parts))
                parts.clear()
                storage.close_chunk()
                chunk = None
        if parts:
            assert chunk is not None  # parts are cleared with the chunk they were for
            chunk.bio.write(b"".join(parts))
