"""Reading run logs back (DESIGN.md "Run file"), including logs whose writer was killed.

The file is read front to back with ``mcap.stream_reader.StreamReader``, which needs neither the
summary nor the footer: a run killed with SIGKILL leaves its header, metadata and every chunk
flushed before it died, followed by a partial record. Reading stops cleanly at the first record
that cannot be read, and :attr:`RunLog.complete` says whether the footer was reached.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from pdgsim.errors import BadInput

_MAGIC = b"\x89MCAP0\r\n"


class RunLogError(BadInput):
    """A file that is not a readable run log; ``str(err)`` is the one-line message."""


@dataclass
class RunLog:
    """A decoded run log.

    Attributes
    ----------
    path : the file read
    metadata : metadata record name → its key/value dict (``run``, ``plan``, ``funnel``)
    messages : topic → decoded JSON messages in file order
    schemas : topic → (schema name, schema encoding)
    complete : True when the footer was reached (the writer finished); False for a killed run
    error : why reading stopped early, if it did
    """

    path: str
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    schemas: dict[str, tuple[str, str]] = field(default_factory=dict)
    complete: bool = False
    error: str | None = None

    @property
    def run(self) -> dict[str, str]:
        """The ``run`` metadata record (empty if missing)."""
        return self.metadata.get("run", {})

    def topic(self, topic: str) -> list[dict[str, Any]]:
        """Messages of ``topic`` (empty list if the run has none)."""
        return self.messages.get(topic, [])

    def series(self, topic: str, key: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t, values)`` of field ``key`` on ``topic`` as arrays (M,) and (M, ...)."""
        msgs = self.topic(topic)
        t = np.array([m["t"] for m in msgs], dtype=float)
        values = np.array([m[key] for m in msgs], dtype=float)
        return t, values

    def plan_nodes(self) -> dict[str, np.ndarray] | None:
        """Reference nodes ``{"t", "x", "u"}`` from the ``plan`` record, if logged."""
        rec = self.metadata.get("plan")
        if not rec:
            return None
        return {k: np.asarray(json.loads(v), dtype=float) for k, v in rec.items()}

    def funnel_nodes(self) -> dict[str, Any] | None:
        """The plan's funnel ``{"t": (N,), "Q": (N, 13, 13), "alpha": float | None}`` from the
        ``funnel`` record (runs flown on a plan with a funnel), else None."""
        rec = self.metadata.get("funnel")
        if not rec or "Q" not in rec or "t" not in rec:
            return None
        return {"t": np.asarray(json.loads(rec["t"]), dtype=float),
                "Q": np.asarray(json.loads(rec["Q"]), dtype=float),
                "alpha": float(rec["alpha"]) if "alpha" in rec else None}

    def events(self, name: str | None = None) -> list[dict[str, Any]]:
        """``/pdg/events`` messages, optionally only those named ``name``."""
        return [e for e in self.topic("/pdg/events") if name is None or e.get("event") == name]


def read_run(path: str | Path) -> RunLog:
    """Decode every readable record of a run log.

    Parameters
    ----------
    path : str or Path
        An MCAP file written by :class:`pdgsim.files.log.RunLogger`, finished or not.

    Returns
    -------
    RunLog

    Raises
    ------
    RunLogError
        Missing file, not an MCAP file, or nothing readable after the magic.
    """
    src = str(path)
    try:
        f = open(path, "rb")  # noqa: SIM115 - used in a with block below
    except FileNotFoundError:
        raise RunLogError(f"{src}: no such run log") from None
    except OSError as exc:
        raise RunLogError(f"{src}: cannot read ({exc.strerror or exc})") from None
    log = RunLog(path=src)
    with f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise RunLogError(f"{src}: not an MCAP file (bad magic)")
        f.seek(0)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        try:
            for record in StreamReader(f, record_size_limit=1 << 30).records:
                if isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        continue
                    log.messages.setdefault(channel.topic, []).append(json.loads(record.data))
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    schema = schemas.get(record.schema_id)
                    log.schemas[record.topic] = (schema.name if schema else "",
                                                 schema.encoding if schema else "")
                elif isinstance(record, Metadata):
                    log.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    log.complete = True
        except (McapError, EOFError, struct.error, ValueError, zstandard.ZstdError) as exc:
            # A torn tail: a record cut short (EndOfFile), a bad length or a broken zstd frame.
            log.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if not log.metadata and not log.messages:
        raise RunLogError(f"{src}: no readable run data ({log.error or 'empty log'})")
    return log
