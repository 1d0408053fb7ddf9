"""A Foxglove WebSocket client (protocol ``foxglove.sdk.v1``): ``python -m recorder.viewer``.

It connects to a live mission's view (``formation up --live``), subscribes to every channel
advertised, decodes each message (protobuf with the advertised schema, JSON otherwise) and
keeps them by topic; on exit it prints how many it got per topic.  The tests and
``bench/mission.py --viewer`` use it as the viewer Foxglove would be, and ``--flap-s``
makes it drop the connection and come back, ``--stall`` subscribe and never read again,
to show a viewer changes nothing.
"""

from __future__ import annotations

import argparse
import base64
import json
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.exceptions import WebSocketException
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
"""The server's binary opcode of a message: then u32 subscription id, u64 log time (ns)."""


def protobuf_class(schema_name: str, descriptor_set: bytes) -> type:
    """The message class of a protobuf schema (a Foxglove one), from its FileDescriptorSet."""
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(descriptor_set).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


@dataclass
class Viewer:
    """A Foxglove WebSocket client (protocol foxglove.sdk.v1) on its own thread: it
    subscribes to every channel advertised and keeps what it receives, decoded, by topic.
    ``flap_s``: it drops the connection after that long and comes back, until the end."""

    port: int
    flap_s: float | None = None
    received: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)
    """Topic -> (log time in ns, decoded message), in arrival order."""
    for_s: float = 120.0
    """Gives up (or stops coming back) after this long (s)."""
    stall: bool = False
    """Subscribe, then never read again (a viewer that hangs)."""
    connections: int = 0
    stop: threading.Event = field(default_factory=threading.Event)

    def start(self) -> threading.Thread:
        thread = threading.Thread(target=self._run, daemon=True)
        thread.start()
        return thread

    def _run(self) -> None:
        deadline = time.monotonic() + self.for_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            try:
                with connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL], open_timeout=2) as ws:
                    self.connections += 1
                    self._session(ws)
            except (OSError, TimeoutError, WebSocketException):  # not up yet, or gone at the end
                time.sleep(0.05)
            if self.flap_s is None and self.connections:
                return

    def _session(self, ws: ClientConnection) -> None:
        channels: dict[int, dict] = {}
        decoders: dict[int, object] = {}
        until = None if self.flap_s is None else time.monotonic() + self.flap_s
        while not self.stop.is_set() and (until is None or time.monotonic() < until):
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        sub_id = len(channels) + 1
                        channels[sub_id] = ch
                        if ch["encoding"] == "protobuf":
                            decoders[sub_id] = protobuf_class(
                                ch["schemaName"], base64.b64decode(ch["schema"])
                            )
                        subs.append({"id": sub_id, "channelId": ch["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    if self.stall:
                        self.stop.wait(self.for_s)
                        return
                continue
            op, sub_id, log_time = struct.unpack_from("<BIQ", frame)
            if op != MESSAGE_DATA or sub_id not in channels:
                continue
            payload = frame[13:]
            ch = channels[sub_id]
            decoded = decoders[sub_id].FromString(payload) if sub_id in decoders else json.loads(payload)
            self.received.setdefault(ch["topic"], []).append((log_time, decoded))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m recorder.viewer", description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, default=8765, help="the live view's port on 127.0.0.1")
    parser.add_argument("--flap-s", type=float, help="drop the connection after this long, and come back")
    parser.add_argument("--for-s", type=float, default=600.0, help="stop after this long (s)")
    parser.add_argument("--stall", action="store_true", help="subscribe, then never read (a hung viewer)")
    args = parser.parse_args(argv)
    viewer = Viewer(args.port, flap_s=args.flap_s, for_s=args.for_s, stall=args.stall)
    signal.signal(signal.SIGTERM, lambda *_: viewer.stop.set())
    signal.signal(signal.SIGINT, lambda *_: viewer.stop.set())
    thread = viewer.start()
    while thread.is_alive():
        thread.join(0.2)
    counts = {topic: len(msgs) for topic, msgs in sorted(viewer.received.items())}
    print(json.dumps({"connections": viewer.connections, "messages": counts}), flush=True)
    return 0 if viewer.connections else 1


if __name__ == "__main__":
    sys.exit(main())
