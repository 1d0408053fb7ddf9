"""Lossy, late links for fault studies: drop a fraction of messages, delay the rest.

Applied on the sending side to the control loop's links (measurements, controls, plans);
ground truth and events stay reliable, since they score the mission rather than fly it.
Seeded per process, so a run with the same seed loses the same messages.
"""

from __future__ import annotations

import queue
import threading
import time
import zlib
from collections.abc import Callable

import numpy as np


class LossyLink:
    """Sends through ``put`` with probability 1 - ``drop``, each ``delay_ms`` late."""

    def __init__(self, drop: float, delay_ms: float, seed: int, name: str) -> None:
        if not 0.0 <= drop <= 1.0:
            raise ValueError(f"drop: must be a probability in [0, 1], got {drop}")
        if delay_ms < 0:
            raise ValueError(f"delay_ms: must be >= 0, got {delay_ms}")
        self.drop = drop
        self.delay_s = delay_ms / 1e3
        self._rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
        self.dropped = 0
        self.sent = 0
        self._queue: queue.Queue[tuple[float, Callable[[bytes], None], bytes] | None] = queue.Queue()
        self._worker: threading.Thread | None = None
        if self.delay_s > 0:
            self._worker = threading.Thread(target=self._deliver, name="lossy-link", daemon=True)
            self._worker.start()

    @property
    def active(self) -> bool:
        return self.drop > 0 or self.delay_s > 0

    def put(self, send: Callable[[bytes], None], payload: bytes) -> None:
        """Send ``payload`` with ``send`` (a publisher's put), or lose it."""
        if self.drop and self._rng.random() < self.drop:
            self.dropped += 1
            return
        self.sent += 1
        if self._worker is None:
            send(payload)
        else:
            self._queue.put((time.monotonic() + self.delay_s, send, payload))

    def _deliver(self) -> None:
        while (item := self._queue.get()) is not None:
            due, send, payload = item
            time.sleep(max(0.0, due - time.monotonic()))
            send(payload)

    def close(self) -> None:
        """Stop the delay thread; messages still in flight are lost, as on a real link."""
        if self._worker is not None:
            self._queue.put(None)
            self._worker.join(timeout=1.0)
