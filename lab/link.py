"""A link emulator for the network lab: delay and loss between two interfaces, in userspace.

This kernel has no netem qdisc, so a host's link in the lab runs through a forwarder: two
AF_PACKET sockets, one on each side of the host's link, copy every frame across after
``delay_ms`` and drop it with probability ``loss`` (each direction its own seeded stream).
The sockets carry the virtio-net header (PACKET_VNET_HDR), so a frame the sender left with
a partial checksum (veth's offload) is completed by the kernel on the way out, as it
would be on the wire.

    python -m lab.link IF_A IF_B CONTROL_FILE

``CONTROL_FILE`` holds ``{"delay_ms": D, "loss": P, "up": true, "version": V}`` and is
re-read every 10 ms, so a test changes a link mid-flight by rewriting it
(``netlab.set_link``).  Once the forwarder acts under a state it writes its version to
``CONTROL_FILE.applied``: whoever changed the link knows when the change is in force (the
lab holds the flight until then).  A cut also loses the frames still in the delay queue,
as a cut wire does.
"""

from __future__ import annotations

import contextlib
import heapq
import json
import os
import select
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ETH_P_ALL = 0x0003
SOL_PACKET = 263
PACKET_VNET_HDR = 15
FRAME_MAX = 65536 + 10
REREAD_S = 0.01
"""How often the forwarder re-reads its control file (s)."""


@dataclass(frozen=True)
class LinkState:
    """What the link does now: one-way delay (ms), loss probability, up or cut; ``version``
    counts the changes (the forwarder acknowledges each)."""

    delay_ms: float = 0.0
    loss: float = 0.0
    up: bool = True
    version: int = 0

    @staticmethod
    def read(path: Path) -> LinkState:
        try:
            doc = json.loads(path.read_text())
            return LinkState(
                float(doc.get("delay_ms", 0.0)),
                float(doc.get("loss", 0.0)),
                bool(doc.get("up", True)),
                int(doc.get("version", 0)),
            )
        except (OSError, ValueError, TypeError):
            return LinkState()

    def write(self, path: Path) -> None:
        doc = {"delay_ms": self.delay_ms, "loss": self.loss, "up": self.up, "version": self.version}
        _write_atomic(path, json.dumps(doc))


def applied_path(control: Path) -> Path:
    """Where the forwarder of ``control`` writes the version it acts under."""
    return control.with_name(control.name + ".applied")


def applied_version(control: Path) -> int | None:
    """The version of the state the forwarder acts under, None before it has started."""
    try:
        return int(applied_path(control).read_text())
    except (OSError, ValueError):
        return None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(text)
    tmp.replace(path)  # atomic: a reader never reads half a file


def _socket(interface: str) -> socket.socket:
    s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    s.setsockopt(SOL_PACKET, PACKET_VNET_HDR, 1)
    s.bind((interface, 0))
    s.setblocking(False)
    return s


def forward(a: str, b: str, control: Path, seed: int = 0) -> None:
    """Copy frames a <-> b under the control file's state, until killed."""
    socks = {a: _socket(a), b: _socket(b)}
    other = {a: socks[b], b: socks[a]}
    rng = {a: np.random.default_rng([seed, 1]), b: np.random.default_rng([seed, 2])}
    state, read_at = LinkState.read(control), time.monotonic()
    _write_atomic(applied_path(control), str(state.version))
    queue: list[tuple[float, int, socket.socket, bytes]] = []  # (due, order, out, frame)
    order = 0
    by_fd = {s.fileno(): name for name, s in socks.items()}
    while True:
        now = time.monotonic()
        if now - read_at > REREAD_S:
            new, read_at = LinkState.read(control), now
            if new.version != state.version:
                if not new.up:
                    queue.clear()  # in flight on a wire that is cut: lost
                state = new
                _write_atomic(applied_path(control), str(state.version))
        timeout = max(0.0, queue[0][0] - now) if queue else REREAD_S
        ready, _, _ = select.select(list(socks.values()), [], [], min(timeout, REREAD_S))
        for sock in ready:
            name = by_fd[sock.fileno()]
            while True:
                try:
                    frame = sock.recv(FRAME_MAX)
                except BlockingIOError:
                    break
                if not state.up or (state.loss > 0 and rng[name].random() < state.loss):
                    continue
                order += 1
                heapq.heappush(queue, (time.monotonic() + state.delay_ms / 1e3, order, other[name], frame))
        now = time.monotonic()
        while queue and queue[0][0] <= now:
            _, _, out, frame = heapq.heappop(queue)
            with contextlib.suppress(OSError):  # the other side is down: lost, as on a cut wire
                out.send(frame)


def main() -> None:
    a, b, control = sys.argv[1], sys.argv[2], Path(sys.argv[3])
    forward(a, b, control, seed=int(sys.argv[4]) if len(sys.argv) > 4 else 0)


if __name__ == "__main__":
    main()
