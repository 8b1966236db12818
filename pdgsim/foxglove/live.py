"""The live view: a run served over Foxglove's WebSocket protocol while it flies.

:class:`LiveView` is a :class:`~pdgsim.files.log.MessageSink` of the run logger: every message the
MCAP file gets is published on a WebSocket server of the Foxglove SDK (``foxglove-sdk``, the
optional extra ``pdgsim[live]``) on the same topic, with the same JSON bytes, log time and
``jsonschema`` schema, so a Foxglove layout made for the file works live. Channels are advertised
when their first message is written, as in the file. The server's clock follows the simulation
time (``/pdg/state`` log times, the protocol's ``time`` capability).

A viewer that connects during the run sees the messages from then on, but two topics are latched
so that nothing written once is missed (a channel is advertised with its first message, so no
client can have subscribed to that one): a client subscribing to ``/pdg/scene`` first gets every
entity still standing (:class:`LatchedScene`: the reference path, the body, the funnel), and one
subscribing to ``/pdg/events`` gets the events so far (touchdown, fallback, end). The SDK's
callback only asks for a replay; the thread that logs does it, at its next message or while
:meth:`LiveView.linger` waits, so every publication comes from one thread. The server binds
127.0.0.1 only.

Each event reaches the first viewer of ``/pdg/events`` exactly once, whatever the timing. The SDK
sends a channel to a client as soon as it records the subscription and only then calls
``on_subscribe`` (which must also wait for the GIL), so an event logged live in between would reach
the viewer live and again in its replay. Events are therefore logged live only once a subscriber
has been announced by ``on_subscribe``; the callback notes, under the same lock, how many events
its replay owes. An event is either logged after the callback (live, not in the replay) or before
it (in the replay, not live). The SDK's Python API cannot send to a single client, so a replay goes
to every subscriber: a viewer already subscribed sees the events again when a second one subscribes.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from typing import Any

try:
    import foxglove
    from foxglove import Channel, Context, Schema
    from foxglove.websocket import Capability, ChannelView, Client, ServerListener
except ImportError as exc:  # the optional extra is not installed
    raise ImportError(f"the live view needs the Foxglove SDK: pip install 'pdgsim[live]' "
                      f"({exc})") from exc

#: Interface the server listens on.
HOST = "127.0.0.1"
#: The topics latched for late subscribers: the scene's standing entities, every event.
SCENE_TOPIC, EVENTS_TOPIC = "/pdg/scene", "/pdg/events"
_LATCHED = (SCENE_TOPIC, EVENTS_TOPIC)
#: The topic whose log times drive the server clock.
CLOCK_TOPIC = "/pdg/state"
#: Wall seconds :meth:`LiveView.close` gives the clients' send queues before it stops the server
#: (so a viewer gets the last messages, the end event among them).
DRAIN_S = 0.25
#: foxglove.SceneEntityDeletion types.
_DELETE_MATCHING_ID, _DELETE_ALL = 0, 1


class LatchedScene:
    """The entities a stream of ``foxglove.SceneUpdate`` messages has left standing.

    An entity stays until a later update replaces it (same ``id``) or deletes it (deletion type 0
    by id, type 1 all), as a Foxglove 3D panel keeps it.
    """

    def __init__(self) -> None:
        self._entities: dict[str, dict[str, Any]] = {}

    def update(self, message: dict[str, Any]) -> None:
        """Apply one SceneUpdate: deletions first, then the entities."""
        for deletion in message.get("deletions", []):
            if deletion.get("type") == _DELETE_ALL:
                self._entities.clear()
            elif deletion.get("type") == _DELETE_MATCHING_ID:
                self._entities.pop(str(deletion.get("id")), None)
        for entity in message.get("entities", []):
            self._entities[str(entity.get("id"))] = entity

    def snapshot(self) -> dict[str, Any] | None:
        """One SceneUpdate holding every standing entity, or None when there is none."""
        if not self._entities:
            return None
        return {"deletions": [], "entities": list(self._entities.values())}


class _ReplayOnSubscribe(ServerListener):
    """Tells the live view when a client subscribes to a latched topic or leaves it."""

    def __init__(self, view: LiveView) -> None:
        self._view = view

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        if channel.topic in _LATCHED:
            self._view._subscribed(channel.topic)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        if channel.topic in _LATCHED:
            self._view._unsubscribed(channel.topic)


class LiveView:
    """A Foxglove WebSocket server fed by the run logger (a ``MessageSink``).

    Parameters
    ----------
    port : int
        TCP port on 127.0.0.1; 0 picks a free one (:attr:`port` tells which).
    name : str
        Server name shown by the viewer (for example the controller, plant and seed).

    Raises
    ------
    OSError
        The port cannot be bound (in use, or not permitted).
    """

    def __init__(self, port: int, name: str = "pdgsim") -> None:
        self._context = Context()
        self._channels: dict[str, Channel] = {}
        self._scene = LatchedScene()
        self._events: list[tuple[int, bytes]] = []
        #: (topic, number of events owed) per subscription announced by the SDK, not yet served.
        self._replays: queue.SimpleQueue[tuple[str, int]] = queue.SimpleQueue()
        #: Subscribers the SDK has announced, per latched topic.
        self._subscribers = dict.fromkeys(_LATCHED, 0)
        #: Makes an event's publication and a subscription's bookkeeping atomic with each other.
        self._lock = threading.RLock()
        self._last_ns = 0
        self._closed = False
        try:
            self._server = foxglove.start_server(
                name=name, host=HOST, port=port, context=self._context,
                capabilities=[Capability.Time], server_listener=_ReplayOnSubscribe(self))
        except RuntimeError as exc:  # the SDK reports a bind failure as FoxgloveError
            raise OSError(f"cannot serve on {HOST}:{port} ({exc})") from None

    @property
    def port(self) -> int:
        """The bound port."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """The ``ws://`` address a viewer connects to."""
        return f"ws://{HOST}:{self.port}"

    def app_url(self) -> str | None:
        """A Foxglove web-app link that opens this server, or None once it is stopped."""
        return self._server.app_url()

    def message(self, topic: str, log_time_ns: int, data: bytes, schema: tuple[str, dict]) -> None:
        """Publish one logged message (the :class:`~pdgsim.files.log.MessageSink` hook)."""
        if self._closed:
            return
        with self._lock:
            self._replay_if_asked()
            channel = self._channels.get(topic) or self._advertise(topic, schema)
            self._last_ns = max(self._last_ns, log_time_ns)
            if topic == SCENE_TOPIC:
                self._scene.update(json.loads(data))
            elif topic == EVENTS_TOPIC:
                self._events.append((log_time_ns, data))
                if not self._subscribers[EVENTS_TOPIC]:
                    return  # a subscriber not yet announced gets it in its replay, only there
            channel.log(data, log_time=log_time_ns)
            if topic == CLOCK_TOPIC:
                self._server.broadcast_time(log_time_ns)

    def linger(self, seconds: float, poll_s: float = 0.05) -> None:
        """Keep serving for ``seconds`` of wall time (replaying the scene to new subscribers);
        Ctrl-C ends it early, quietly."""
        end = time.monotonic() + seconds
        try:
            while not self._closed and time.monotonic() < end:
                with self._lock:
                    self._replay_if_asked()
                time.sleep(min(poll_s, max(0.0, end - time.monotonic())))
        except KeyboardInterrupt:
            pass

    def close(self) -> None:
        """Let the last messages go out, unadvertise the channels and stop the server
        (idempotent)."""
        if self._closed:
            return
        try:
            if self._channels:
                self.linger(DRAIN_S)  # still serving the replays asked for meanwhile
        finally:
            self._closed = True
            try:
                for channel in self._channels.values():
                    channel.close()
            finally:
                self._server.stop()

    def __enter__(self) -> LiveView:  # noqa: PYI034
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _subscribed(self, topic: str) -> None:
        """A client subscribed to a latched topic (the SDK's thread): ask for its replay, owing
        it the events logged so far; the events after it go out live."""
        with self._lock:
            self._replays.put((topic, len(self._events)))
            self._subscribers[topic] += 1

    def _unsubscribed(self, topic: str) -> None:
        with self._lock:
            self._subscribers[topic] = max(0, self._subscribers[topic] - 1)

    def _replay_if_asked(self) -> None:
        """Publish the latched topics a client subscribed to since the last call: the standing
        scene (at the latest log time) and the events its subscription is owed (at their own).
        Called with the lock held."""
        asked: dict[str, int] = {}
        while not self._replays.empty():
            topic, owed = self._replays.get_nowait()
            asked[topic] = max(owed, asked.get(topic, 0))
        if SCENE_TOPIC in asked and (snapshot := self._scene.snapshot()) is not None:
            self._channels[SCENE_TOPIC].log(json.dumps(snapshot, separators=(",", ":")).encode(),
                                            log_time=self._last_ns)
        for log_time_ns, data in self._events[:asked.get(EVENTS_TOPIC, 0)]:
            self._channels[EVENTS_TOPIC].log(data, log_time=log_time_ns)

    def _advertise(self, topic: str, schema: tuple[str, dict]) -> Channel:
        name, body = schema
        channel = Channel(topic, message_encoding="json", context=self._context,
                          schema=Schema(name=name, encoding="jsonschema",
                                        data=json.dumps(body).encode()))
        self._channels[topic] = channel
        return channel
