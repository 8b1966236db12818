"""MCAP run logs: plain-reader decoding, schemas, metadata, chunking, torn-file recovery, SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from guidance.attitude import dcm_body_from_inertial
from pdgsim.errors import BadInput
from pdgsim.files.log import RunLogger, quaternion_inertial_from_body
from pdgsim.files.planfile import save_plan
from pdgsim.files.runlog import read_run
from pdgsim.config.scenario import load_scenario
from pdgsim.flight.builder import run_scenario
from tests.conftest import SCENARIOS
from tests.test_runner import hand_plan

DESIGN_KEYS = {"scenario", "seed", "plant", "controller", "version"}


@pytest.fixture(scope="module")
def disturbed_run(tmp_path_factory) -> tuple[Path, object]:
    s = load_scenario(SCENARIOS / "thesis.toml", ["disturbance.enabled=true", "seed=3"])
    plan = hand_plan(s)
    out = tmp_path_factory.mktemp("log") / "run.mcap"
    res = run_scenario(s, plan, "open-loop", "analytic", out)
    return out, res


def test_plain_mcap_reader_decodes_every_topic(disturbed_run) -> None:
    path, res = disturbed_run
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics: dict[str, list[dict]] = {}
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json"
            assert schema is not None and schema.encoding == "jsonschema"
            json.loads(schema.data)  # a JSON document
            msg = json.loads(message.data)
            topics.setdefault(channel.topic, []).append(msg)
            if channel.topic.startswith("/pdg/") and channel.topic not in ("/pdg/pose", "/pdg/scene"):
                assert message.log_time == round(msg["t"] * 1e9)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    for topic in ("/pdg/state", "/pdg/control", "/pdg/reference", "/pdg/solver",
                  "/pdg/disturbance", "/pdg/events", "/pdg/pose", "/pdg/scene"):
        assert topic in topics, topic
    assert "/pdg/funnel" not in topics  # no funnel in this run: the topic does not apply
    assert len(topics["/pdg/state"]) == res.samples + 1
    assert all(len(m["x"]) == 13 for m in topics["/pdg/state"])
    assert all(len(m["u"]) == 6 for m in topics["/pdg/control"])
    assert all(len(m["w"]) == 13 for m in topics["/pdg/disturbance"])
    assert topics["/pdg/events"][-1]["event"] == "end"
    assert np.allclose(topics["/pdg/state"][-1]["x"], res.x_final, rtol=0, atol=0)
    assert DESIGN_KEYS <= set(meta["run"])
    assert meta["run"]["plant"] == "analytic" and meta["run"]["seed"] == "3"
    assert "[disturbance]" in meta["run"]["scenario"]
    assert summary is not None and summary.statistics.message_count == sum(map(len, topics.values()))
    schemas = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id].name
               for c in summary.channels}
    assert schemas["/pdg/pose"] == "foxglove.FrameTransform"
    assert schemas["/pdg/scene"] == "foxglove.SceneUpdate"


def test_chunks_are_zstd_and_small(disturbed_run) -> None:
    path, _ = disturbed_run
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) >= 2
    assert all(c.compression == "zstd" for c in chunks)
    assert max(c.uncompressed_size for c in chunks) <= 256 * 1024


def test_pose_quaternion_matches_the_dcm() -> None:
    rng = np.random.default_rng(5)
    for euler in rng.uniform(-1.2, 1.2, (20, 3)):
        x, y, z, w = quaternion_inertial_from_body(euler)
        r = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(r, dcm_body_from_inertial(euler).T, atol=1e-12)  # C_I<-B


def test_truncated_log_reads_up_to_the_tear(disturbed_run, tmp_path) -> None:
    path, _ = disturbed_run
    data = path.read_bytes()
    full = read_run(path)
    assert full.complete and full.error is None
    n_full = len(full.topic("/pdg/state"))
    seen = []
    for frac in (0.15, 0.4, 0.6, 0.85, 0.999):
        torn = tmp_path / f"torn_{frac}.mcap"
        torn.write_bytes(data[: int(len(data) * frac)])
        log = read_run(torn)
        assert not log.complete and log.error
        assert log.run["plant"] == "analytic"
        states = log.topic("/pdg/state")
        assert states == full.topic("/pdg/state")[: len(states)]  # an exact prefix
        seen.append(len(states))
    assert seen == sorted(seen) and seen[2] < n_full and seen[-1] == n_full  # tear in summary
    not_mcap = tmp_path / "not.mcap"
    not_mcap.write_bytes(b"hello, this is not an mcap file")
    with pytest.raises(BadInput, match="not an MCAP file"):
        read_run(not_mcap)
    with pytest.raises(BadInput, match="no such run log"):
        read_run(tmp_path / "missing.mcap")


def test_flush_makes_data_readable_before_close(tmp_path) -> None:
    out = tmp_path / "live.mcap"
    logger = RunLogger(out, {"scenario": "", "seed": "0", "plant": "p", "controller": "c",
                             "version": "0"}, flush_interval_s=0.0)
    for k in range(10):
        logger.state(0.1 * k, np.full(13, float(k)))
        logger.maybe_flush()
    log = read_run(out)  # the writer is still open: no footer yet
    assert not log.complete and len(log.topic("/pdg/state")) == 10
    logger.close()
    assert read_run(out).complete


def _live_run(tmp_path: Path, name: str) -> tuple[list[str], Path, list[dict]]:
    """Command line of a ``--realtime`` run of the 10 s hand plan, its log path, and the states
    of the same run flown in this process (no pacing), to compare the killed log with."""
    s = load_scenario(SCENARIOS / "thesis.toml")
    plan = hand_plan(s)
    plan_path = tmp_path / "plan.npz"
    save_plan(plan, plan_path)
    ref = tmp_path / "reference.mcap"
    run_scenario(s, plan, "open-loop", "analytic", ref)
    out = tmp_path / f"{name}.mcap"
    cmd = [sys.executable, "-m", "pdgsim", "run", str(SCENARIOS / "thesis.toml"),
           "--controller", "open-loop", "--plant", "analytic", "--plan", str(plan_path),
           "--out", str(out), "--realtime"]
    return cmd, out, read_run(ref).topic("/pdg/state")


def _wait_for_flushed_states(proc: subprocess.Popen, out: Path, n: int) -> int:
    """Poll the live log until at least ``n`` states are readable (flushed); return how many."""
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            seen = len(read_run(out).topic("/pdg/state"))
        except BadInput:  # not there yet, or created but its magic not yet written
            seen = 0
        if seen >= n:
            return seen
        time.sleep(0.05)
    raise AssertionError(f"the run exited ({proc.poll()}) or stalled before {n} flushed states")


def test_sigkill_mid_run_keeps_the_data_up_to_the_last_flush(tmp_path, capsys) -> None:
    """No wall-clock assertion: what the log showed as flushed before the kill survives it, and
    what survives is an exact prefix of the same run flown here (bit for bit, another process)."""
    cmd, out, full = _live_run(tmp_path, "killed")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # past the first in-flight flush (the header flush has no state); the 10 s realtime run
        # is far from its end
        flushed = _wait_for_flushed_states(proc, out, 2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    log = read_run(out)
    assert not log.complete and log.error and log.run["controller"] == "open-loop"
    states = log.topic("/pdg/state")
    assert flushed <= len(states) < len(full)
    assert states == full[: len(states)]
    # the report recovers it too
    from pdgsim.cli import main

    capsys.readouterr()
    assert main(["report", str(out), "--json"]) == 1  # a run without an end event never lands
    report = json.loads(capsys.readouterr().out)
    assert not report["success"] and report["failure"].startswith("no end event")


def test_ctrl_c_exits_130_with_a_closed_log(tmp_path) -> None:
    """SIGINT mid-run: exit 130, one line on stderr, and a log with its footer (complete) whose
    last event is ``end`` with reason ``interrupted``; its states are a prefix of the full run."""
    cmd, out, full = _live_run(tmp_path, "interrupted")
    # the child gets Ctrl-C as from a terminal even where this suite runs with SIGINT ignored (a
    # shell's background job inherits SIG_IGN, and Python then installs no KeyboardInterrupt)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for_flushed_states(proc, out, 2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["pdgsim run: interrupted"]
    log = read_run(out)
    assert log.complete and log.error is None
    end = log.topic("/pdg/events")[-1]
    assert end["event"] == "end" and end["reason"] == "interrupted"
    states = log.topic("/pdg/state")
    assert 2 <= len(states) < len(full) and states == full[: len(states)]


def test_ctrl_c_during_a_write_is_raised_after_it_and_the_log_closes_whole(tmp_path,
                                                                           monkeypatch) -> None:
    """The race behind the Ctrl-C test's rare torn logs on a loaded machine: a SIGINT that
    arrives inside the MCAP writer (here: delivered as ``add_message`` starts) is raised once the
    message is written, so the log the run loop then closes is complete and holds it."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        out = tmp_path / "held.mcap"
        logger = RunLogger(out, {"scenario": "", "seed": "0", "plant": "p", "controller": "c",
                                 "version": "0"})
        real = logger._writer.add_message

        def interrupted(*args, **kwargs):
            signal.raise_signal(signal.SIGINT)  # its Python handler runs before the next line
            return real(*args, **kwargs)

        logger.state(0.0, np.zeros(13))
        monkeypatch.setattr(logger._writer, "add_message", interrupted)
        with pytest.raises(KeyboardInterrupt):
            logger.state(0.1, np.ones(13))
        monkeypatch.setattr(logger._writer, "add_message", real)
        logger.close()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    log = read_run(out)
    assert log.complete and log.error is None
    assert [m["x"][0] for m in log.topic("/pdg/state")] == [0.0, 1.0]


def test_messages_validate_against_their_schemas(disturbed_run) -> None:
    import jsonschema  # a test dependency (pyproject [test] extra): a failure, never a skip

    path, _ = disturbed_run
    checked: dict[str, int] = {}
    with open(path, "rb") as f:
        validators = {}
        for schema, channel, message in make_reader(f).iter_messages():
            if checked.get(channel.topic, 0) >= 25:
                continue
            if channel.topic not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                validators[channel.topic] = jsonschema.Draft202012Validator(doc)
            validators[channel.topic].validate(json.loads(message.data))
            checked[channel.topic] = checked.get(channel.topic, 0) + 1
    assert len(checked) >= 8
    assert not validators["/pdg/state"].is_valid({"t": 0.0, "x": [0.0] * 12})  # not vacuous
    assert not validators["/pdg/control"].is_valid({"t": 0.0})
