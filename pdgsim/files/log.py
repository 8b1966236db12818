"""The run log (DESIGN.md "Run file"): an MCAP file of JSON messages with jsonschema schemas.

Topics ``/pdg/state``, ``/pdg/control``, ``/pdg/reference``, ``/pdg/funnel``, ``/pdg/solver``,
``/pdg/disturbance``, ``/pdg/events``, ``/pdg/estimate`` (``navigation.mode = "ekf"``) carry
``{"t": s, ...}`` in the DESIGN.md conventions; their log time is the simulation time in ns. A
channel is registered when its first message is written, so a run has exactly the topics that
apply to it. For Foxglove's 3D panel the log also has
``/pdg/pose`` (``foxglove.FrameTransform`` world → vehicle) and ``/pdg/scene``
(``foxglove.SceneUpdate``: the reference path, the vehicle body and the thrust vector; for a plan
with a funnel also the position projection of ε_Q as ellipsoids at the nodes and at the current
time, see :meth:`RunLogger.funnel_nodes`).

The metadata record ``run`` (scenario TOML, seed, plant, controller, version, ...) is written first
and a ``plan`` record holds the reference nodes; a run flown on a plan with a funnel also has a
``funnel`` record (node times and Q). Chunks are zstd-compressed and kept below
256 KB; the writer closes its chunk and flushes the file about once a second (wall clock), so a
run that is killed keeps everything up to its last flush (see :mod:`pdgsim.files.runlog`).

Every message written is also forwarded to the logger's optional sinks (:class:`MessageSink`,
for example the live view of :mod:`pdgsim.foxglove.live`) with its topic, log time, the same JSON
bytes and the channel's schema, so a sink shows exactly what the file holds.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from mcap.writer import CompressionType, Writer

from pdgsim.foxglove.scene import ellipsoid_sphere

#: Uncompressed chunk target; the writer closes a chunk once it exceeds this, so with messages of
#: a few hundred bytes every chunk stays below 256 KB.
CHUNK_SIZE = 200 * 1024
#: Wall-clock seconds between flushes.
FLUSH_INTERVAL_S = 1.0
#: Compact JSON (NaN allowed: a diverged state is logged as it is).
_ENCODER = json.JSONEncoder(separators=(",", ":"))
#: Foxglove frames.
WORLD_FRAME, VEHICLE_FRAME = "world", "vehicle"
#: Colours (r, g, b, a) of the funnel ellipsoids: nodes, the entry node, the moving slice.
_NODE_COLOR = (1.0, 0.6, 0.1, 0.15)
_ENTRY_COLOR = (0.2, 0.8, 0.3, 0.3)
_SLICE_COLOR = (1.0, 0.9, 0.2, 0.35)


def _vec(n: int, description: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
            "description": description}


def _schema(title: str, description: str, properties: dict, required: list[str]) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title, "description": description, "type": "object",
        "properties": {"t": {"type": "number", "description": "time since start of powered descent, s"},
                       **properties},
        "required": ["t", *required],
    }


#: topic → (schema name, JSON schema) of the DESIGN.md topics.
PDG_SCHEMAS: dict[str, tuple[str, dict]] = {
    "/pdg/state": ("pdgsim.State", _schema(
        "pdgsim.State", "plant state x = [m, r_I, v_I, Theta (3-2-1), omega_B], SI units",
        {"x": _vec(13, "state")}, ["x"])),
    "/pdg/control": ("pdgsim.Control", _schema(
        "pdgsim.Control", "control actually applied u = [F_B, tau_B] (N, N m) over [t, t + 1/rate)",
        {"u": _vec(6, "applied control"), "u_cmd": _vec(6, "control commanded by the controller")},
        ["u"])),
    "/pdg/reference": ("pdgsim.Reference", _schema(
        "pdgsim.Reference", "reference state and control at t",
        {"x_ref": _vec(13, "reference state"), "u_ref": _vec(6, "reference control")},
        ["x_ref", "u_ref"])),
    "/pdg/funnel": ("pdgsim.Funnel", _schema(
        "pdgsim.Funnel", "funnel Lyapunov value V = eta^T Q^-1 eta", {"V": {"type": "number"}},
        ["V"])),
    "/pdg/solver": ("pdgsim.Solver", {
        **_schema("pdgsim.Solver", "one controller update",
                  {"controller": {"type": "string"}, "status": {"type": "string"},
                   "solve_time_s": {"type": "number"}},
                  ["controller", "status", "solve_time_s"]),
        "additionalProperties": True}),
    "/pdg/disturbance": ("pdgsim.Disturbance", _schema(
        "pdgsim.Disturbance", "additive disturbance w of thesis eq. (4.5) acting at t",
        {"w": _vec(13, "disturbance")}, ["w"])),
    "/pdg/estimate": ("pdgsim.Estimate", _schema(
        "pdgsim.Estimate",
        "navigation filter (MEKF) estimate at a control sample, what the controller flies on",
        {"x": _vec(13, "estimated state, same convention as /pdg/state (mass passed through)"),
         "P_diag": {"type": "array", "items": {"type": "number"}, "minItems": 1,
                    "description": "diagonal of the error covariance: dr, dv, dtheta (body, rad),"
                                   " accel bias, gyro bias, accel and gyro scale factor and"
                                   " misalignment parameters"},
         "x_std": _vec(13, "1 sigma of x (0 for the mass)"),
         "innovations": {
             "type": "object",
             "description": "updates since the previous sample, per sensor",
             "additionalProperties": {"type": "array", "items": {
                 "type": "object",
                 "properties": {"t": {"type": "number"},
                                "nu": {"type": "array", "items": {"type": "number"},
                                       "description": "innovation z - h(x)"},
                                "S_diag": {"type": "array", "items": {"type": "number"},
                                           "description": "diagonal of its covariance S"},
                                "nis": {"type": "number", "description": "nu^T S^-1 nu"}},
                 "required": ["t", "nu", "S_diag", "nis"]}}},
         "nees": {"type": "number", "description": "truth-side check: NEES of the whole error "
                                                    "state against the simulated truth"},
         "nees_nav": {"type": "number",
                      "description": "truth-side check: NEES of dr, dv, dtheta alone"}},
        ["x", "P_diag", "innovations"])),
    "/pdg/events": ("pdgsim.Event", {
        **_schema("pdgsim.Event", "touchdown, fallback, divergence, end, ...",
                  {"event": {"type": "string"}}, ["event"]),
        "additionalProperties": True}),
}

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0,
                                                   "maximum": 999999999}}}
_XYZ = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"},
        "required": list("xyz")}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"},
         "required": list("xyzw")}
_POSE = {"type": "object", "properties": {"position": _XYZ, "orientation": _QUAT},
         "required": ["position", "orientation"]}
_COLOR = {"type": "object", "properties": {k: {"type": "number", "minimum": 0, "maximum": 1}
                                           for k in "rgba"}, "required": list("rgba")}
#: foxglove.SpherePrimitive: a sphere or ellipsoid, ``size`` = diameter along each local axis.
_SPHERE = {"type": "object", "properties": {"pose": _POSE, "size": _XYZ, "color": _COLOR},
           "required": ["pose", "size", "color"]}

#: Foxglove schemas (the subset of fields we write; Foxglove matches on the schema name).
FOXGLOVE_SCHEMAS: dict[str, tuple[str, dict]] = {
    "/pdg/pose": ("foxglove.FrameTransform", {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": _XYZ,
                       "rotation": _QUAT}}),
    "/pdg/scene": ("foxglove.SceneUpdate", {
        "title": "foxglove.SceneUpdate", "type": "object",
        "properties": {
            "deletions": {"type": "array", "items": {"type": "object"}},
            "entities": {"type": "array", "items": {"type": "object", "properties": {
                "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                "lifetime": _TIME, "frame_locked": {"type": "boolean"},
                "arrows": {"type": "array", "items": {"type": "object", "properties": {
                    "pose": _POSE, "shaft_length": {"type": "number"},
                    "shaft_diameter": {"type": "number"}, "head_length": {"type": "number"},
                    "head_diameter": {"type": "number"}, "color": _COLOR}}},
                "cylinders": {"type": "array", "items": {"type": "object", "properties": {
                    "pose": _POSE, "size": _XYZ, "bottom_scale": {"type": "number"},
                    "top_scale": {"type": "number"}, "color": _COLOR}}},
                "lines": {"type": "array", "items": {"type": "object", "properties": {
                    "type": {"type": "integer"}, "pose": _POSE, "thickness": {"type": "number"},
                    "scale_invariant": {"type": "boolean"},
                    "points": {"type": "array", "items": _XYZ}, "color": _COLOR}}},
                "spheres": {"type": "array", "items": _SPHERE},
            }}},
        }}),
}


def schema_for(topic: str) -> tuple[str, dict]:
    """(schema name, JSON schema) of a run-log topic: the DESIGN.md topics and the Foxglove ones.

    Raises
    ------
    KeyError
        ``topic`` is not a run-log topic.
    """
    return PDG_SCHEMAS.get(topic) or FOXGLOVE_SCHEMAS[topic]


class MessageSink(Protocol):
    """Something that receives every message a :class:`RunLogger` writes, beside the file."""

    def message(self, topic: str, log_time_ns: int, data: bytes, schema: tuple[str, dict]) -> None:
        """Take one message.

        Parameters
        ----------
        topic : str
            Run-log topic (``/pdg/state``, ``/pdg/scene``, ...).
        log_time_ns : int
            Log time: the simulation time in ns, as in the file.
        data : bytes
            The JSON-encoded message, the bytes the file gets.
        schema : (str, dict)
            Schema name and JSON schema of the topic's channel (:func:`schema_for`).
        """


def _stamp(t: float) -> dict[str, int]:
    ns = max(0, round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def quaternion_inertial_from_body(euler: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of C_{I←B} = C_{B←I}(Θ)ᵀ, eq. (3.2).

    C_{B←I} = R1(φ) R2(θ) R3(ψ), so body → inertial is yaw ψ about z, pitch θ about y, roll φ
    about x: q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ) (closed form, scalar maths: this runs every sample).

    Parameters
    ----------
    euler : array_like, shape (3,)
        Euler 3-2-1 angles (φ, θ, ψ), rad.
    """
    phi, theta, psi = (0.5 * float(a) for a in euler[:3])
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (sf * ct * cp - cf * st * sp, cf * st * cp + sf * ct * sp,
            cf * ct * sp - sf * st * cp, cf * ct * cp + sf * st * sp)


_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def _entity(t: float, frame: str, eid: str, locked: bool, **primitives: list) -> dict[str, Any]:
    """A complete foxglove.SceneEntity (every primitive list present, empty unless given)."""
    ent: dict[str, Any] = {"timestamp": _stamp(t), "frame_id": frame, "id": eid,
                           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": locked,
                           "metadata": []}
    ent.update({name: primitives.get(name, []) for name in _PRIMITIVES})
    return ent


def _xyz(v: np.ndarray) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


class _InterruptHold:
    """Ctrl-C held while the MCAP writer changes its state.

    A KeyboardInterrupt raised inside ``Writer.add_message`` or a chunk flush leaves the writer
    half-updated (statistics, chunk builder and chunk index out of step), and the log that the
    run loop then closes is torn (measured: 2 of 40 SIGINTs of a run flying flat out, as a
    ``--realtime`` run does on a loaded machine). In the main thread, with Python's default
    SIGINT handler in place, a SIGINT that arrives during a write is recorded and raised as
    KeyboardInterrupt as soon as the write is done; anywhere else nothing changes.
    """

    def __init__(self) -> None:
        self.depth = 0
        self.pending = False

    def _record(self, signum: int, frame: object) -> None:
        self.pending = True

    @contextmanager
    def held(self) -> Iterator[None]:
        if (self.depth == 0 and (threading.current_thread() is not threading.main_thread()
                                 or signal.getsignal(signal.SIGINT)
                                 is not signal.default_int_handler)):
            yield
            return
        if self.depth == 0:
            signal.signal(signal.SIGINT, self._record)
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
            if self.depth == 0:
                signal.signal(signal.SIGINT, signal.default_int_handler)
                if self.pending:
                    self.pending = False
                    raise KeyboardInterrupt


_HOLD = _InterruptHold()


def _quat_to(direction: np.ndarray) -> dict[str, float]:
    """Quaternion turning +x onto ``direction`` (a unit vector), for Foxglove arrows."""
    ex = np.array([1.0, 0.0, 0.0])
    c = float(np.dot(ex, direction))
    if c < -1.0 + 1e-9:
        return {"x": 0.0, "y": 0.0, "z": 1.0, "w": 0.0}
    axis = np.cross(ex, direction)
    q = np.array([*axis, 1.0 + c])
    q /= np.linalg.norm(q)
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


class RunLogger:
    """Writes one run to an MCAP file (DESIGN.md "Run file").

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    metadata : dict of str
        The ``run`` metadata record: scenario, seed, plant, controller, version, ...
    plan_nodes : dict, optional
        ``{"t": (N,), "x": (N,13), "u": (N,6)}``, stored as the ``plan`` metadata record.
    flush_interval_s : float
        Wall-clock seconds between flushes of the chunk in progress.
    sinks : sequence of MessageSink
        Receive every message written, after the file (the caller starts and stops them).
    """

    def __init__(
        self, path: str | Path, metadata: dict[str, str],
        plan_nodes: dict[str, np.ndarray] | None = None,
        flush_interval_s: float = FLUSH_INTERVAL_S, chunk_size: int = CHUNK_SIZE,
        sinks: Sequence[MessageSink] = (),
    ):
        self._file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"pdgsim {metadata.get('version', '')}".strip())
        self._channels: dict[str, int] = {}
        self._sinks = tuple(sinks)
        self._flush_interval = float(flush_interval_s)
        self._writer.add_metadata("run", {k: str(v) for k, v in metadata.items()})
        if plan_nodes is not None:
            self._writer.add_metadata(
                "plan", {k: json.dumps(np.asarray(v, float).tolist()) for k, v in plan_nodes.items()})
        self._writer.flush()
        self._last_flush = time.perf_counter()
        self._closed = False
        self._thrust_shown = False

    # ------------------------------------------------------------------ low level
    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            name, schema = schema_for(topic)
            sid = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, t: float, message: dict[str, Any]) -> None:
        """Write ``message`` (JSON-serialisable) on ``topic`` with log time ``t`` s, and forward
        it to the sinks."""
        ns = max(0, round(t * 1e9))
        data = _ENCODER.encode(message).encode()
        with _HOLD.held():
            self._writer.add_message(self._channel(topic), log_time=ns, publish_time=ns,
                                     data=data)
        for sink in self._sinks:
            sink.message(topic, ns, data, schema_for(topic))

    def maybe_flush(self) -> None:
        """Close the chunk in progress and flush the file if a flush interval has passed."""
        now = time.perf_counter()
        if now - self._last_flush >= self._flush_interval:
            with _HOLD.held():
                self._writer.flush()
            self._last_flush = now

    def close(self) -> None:
        """Write the summary and footer and close the file."""
        if not self._closed:
            with _HOLD.held():
                self._closed = True
                self._writer.finish()
                self._file.close()

    def __enter__(self) -> RunLogger:  # noqa: PYI034
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ DESIGN.md topics
    def state(self, t: float, x: np.ndarray) -> None:
        """``/pdg/state``, and the vehicle pose on ``/pdg/pose``."""
        self.write("/pdg/state", t, {"t": t, "x": x.tolist()})
        if np.all(np.isfinite(x)):
            q = quaternion_inertial_from_body(x[7:10])
            self.write("/pdg/pose", t, {
                "timestamp": _stamp(t), "parent_frame_id": WORLD_FRAME,
                "child_frame_id": VEHICLE_FRAME, "translation": _xyz(x[1:4]),
                "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}})

    def control(self, t: float, u: np.ndarray, u_cmd: np.ndarray | None = None) -> None:
        """``/pdg/control``: applied control (and the commanded one)."""
        msg: dict[str, Any] = {"t": t, "u": u.tolist()}
        if u_cmd is not None:
            msg["u_cmd"] = u_cmd.tolist()
        self.write("/pdg/control", t, msg)

    def reference(self, t: float, x_ref: np.ndarray, u_ref: np.ndarray) -> None:
        self.write("/pdg/reference", t, {"t": t, "x_ref": x_ref.tolist(), "u_ref": u_ref.tolist()})

    def funnel(self, t: float, v: float) -> None:
        self.write("/pdg/funnel", t, {"t": t, "V": float(v)})

    def solver(self, t: float, controller: str, status: str, solve_time_s: float,
               info: dict[str, Any] | None = None) -> None:
        msg = {"t": t, "controller": controller, "status": status,
               "solve_time_s": float(solve_time_s)}
        msg.update(jsonable(info or {}))
        self.write("/pdg/solver", t, msg)

    def disturbance(self, t: float, w: np.ndarray) -> None:
        self.write("/pdg/disturbance", t, {"t": t, "w": np.asarray(w, float).tolist()})

    def estimate(self, t: float, x: np.ndarray, P_diag: np.ndarray, x_std: np.ndarray,
                 innovations: dict[str, list[dict[str, Any]]],
                 nees: tuple[float, float] | None = None) -> None:
        """``/pdg/estimate``: the navigation estimate, its covariance diagonal and 1σ, the
        innovations per sensor (``{"t", "nu", "S_diag", "nis"}`` each) and, when given, the
        truth-side NEES of the whole error state and of the navigation states."""
        msg: dict[str, Any] = {"t": t, "x": np.asarray(x, float).tolist(),
                               "P_diag": np.asarray(P_diag, float).tolist(),
                               "x_std": np.asarray(x_std, float).tolist(),
                               "innovations": jsonable(innovations)}
        if nees is not None:
            msg["nees"], msg["nees_nav"] = float(nees[0]), float(nees[1])
        self.write("/pdg/estimate", t, msg)

    def event(self, t: float, event: str, data: dict[str, Any] | None = None) -> None:
        msg = {"t": t, "event": event}
        msg.update(jsonable(data or {}))
        self.write("/pdg/events", t, msg)

    # ------------------------------------------------------------------ Foxglove scene
    def scene_static(self, t: float, path: np.ndarray, body_length: float,
                     body_diameter: float) -> None:
        """The reference path (world frame) and the vehicle body (vehicle frame), once."""
        pts = [_xyz(p) for p in np.asarray(path, float)]
        ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        origin = {"position": _xyz(np.zeros(3)), "orientation": ident}
        self.write("/pdg/scene", t, {"deletions": [], "entities": [
            _entity(t, WORLD_FRAME, "reference_path", False, lines=[{
                "type": 0, "pose": origin, "thickness": 0.5, "scale_invariant": False,
                "points": pts, "color": {"r": 0.2, "g": 0.6, "b": 1.0, "a": 1.0},
                "colors": [], "indices": []}]),
            _entity(t, VEHICLE_FRAME, "body", True, cylinders=[{
                "pose": origin, "size": {"x": body_diameter, "y": body_diameter, "z": body_length},
                "bottom_scale": 1.0, "top_scale": 1.0,
                "color": {"r": 0.9, "g": 0.9, "b": 0.9, "a": 0.8}}]),
        ]})

    def thrust(self, t: float, u: np.ndarray, engine_offset: np.ndarray,
               metres_per_newton: float = 2e-5) -> None:
        """The exhaust direction −F_B from the gimbal pivot, length ∝ |F_B| (vehicle frame)."""
        f = np.asarray(u[:3], float)
        mag = float(np.linalg.norm(f))
        if mag <= 0.0 or not np.isfinite(mag):
            if self._thrust_shown:  # engine off: remove the arrow
                self._thrust_shown = False
                self.write("/pdg/scene", t, {"deletions": [
                    {"timestamp": _stamp(t), "type": 0, "id": "thrust"}], "entities": []})
            return
        self._thrust_shown = True
        length = mag * metres_per_newton
        self.write("/pdg/scene", t, {"deletions": [], "entities": [
            _entity(t, VEHICLE_FRAME, "thrust", True, arrows=[{
                "pose": {"position": _xyz(engine_offset), "orientation": _quat_to(-f / mag)},
                "shaft_length": 0.7 * length, "shaft_diameter": 0.8,
                "head_length": 0.3 * length, "head_diameter": 1.6,
                "color": {"r": 1.0, "g": 0.5, "b": 0.0, "a": 1.0}}])]})


    def funnel_nodes(self, t: float, t_nodes: np.ndarray, x_nodes: np.ndarray, Q: np.ndarray,
                     alpha: float | None = None) -> None:
        """The plan's funnel, once per run: the ``funnel`` metadata record and its node ellipsoids.

        The record holds ``t`` (N,) and ``Q`` (N, 13, 13) as JSON arrays and ``alpha`` (the decay
        rate), so that a report made from the log alone can draw the funnel projections. On
        ``/pdg/scene`` the entity ``funnel`` (world frame) has one ellipsoid per node: the
        position projection of ε_Q(t_i) around x̄_r(t_i) (:mod:`pdgsim.foxglove.scene`), the
        entry (node 1) in green.
        """
        Q = np.asarray(Q, float)
        x_nodes = np.asarray(x_nodes, float)
        record = {"t": json.dumps(np.asarray(t_nodes, float).tolist()), "Q": json.dumps(Q.tolist())}
        if alpha is not None:
            record["alpha"] = repr(float(alpha))
        with _HOLD.held():
            self._writer.add_metadata("funnel", record)
        spheres = [ellipsoid_sphere(x_nodes[i, 1:4], Q[i], _ENTRY_COLOR if i == 0 else _NODE_COLOR)
                   for i in range(len(Q))]
        self.write("/pdg/scene", t, {"deletions": [], "entities": [
            _entity(t, WORLD_FRAME, "funnel", False, spheres=spheres)]})

    def funnel_slice(self, t: float, centre: np.ndarray, Q: np.ndarray) -> None:
        """The funnel's position projection at time ``t`` around x̄_r(t) (entity ``funnel_now``,
        world frame): the ellipsoid the vehicle should be inside now."""
        self.write("/pdg/scene", t, {"deletions": [], "entities": [
            _entity(t, WORLD_FRAME, "funnel_now", False,
                    spheres=[ellipsoid_sphere(centre, Q, _SLICE_COLOR)])]})


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into Python floats, ints and lists."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value
