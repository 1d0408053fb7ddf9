"""The flight as Foxglove sees it: the scene and plot channels of recorder/scene.py, live over
Foxglove's WebSocket protocol (``--live``) and in the flight log, the same bytes in both.

The logger's loop calls :meth:`LiveView.publish` once per step, in step order, off Zenoh's
threads; the SDK's ``log`` never blocks on a viewer (a slow client's queue drops), so a
viewer that connects, stalls or leaves changes nothing the mission does.  Log times are
simulated time: a lockstep mission faster than real time still plays coherently.
"""

from __future__ import annotations

import json
import threading
from typing import Any

import foxglove
import orjson
from foxglove import messages as fm

from common.scenario import Scenario
from recorder.flight_log import FlightLog
from recorder.scene import SceneBuilder, StepView

SCENE_TOPIC = "/scene"
DEFAULT_PORT = 8765
"""Foxglove's conventional WebSocket port."""


def plot_topics(agents: tuple[str, ...]) -> list[str]:
    """Every plot channel of a flight of ``agents`` (recorder/scene.py's SceneBuilder.plots)."""
    per_agent = [f"/plot/{kind}/{a}" for kind in ("control", "solve", "estimate") for a in agents]
    return ["/plot/tracking", "/plot/pairs", "/plot/separation", *per_agent]


class _SceneWatch(foxglove.ServerListener):
    """Tells when a viewer subscribes to the scene."""

    def __init__(self, watched: threading.Event) -> None:
        self._watched = watched

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == SCENE_TOPIC:
            self._watched.set()


def plot_schema(topic: str) -> dict[str, Any]:
    """The JSON Schema of a plot channel: a time and numbers (units in the field names)."""
    return {
        "type": "object",
        "description": f"formation plot {topic}: t_s is simulated time (s)",
        "properties": {"t_s": {"type": "number", "description": "simulated time (s)"}},
        "additionalProperties": {"type": "number"},
    }


class LiveView:
    """Foxglove channels of one flight; a WebSocket server on ``port`` when given (0: any
    free port, see :attr:`port`), the flight log when given."""

    def __init__(
        self, scenario: Scenario, flight: FlightLog | None, port: int | None = None, host: str = "127.0.0.1"
    ) -> None:
        self.builder = SceneBuilder(scenario)
        self._flight = flight
        self._context = foxglove.Context()  # ours alone: no global state shared with others
        self._channels: dict[str, foxglove.Channel] = {}
        scene_schema = fm.SceneUpdate.get_schema()
        self._scene_schema = foxglove.Schema(
            name=scene_schema.name, encoding=scene_schema.encoding, data=scene_schema.data
        )
        self._add(SCENE_TOPIC, self._scene_schema, "protobuf")
        for topic in plot_topics(scenario.agents.ids):  # all at once: a viewer sees them on connecting
            self._add(topic, plot_schema(topic), "json")
        self._server = None
        self.watched = threading.Event()
        """Set when a viewer subscribes to the scene."""
        if port is not None:
            self._server = foxglove.start_server(
                name=f"quad-formation {scenario.name}",
                host=host,
                port=port,
                context=self._context,
                server_listener=_SceneWatch(self.watched),
            )
        self.frames = 0

    @property
    def port(self) -> int | None:
        """The WebSocket server's port (None without one)."""
        return None if self._server is None else self._server.port

    def _add(self, topic: str, schema: foxglove.Schema | dict, encoding: str) -> foxglove.Channel:
        channel = foxglove.Channel(topic, schema=schema, message_encoding=encoding, context=self._context)
        self._channels[topic] = channel
        if self._flight is not None:
            if isinstance(schema, dict):
                self._flight.add_channel(
                    topic,
                    f"formation.plot{topic.replace('/', '.')}",
                    "jsonschema",
                    json.dumps(schema).encode(),
                    "json",
                )
            else:
                self._flight.add_channel(topic, schema.name, schema.encoding, bytes(schema.data), encoding)
        return channel

    def publish(self, view: StepView) -> None:
        """One step's scene and plots, live and into the flight log."""
        stamp = max(0, round(view.t_s * 1e9))
        self._log(SCENE_TOPIC, self.builder.scene(view).encode(), stamp, view.t_s)
        for topic, record in self.builder.plots(view).items():
            self._log(topic, orjson.dumps(record), stamp, view.t_s)
        self.frames += 1

    def _log(self, topic: str, data: bytes, stamp_ns: int, t_s: float) -> None:
        self._channels[topic].log(data, log_time=stamp_ns)
        if self._flight is not None:
            self._flight.write_bytes(topic, t_s, data)

    def close(self) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None
