"""Live view: the run's messages served to Foxglove over its WebSocket protocol as they are
written.

``LiveView`` is a second sink of ``RunBagWriter``'s stream (``RunBagWriter.add_sink``): every
message the bag gets, whatever writes it (the embedded runner, the recorder node, replay), goes
out as the same CDR bytes on a channel of its topic (schema encoding ``ros2msg``, the type's
definition as the bag's MCAP schema holds it; message encoding ``cdr``; log time the bag time).
The server is the ``foxglove-sdk`` one (``foxglove.start_server``), bound to ``LIVE_HOST`` only;
Foxglove opens it as "Foxglove WebSocket" at ``ws://127.0.0.1:<port>``.

Every topic the writer has is advertised when the view starts, each later one when the writer
gets it (a recorder discovering it), so a client that subscribes before the run gets every
message. Cost: with no client subscribed a message costs a dictionary look-up and a set test; a
subscribed channel's message is copied once into the server's queue, which sends it from its
own threads and, for a slow client, drops the oldest beyond ``backlog`` messages instead of
slowing the run. The last message of each of ``latched_topics`` (transient-local topics in the
graph, sent once) is sent again to a client that subscribes later.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, cast

from nsb_transport.bag import scene

if TYPE_CHECKING:  # foxglove is imported when a view starts: importing this module stays light
    from foxglove import Channel
    from foxglove.websocket import ChannelView, Client, ServerListener
    from rosbags.typesys.store import Typestore

    from nsb_transport.bag.writer import SinkChannel

LIVE_HOST = "127.0.0.1"  # loopback only: the run is not served to the network
LIVE_PORT = 8765  # Foxglove's default WebSocket port
LIVE_BACKLOG = 4096  # messages queued per client before the oldest are dropped
# The graph's transient-local topics (/tf_static, /scene): each sent once or seldom in a run.
LATCHED_TOPICS = tuple(topic for topic, (_, latched) in scene.TOPICS.items() if latched)
# Kept serving this long after the last message when a client is subscribed [s]: the server
# sends from its own queue, and stopping it drops what is still there.
LINGER_S = 0.5
SERVER_NAME = "nsb_transport"


class LiveViewError(OSError):
    """The live view's server cannot start (port in use, bad port)."""


class LiveView:
    """A Foxglove WebSocket server on ``host``:``port`` (0: a free port, see ``port``) serving
    the messages handed to ``write_many``; types are looked up in ``typestore``. Use as a
    context manager or call ``close``."""

    def __init__(
        self,
        typestore: Typestore,
        port: int = LIVE_PORT,
        *,
        host: str = LIVE_HOST,
        backlog: int = LIVE_BACKLOG,
        latched_topics: Sequence[str] = LATCHED_TOPICS,
    ) -> None:
        import foxglove

        if not 0 <= int(port) <= 65535:
            raise LiveViewError(f"live view port must be in 0..65535, got {port}")
        self._foxglove = foxglove
        self.store = typestore
        self._context = foxglove.Context()  # its own: nothing else logs into this server
        self._channels: dict[str, tuple[Channel, int]] = {}  # topic -> (foxglove channel, id)
        self._subscribed: set[int] = set()  # channel ids with a subscribed client
        self._clients: dict[int, set[int]] = {}  # channel id -> ids of its subscribed clients
        self._latched = frozenset(latched_topics)
        self._latched_ids: set[int] = set()
        self._last: dict[int, tuple[int, bytes]] = {}  # latched channel id -> (time [ns], data)
        self._lock = threading.Lock()  # the server calls the listener from its own threads
        self._first_subscriber = threading.Event()
        try:
            self._server = foxglove.start_server(
                name=SERVER_NAME,
                host=host,
                port=int(port),
                context=self._context,
                # The server calls the listener methods the object has (the Protocol has them all).
                server_listener=cast("ServerListener", self),
                message_backlog_size=backlog,
            )
        except RuntimeError as exc:
            raise LiveViewError(f"live view: cannot serve on {host}:{port}: {exc}") from exc
        self.host = host

    @property
    def port(self) -> int:
        """The TCP port the server listens on."""
        return self._server.port

    @property
    def url(self) -> str:
        """The WebSocket address to open in Foxglove."""
        return f"ws://{self.host}:{self.port}"

    def wait_for_subscriber(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` [s] until a client subscribes a channel; whether one has."""
        return self._first_subscriber.wait(timeout_s)

    # -- the sink ---------------------------------------------------------------------------

    def write_many(self, channels: Sequence[SinkChannel], times_ns: Sequence[int], datas: Sequence) -> None:
        """Serve one message per (channel, time [ns], CDR data); each channel has ``topic`` and
        ``typename`` (``RunBagWriter``'s sink protocol)."""
        live, subscribed = self._channels, self._subscribed
        for channel, time_ns, data in zip(channels, times_ns, datas, strict=True):
            entry = live.get(channel.topic)
            if entry is None:
                entry = self._advertise(channel.topic, channel.typename)
            fox, channel_id = entry
            if channel_id in subscribed:
                fox.log(bytes(data), log_time=time_ns)
            if channel_id in self._latched_ids:
                self._last[channel_id] = (time_ns, bytes(data))

    def advertise(self, channel: SinkChannel) -> None:
        """Offer ``channel`` (``topic``, ``typename``) to the clients before its first message."""
        if channel.topic not in self._channels:
            self._advertise(channel.topic, channel.typename)

    def _advertise(self, topic: str, typename: str) -> tuple[Channel, int]:
        foxglove = self._foxglove
        msgdef, _ = self.store.generate_msgdef(typename, ros_version=2)
        schema = foxglove.Schema(name=typename, encoding="ros2msg", data=msgdef.encode())
        fox = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self._context)
        entry = self._channels[topic] = (fox, fox.id())
        if topic in self._latched:
            self._latched_ids.add(entry[1])
        return entry

    # -- foxglove.websocket.ServerListener ------------------------------------------------------

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        """A client subscribed ``channel``: send it on; a latched topic's last message again."""
        with self._lock:
            self._clients.setdefault(channel.id, set()).add(client.id)
            self._subscribed.add(channel.id)
        self._first_subscriber.set()
        last = self._last.get(channel.id)
        if last is not None:
            self._channels[channel.topic][0].log(last[1], log_time=last[0])

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        """A client unsubscribed (or left): stop copying when nobody else is subscribed."""
        with self._lock:
            clients = self._clients.get(channel.id, set())
            clients.discard(client.id)
            if not clients:
                self._subscribed.discard(channel.id)

    def close(self) -> None:
        """Stop the server (clients are disconnected), ``LINGER_S`` after the last message if
        a client is subscribed."""
        if self._subscribed:
            time.sleep(LINGER_S)
        self._server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
