"""Named counts shared by Zenoh's callback threads and a process's main loop."""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable


class Counters:
    """Named counts (messages sent by kind, ...); thread-safe."""

    def __init__(self) -> None:
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def add(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counts[name] += n

    def snapshot(self, plus: str | None = None) -> dict[str, int]:
        """Every count now; with ``plus``, that one as it will be once counted (a message
        that reports the counts and is counted itself)."""
        with self._lock:
            out = dict(self._counts)
        if plus is not None:
            out[plus] = out.get(plus, 0) + 1
        return out

    def counting(self, name: str, put: Callable[[bytes], object]) -> Callable[[bytes], None]:
        """``put``, counting each payload it puts under ``name``."""

        def counted(payload: bytes) -> None:
            put(payload)
            self.add(name)

        return counted
