"""``nsb-transport replay --live RUN_DIR``: an old run served to Foxglove as it ran.

The bag's messages go to a ``LiveView`` in log-time order, message k at
``start + (log_time_k - log_time_0) / rate`` on the monotonic clock (lateness never
accumulates), once a client has subscribed (or ``wait_s`` has passed). Types come from the
bag's own schemas where the project's type store lacks them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple, TextIO

from nsb_transport.live import LIVE_PORT, LiveView


class _Topic(NamedTuple):
    topic: str
    typename: str


def serve_bag(
    bag_dir: Path,
    topics: Iterable[str],
    *,
    port: int = LIVE_PORT,
    rate: float = 1.0,
    loop: bool = False,
    wait_s: float = math.inf,
    stream: TextIO | None = None,
) -> dict[str, int]:
    """Serve ``topics`` of the bag ``bag_dir`` on ``port`` at ``rate`` times real time (one pass,
    or with ``loop`` until KeyboardInterrupt); the URL goes to ``stream``. Messages served per
    topic. LiveViewError if the port cannot be served."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_types_from_msg

    from nsb_transport.bag.types import make_typestore

    wanted = set(topics)
    store = make_typestore()
    counts = dict.fromkeys(sorted(wanted), 0)
    with Reader(bag_dir) as reader:
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection in connections:
            if connection.msgtype not in store.fielddefs:
                store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        with LiveView(store, port) as live:
            for connection in connections:
                live.advertise(_Topic(connection.topic, connection.msgtype))
            if stream is not None:
                stream.write(f"live view: {live.url} (Foxglove: Open connection > Foxglove WebSocket)\n")
                stream.flush()
            live.wait_for_subscriber(wait_s)
            while True:
                start_wall, first_ns = None, 0
                for connection, time_ns, raw in reader.messages(connections=connections):
                    if start_wall is None:
                        start_wall, first_ns = time.monotonic(), time_ns
                    delay = start_wall + (time_ns - first_ns) * 1e-9 / rate - time.monotonic()
                    if delay > 0.0:
                        time.sleep(delay)
                    live.write_many((_Topic(connection.topic, connection.msgtype),), (time_ns,), (raw,))
                    counts[connection.topic] += 1
                if not loop:
                    return counts
