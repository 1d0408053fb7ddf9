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

from runtime import wire

FILE_NAME = "flight.mcap"
SCENARIO_METADATA = "scenario"
CONFIGURATION_METADATA = "configuration"


RUN_OUTPUTS = (FILE_NAME, "metrics.json", "trajectories.npz")
"""What a recorded flight leaves in its run directory."""


def write_run(
    out_dir: Path,
    doc: dict[str, Any],
    states: dict[str, np.ndarray],
    controls: dict[str, np.ndarray],
    failsafe: dict[str, np.ndarray],
) -> None:
    """A run's ``metrics.json`` and ``trajectories.npz`` (true ``states`` (K+1, 6), the
    ``controls`` flown (K, 2) in (N, N m), and per step whether the plant flew the
    ``failsafe`` (K,)) in ``out_dir``: what ``formation up`` and ``formation sim`` write alike."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(json_safe(doc), indent=2) + "\n", encoding="utf-8")
    np.savez(
        out_dir / "trajectories.npz",
        **{f"states_{a}": s for a, s in states.items()},
        **{f"controls_{a}": u for a, u in controls.items()},
        **{f"failsafe_{a}": f for a, f in failsafe.items()},
    )


def holds_flight(run_dir: Path) -> bool:
    """Whether ``run_dir`` already holds a recorded flight (any of :data:`RUN_OUTPUTS`)."""
    return any((run_dir / name).exists() for name in RUN_OUTPUTS)


def claim_run_dir(out: Path, run: str, tries: int = 1000) -> Path:
    """``out/<run>``, or else ``out/<run>.2``, ``out/<run>.3`` ...: the first that holds no
    flight and whose flight log this call creates (exclusively, so two loggers never share
    one); a run directory that holds a flight is never written again."""
    for n in range(1, tries + 1):
        here = out / (run if n == 1 else f"{run}.{n}")
        here.mkdir(parents=True, exist_ok=True)
        if holds_flight(here):
            continue
        try:
            os.close(os.open(here / FILE_NAME, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
        except FileExistsError:
            continue
        return here
    raise FileExistsError(f"{out}: {run} and {tries - 1} more run directories all hold flights")


METRICS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "description": "the metrics document (docs/protocol.md)",
}


def schemas(registry: wire.Registry = wire.KINDS) -> dict[str, dict[str, Any]]:
    """The JSON Schema of every channel kind: each message kind's, and the metrics document's."""
    return {**{k.name: k.json_schema() for k in registry}, "metrics": METRICS_SCHEMA}


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats as None: strict JSON (a run cut short scores NaN)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def topic_name(kind: str, agent: str | None) -> str:
    """``/truth/leader`` for an agent's topic; ``/events`` and ``/metrics`` for the run's."""
    if agent:
        return f"/{kind}/{agent}"
    return "/metrics" if kind == "metrics" else f"/{kind}s"


class FlightLog:
    """An MCAP file being written; thread-safe (the logger's main loop writes the flight's
    messages, Zenoh's threads the leadership's, recorder/lead_record.py)."""

    def __init__(
        self,
        path: Path,
        agents: tuple[str, ...],
        scenario: dict[str, Any],
        registry: wire.Registry = wire.KINDS,
        configuration: dict[str, Any] | None = None,
    ) -> None:
        """``configuration``: what flew (common/configuration.py), kept as the metadata
        record ``configuration`` beside the scenario's."""
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="quad-formation")
        self._lock = threading.Lock()
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._closed = False
        self._registry = registry
        schema_ids = {
            kind: self._writer.register_schema(
                name=f"formation.{kind}", encoding="jsonschema", data=json.dumps(schema).encode()
            )
            for kind, schema in schemas(registry).items()
        }
        for kind in registry:
            for agent in agents if kind.from_agent else (None,):
                self._add_channel(topic_name(kind.name, agent), schema_ids[kind.name])
        self._add_channel(topic_name("metrics", None), schema_ids["metrics"])
        self._writer.add_metadata(SCENARIO_METADATA, {"toml_dict": json.dumps(scenario)})
        if configuration is not None:
            self._writer.add_metadata(CONFIGURATION_METADATA, {"json": json.dumps(configuration)})
        self.sync()

    def _add_channel(self, topic: str, schema_id: int, message_encoding: str = "json") -> None:
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding=message_encoding, schema_id=schema_id
        )

    def add_channel(
        self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes, message_encoding: str
    ) -> None:
        """A channel of its own schema (the live view's Foxglove scene and plots)."""
        with self._lock:
            if self._closed or topic in self._channels:
                return
            schema_id = self._writer.register_schema(
                name=schema_name, encoding=schema_encoding, data=schema_data
            )
            self._add_channel(topic, schema_id, message_encoding)

    def write_bytes(self, topic: str, t_s: float, data: bytes) -> None:
        """Append an encoded message to a channel at simulated time ``t_s`` (s)."""
        stamp = max(0, round(t_s * 1e9))
        with self._lock:
            if self._closed:
                return
            self._sequence += 1
            self._writer.add_message(self._channels[topic], stamp, data, stamp, self._sequence)

    def write_message(self, msg: wire.Message, dt_s: float) -> None:
        """Append a wire message as its kind's JSON record (``dt_s`` stamps kinds without t_s)."""
        self.write(*self._registry.record(msg, dt_s))

    def write(self, kind: str, agent: str | None, t_s: float, body: dict[str, Any]) -> None:
        """Append one message at simulated time ``t_s`` (s); ``body`` must be finite (see json_safe).

        orjson, not json: a plan's 186 floats cost ~10x less to write, and the logger writes
        ten plans a step at N = 10.  Floats keep their shortest round-trip repr.
        """
        self.write_bytes(topic_name(kind, agent), t_s, orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY))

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
