"""The flight log: every message of a run in an MCAP file, for Foxglove, PlotJuggler or
``formation report``.

One channel per topic and agent (``/truth/leader``, ``/plan/f1``, ``/events`` ...), JSON
messages with a JSON Schema per channel (fields carry their units), log time = simulated
time.  Chunks are written incrementally and :meth:`FlightLog.sync` pushes them to disk
with fsync, so a logger killed with SIGKILL leaves every chunk up to its last sync
readable; :meth:`FlightLog.close` writes the summary.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.data_stream import EndOfFile
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from common import wire
from common.model import INPUT_NAMES, INPUT_UNITS, STATE_NAMES, STATE_UNITS

FILE_NAME = "flight.mcap"
SCENARIO_METADATA = "scenario"


def _props(names: tuple[str, ...], units: tuple[str, ...], array: bool = False) -> dict[str, Any]:
    item = {"type": "array", "items": {"type": "number"}} if array else {"type": "number"}
    return {n: {**item, "description": f"{n} ({u})"} for n, u in zip(names, units, strict=True)}


def _object(props: dict[str, Any], description: str) -> dict[str, Any]:
    return {"type": "object", "description": description, "properties": props}


_COMMON = {
    "agent": {"type": "string"},
    "step": {"type": "integer", "description": "control interval index k"},
    "t_s": {"type": "number", "description": "simulated time (s)"},
}
SCHEMAS: dict[str, dict[str, Any]] = {
    "truth": _object(
        {
            **_COMMON,
            "state": _object(_props(STATE_NAMES, STATE_UNITS), "ground truth at t_s"),
            "control": _object(_props(INPUT_NAMES, INPUT_UNITS), "input applied over the interval before"),
            "failsafe": {"type": "boolean", "description": "no control arrived: hover was applied"},
        },
        "formation truth",
    ),
    "measurement": _object(
        {**_COMMON, "state": _object(_props(STATE_NAMES, STATE_UNITS), "the agent's noisy localisation")},
        "formation measurement",
    ),
    "control": _object(
        {
            **_COMMON,
            "u": _object(_props(INPUT_NAMES, INPUT_UNITS), "input for the interval from t_s"),
            "solve_ms": {"type": "number", "description": "Ipopt wall time (ms)"},
            "iterations": {"type": "integer"},
            "success": {"type": "boolean"},
        },
        "formation control",
    ),
    "plan": _object(
        {
            **_COMMON,
            "prior": {"type": "boolean", "description": "hover plan announced before the first solve"},
            "states": _object(_props(STATE_NAMES, STATE_UNITS, array=True), "predicted states, row 0 at t_s"),
        },
        "formation plan",
    ),
    "event": _object(
        {
            "event": {"type": "string"},
            "step": {"type": "integer"},
            "t_s": {"type": "number"},
            "detail": {"type": "object"},
        },
        "formation event",
    ),
    "metrics": _object({}, "the metrics document (DESIGN.md)"),
}


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats as None: strict JSON (a run cut short scores NaN)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _named(values: np.ndarray, names: tuple[str, ...]) -> dict[str, Any]:
    if values.ndim == 2:
        columns = np.ascontiguousarray(values.T, dtype=np.float64)  # orjson writes these as lists
        return dict(zip(names, columns, strict=True))
    return {n: float(v) for n, v in zip(names, values, strict=True)}


def to_record(msg: wire.Message, dt_s: float) -> tuple[str, str | None, float, dict[str, Any]]:
    """(topic, agent or None, simulated time s, JSON body) of a decoded wire message."""
    if isinstance(msg, wire.Truth):
        body = {"state": _named(msg.state, STATE_NAMES), "control": _named(msg.control, INPUT_NAMES)}
        body["failsafe"] = msg.failsafe
        return "truth", msg.agent, msg.t_s, {"agent": msg.agent, "step": msg.step, "t_s": msg.t_s, **body}
    if isinstance(msg, wire.Measurement):
        body = {"agent": msg.agent, "step": msg.step, "t_s": msg.t_s, "state": _named(msg.state, STATE_NAMES)}
        return "measurement", msg.agent, msg.t_s, body
    t = msg.step * dt_s
    if isinstance(msg, wire.Control):
        body = {
            "agent": msg.agent,
            "step": msg.step,
            "t_s": t,
            "u": _named(msg.u, INPUT_NAMES),
            "solve_ms": msg.solve_s * 1e3,
            "iterations": msg.iterations,
            "success": msg.success,
        }
        return "control", msg.agent, t, body
    if isinstance(msg, wire.PlanMsg):
        body = {"agent": msg.agent, "step": msg.step, "t_s": t, "prior": msg.prior}
        body["states"] = _named(msg.states, STATE_NAMES)
        return "plan", msg.agent, t, body
    if isinstance(msg, wire.Event):
        return "event", None, t, {"event": msg.event, "step": msg.step, "t_s": t, "detail": msg.detail}
    raise TypeError(f"no flight-log record for {type(msg).__name__}")


_RUN_TOPICS = {"event": "/events", "metrics": "/metrics"}


def topic_name(kind: str, agent: str | None) -> str:
    """``/truth/leader`` for an agent's topic, ``/events`` and ``/metrics`` for the run's."""
    return f"/{kind}/{agent}" if agent else _RUN_TOPICS[kind]


class FlightLog:
    """An MCAP file being written; thread-safe (Zenoh callbacks arrive on several threads)."""

    def __init__(self, path: Path, agents: tuple[str, ...], scenario: dict[str, Any]) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="quad-formation")
        self._lock = threading.Lock()
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._closed = False
        schema_ids = {
            kind: self._writer.register_schema(
                name=f"formation.{kind}", encoding="jsonschema", data=json.dumps(schema).encode()
            )
            for kind, schema in SCHEMAS.items()
        }
        for kind in ("truth", "measurement", "control", "plan"):
            for agent in agents:
                self._add_channel(topic_name(kind, agent), schema_ids[kind])
        self._add_channel(topic_name("event", None), schema_ids["event"])
        self._add_channel(topic_name("metrics", None), schema_ids["metrics"])
        self._writer.add_metadata(SCENARIO_METADATA, {"toml_dict": json.dumps(scenario)})
        self.sync()

    def _add_channel(self, topic: str, schema_id: int) -> None:
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )

    def write(self, kind: str, agent: str | None, t_s: float, body: dict[str, Any]) -> None:
        """Append one message at simulated time ``t_s`` (s); ``body`` must be finite (see json_safe).

        orjson, not json: a plan's 186 floats cost ~10x less to write, and the logger writes
        ten plans a step at N = 10.  Floats keep their shortest round-trip repr.
        """
        data = orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY)
        stamp = max(0, round(t_s * 1e9))
        with self._lock:
            if self._closed:
                return
            self._sequence += 1
            self._writer.add_message(
                self._channels[topic_name(kind, agent)], stamp, data, stamp, self._sequence
            )

    def sync(self) -> None:
        """Finish the chunk in progress and fsync: everything so far survives a SIGKILL."""
        with self._lock:
            if self._closed:
                return
            self._writer.flush()
            fd = self._file.fileno()
        # outside the lock: the receiving threads keep appending while the disk catches up
        with contextlib.suppress(OSError):  # closed meanwhile: close() fsynced it
            os.fsync(fd)

    def close(self) -> None:
        """Write the summary and close the file."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


@dataclass(frozen=True)
class LogContents:
    """Everything readable from a flight log, in file order."""

    metadata: dict[str, dict[str, str]]
    messages: list[tuple[str, int, bytes]]
    """(topic, log time in ns, JSON payload) per message."""
    complete: bool
    """False when the file ends early (a logger killed before its summary)."""


def read_log(path: Path) -> LogContents:
    """Read a flight log front to back, stopping cleanly where a killed logger's file ends.

    Streams records rather than seeking the summary, so it reads finished and truncated
    files alike (the chunks fsynced before a SIGKILL).
    """
    channels: dict[int, str] = {}
    metadata: dict[str, dict[str, str]] = {}
    messages: list[tuple[str, int, bytes]] = []
    complete = False
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    messages.append((channels[record.channel_id], record.log_time, record.data))
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    complete = True
        except (EndOfFile, struct.error, ValueError, McapError):
            complete = False
    return LogContents(metadata, messages, complete)
