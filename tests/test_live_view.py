"""Live view (``pdgsim run --live``): a Foxglove WebSocket client receives the run as the MCAP
file has it, the scene is latched for late subscribers, and the flag's failure paths exit 2."""

from __future__ import annotations

import asyncio
import json
import os
import selectors
import socket
import struct
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import foxglove  # noqa: F401 - the test extra (foxglove-sdk): a failure, never a skip
import numpy as np
import pytest
import websockets
from mcap.reader import make_reader

from pdgsim.cli import main
from pdgsim.config.scenario import load_scenario
from pdgsim.files.log import RunLogger
from pdgsim.files.planfile import save_plan
from pdgsim.foxglove import live as live_module
from pdgsim.foxglove.live import LatchedScene, LiveView
from tests.conftest import ROOT, SCENARIOS
from tests.test_runner import hand_plan

THESIS = str(SCENARIOS / "thesis.toml")
#: The SDK speaks ``foxglove.sdk.v1``, the same protocol as the older ``foxglove.websocket.v1``.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01
#: foxglove-sdk 0.30 can answer a subscribe sent within milliseconds of the channel's advertise
#: with "Unknown channel ID" (it advertises before it records the channel for the client): the
#: client then subscribes again a little later, as often as this.
RESUBSCRIBE_TRIES, RESUBSCRIBE_DELAY_S = 5, 0.05


@dataclass
class Received:
    """What a client saw: serverInfo, advertised channels by id, and the messages per topic."""

    subprotocol: str | None = None
    server_info: dict = field(default_factory=dict)
    channels: dict[int, dict] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    bad_subscription_ids: int = 0

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, []))

    def by_topic(self) -> dict[str, dict]:
        return {c["topic"]: {k: v for k, v in c.items() if k != "unadvertised"}
                for c in self.channels.values()}


async def watch(url: str, seconds: float, topics: set[str] | None = None,
                until: str | None = None) -> Received:
    """Connect, subscribe to every advertised channel (or ``topics``) and record messages until the
    server closes the connection, ``seconds`` pass, or a message arrives on ``until``."""
    got = Received()
    sub_topic: dict[int, str] = {}
    tries: dict[int, int] = {}

    async def subscribe(ws, channel_ids: list[int]) -> None:
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 100 + cid, "channelId": cid} for cid in channel_ids]}))
    try:
        async with asyncio.timeout(seconds):
            async with websockets.connect(url, subprotocols=SUBPROTOCOLS) as ws:
                got.subprotocol = ws.subprotocol
                async for frame in ws:
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg["op"] == "serverInfo":
                            got.server_info = msg
                        elif msg["op"] == "advertise":
                            new = [c for c in msg["channels"]
                                   if topics is None or c["topic"] in topics]
                            for c in new:
                                got.channels[c["id"]] = c
                                sub_topic[100 + c["id"]] = c["topic"]
                            if new:
                                await subscribe(ws, [c["id"] for c in new])
                        elif msg["op"] == "unadvertise":
                            for cid in msg["channelIds"]:
                                got.channels.get(cid, {})["unadvertised"] = True
                        elif (msg["op"] == "status"
                              and msg["message"].startswith("Unknown channel ID: ")):
                            cid = int(msg["message"].rsplit(" ", 1)[1])
                            tries[cid] = tries.get(cid, 0) + 1
                            still = cid in got.channels and "unadvertised" not in got.channels[cid]
                            if still and tries[cid] <= RESUBSCRIBE_TRIES:
                                await asyncio.sleep(RESUBSCRIBE_DELAY_S)
                                await subscribe(ws, [cid])
                    elif frame[0] == MESSAGE_DATA:
                        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                        if sub_id not in sub_topic:
                            got.bad_subscription_ids += 1
                            continue
                        topic = sub_topic[sub_id]
                        got.messages.setdefault(topic, []).append((log_time, bytes(frame[13:])))
                        if topic == until:
                            break
    except TimeoutError:
        pass
    except websockets.ConnectionClosed:  # the server stopped: the end of the run
        pass
    return got


def mcap_channels(path: Path) -> tuple[dict[str, tuple[str, str]], dict[str, set[bytes]]]:
    """topic → (schema name, schema text) and topic → message payloads of a run log."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: (summary.schemas[c.schema_id].name,
                             summary.schemas[c.schema_id].data.decode())
                   for c in summary.channels.values()}
        payloads: dict[str, set[bytes]] = {}
        for _, channel, message in reader.iter_messages():
            payloads.setdefault(channel.topic, set()).add(message.data)
    return schemas, payloads


def read_line(stream, seconds: float) -> str:
    """One line of a subprocess pipe, or AssertionError after ``seconds``."""
    sel = selectors.DefaultSelector()
    sel.register(stream, selectors.EVENT_READ)
    assert sel.select(seconds), f"no output within {seconds} s"
    return stream.readline()


@pytest.fixture(scope="module")
def short_plan(tmp_path_factory) -> Path:
    """A 3 s hand-made plan (flown open loop it misses the target: exit 1)."""
    path = tmp_path_factory.mktemp("live") / "short.npz"
    save_plan(hand_plan(load_scenario(THESIS), t_f=3.0), path)
    return path


def run_args(plan: Path, out: Path, *extra: str) -> list[str]:
    return ["run", THESIS, "--controller", "open-loop", "--plant", "analytic", "--plan", str(plan),
            "--out", str(out), *extra]


def test_a_live_run_is_received_with_the_topics_schemas_and_bytes_of_its_mcap(
        short_plan, tmp_path) -> None:
    out = tmp_path / "live.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-m", "pdgsim",
           *run_args(short_plan, out, "--live", "--port", "0", "--realtime", "--live-linger", "1")]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = read_line(proc.stdout, 60.0)
        assert line.startswith("live: serving on ws://127.0.0.1:"), line
        url = line.split()[3]
        got = asyncio.run(watch(url, 60.0))
        rest, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err  # the hand plan misses the target; the run itself is fine
    assert "log:" in rest
    print(f"\nreceived per topic: { {t: got.count(t) for t in sorted(got.messages)} }")

    assert got.subprotocol in SUBPROTOCOLS
    assert got.server_info["op"] == "serverInfo" and "time" in got.server_info["capabilities"]
    assert "open-loop on analytic" in got.server_info["name"]
    schemas, payloads = mcap_channels(out)
    advertised = got.by_topic()
    assert {"/pdg/state", "/pdg/scene"} <= set(advertised)
    assert set(advertised) == set(schemas)  # the same topics as the file
    for topic, channel in advertised.items():
        assert (channel["schemaName"], channel["schema"]) == schemas[topic], topic
        assert (channel["encoding"], channel["schemaEncoding"]) == ("json", "jsonschema")
    assert advertised["/pdg/state"]["schemaName"] == "pdgsim.State"
    assert advertised["/pdg/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert got.bad_subscription_ids == 0

    assert got.count("/pdg/state") >= 50  # 3 s at 50 Hz paced to the wall clock: most of 151
    for log_time, data in got.messages["/pdg/state"]:
        msg = json.loads(data)
        assert len(msg["x"]) == 13 and log_time == round(msg["t"] * 1e9)
        assert data in payloads["/pdg/state"]  # the bytes the file has
    entity_ids = {e["id"] for _, data in got.messages["/pdg/scene"]
                  for e in json.loads(data)["entities"]}
    assert {"reference_path", "body", "thrust"} <= entity_ids  # static ones live or latched
    assert [json.loads(d)["event"] for _, d in got.messages["/pdg/events"]] == ["end"]


def test_late_subscribers_get_the_scene_and_the_events_written_before_they_came(tmp_path) -> None:
    x = load_scenario(THESIS).initial_state()
    with LiveView(0) as live, RunLogger(tmp_path / "r.mcap", {"version": "test"},
                                        sinks=(live,)) as logger:
        logger.scene_static(0.0, np.array([[0.0, 0.0, 500.0], [0.0, 0.0, 0.0]]), 40.0, 3.7)
        logger.state(0.0, x)  # before any client: nobody receives these live
        logger.event(0.5, "touchdown", {"vz": -1.5})
        server = threading.Thread(target=live.linger, args=(5.0,))
        server.start()
        got = asyncio.run(watch(live.url, 10.0, topics={"/pdg/scene"}, until="/pdg/scene"))
        events = asyncio.run(watch(live.url, 10.0, topics={"/pdg/events"}, until="/pdg/events"))
        live.close()  # ends the linger
        server.join()
    assert got.count("/pdg/scene") == 1
    log_time, data = got.messages["/pdg/scene"][0]
    assert {e["id"] for e in json.loads(data)["entities"]} == {"reference_path", "body"}
    assert log_time == 500_000_000  # the replay goes out at the latest log time
    assert [(t, json.loads(d)["event"]) for t, d in events.messages["/pdg/events"]] == [
        (500_000_000, "touchdown")]


def test_an_event_written_as_the_first_viewer_subscribes_reaches_it_once(tmp_path,
                                                                        monkeypatch) -> None:
    """The SDK starts sending a channel to a client before it calls ``on_subscribe`` (which also
    waits for the GIL): an event written in between must not reach the viewer both live and in
    the replay of the events so far. The test holds the callback back to force that order."""
    callback_may_run = threading.Event()
    original = live_module._ReplayOnSubscribe.on_subscribe

    def held_back(self, client, channel) -> None:
        assert callback_may_run.wait(10.0)
        original(self, client, channel)
    monkeypatch.setattr(live_module._ReplayOnSubscribe, "on_subscribe", held_back)
    with LiveView(0) as live, RunLogger(tmp_path / "r.mcap", {"version": "test"},
                                        sinks=(live,)) as logger:
        logger.event(0.1, "touchdown")  # before any viewer: it gets this one in the replay
        got: list[Received] = []
        viewer = threading.Thread(target=lambda: got.append(
            asyncio.run(watch(live.url, 20.0, topics={"/pdg/events"}))))
        viewer.start()
        events = live._channels["/pdg/events"]
        for _ in range(1000):  # until the SDK has the subscription (its callback held back)
            if events.has_sinks():
                break
            threading.Event().wait(0.01)
        assert events.has_sinks()
        logger.event(0.2, "end")  # subscribed, but on_subscribe has not run yet
        callback_may_run.set()
        live.linger(1.0)  # the logging thread serves the replay the callback asks for
    viewer.join(20.0)
    assert [(t, json.loads(d)["event"]) for t, d in got[0].messages["/pdg/events"]] == [
        (100_000_000, "touchdown"), (200_000_000, "end")]


def test_the_latched_scene_drops_what_was_deleted() -> None:
    scene = LatchedScene()
    assert scene.snapshot() is None
    scene.update({"deletions": [], "entities": [{"id": "a", "v": 1}, {"id": "b"}]})
    scene.update({"deletions": [], "entities": [{"id": "a", "v": 2}]})
    scene.update({"deletions": [{"type": 0, "id": "b"}], "entities": []})
    assert scene.snapshot() == {"deletions": [], "entities": [{"id": "a", "v": 2}]}
    scene.update({"deletions": [{"type": 1, "id": ""}], "entities": [{"id": "c"}]})
    assert scene.snapshot() == {"deletions": [], "entities": [{"id": "c"}]}


def _one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_live_without_the_sdk_says_how_to_install_it(short_plan, tmp_path, monkeypatch,
                                                      capsys) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove raises ImportError
    monkeypatch.delitem(sys.modules, "pdgsim.foxglove.live")
    assert main(run_args(short_plan, tmp_path / "r.mcap", "--live")) == 2
    assert "pip install 'pdgsim[live]'" in _one_error_line(capsys)
    assert not (tmp_path / "r.mcap").exists()


def test_bad_live_flags_are_bad_input(short_plan, tmp_path, capsys) -> None:
    out = tmp_path / "r.mcap"
    assert main(run_args(short_plan, out, "--live", "--port", "70000")) == 2
    assert "--port" in _one_error_line(capsys)
    assert main(run_args(short_plan, out, "--port", "9000")) == 2
    assert "only with --live" in _one_error_line(capsys)
    assert main(run_args(short_plan, out, "--live", "--live-linger", "-1")) == 2
    assert "--live-linger" in _one_error_line(capsys)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(run_args(short_plan, out, "--live", "--port", str(port))) == 2
        assert f"127.0.0.1:{port}" in _one_error_line(capsys)
    assert not out.exists()


def test_a_run_without_live_never_imports_foxglove(short_plan, tmp_path) -> None:
    code = ("import sys; from pdgsim.cli import main; rc = main(sys.argv[1:]); "
            "print('foxglove' in sys.modules); sys.exit(rc)")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, "-c", code, *run_args(short_plan, tmp_path / "r.mcap")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
                          check=False)
    assert done.returncode == 1, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "False"
