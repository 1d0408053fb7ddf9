"""Repeated warnings, throttled: a flood of bad input must not become a flood of log lines."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

DEFAULT_INTERVAL_S = 5.0


class LogThrottle:
    """At most one line per source per ``interval_s`` (s); the lines held back in between
    are counted and reported with the source's next line.  Thread-safe."""

    def __init__(
        self, interval_s: float = DEFAULT_INTERVAL_S, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.interval_s = interval_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}
        self._lock = threading.Lock()

    def due(self, source: str) -> int | None:
        """None: hold this line back (it is counted); else write it now, with the number of
        lines held back for ``source`` since its last one."""
        now = self._clock()
        with self._lock:
            last = self._last.get(source)
            if last is not None and now - last < self.interval_s:
                self._held[source] = self._held.get(source, 0) + 1
                return None
            self._last[source] = now
            return self._held.pop(source, 0)


def held_note(held: int) -> str:
    """The suffix of a throttled line: how many like it were held back."""
    return f" ({held} more like it not logged)" if held else ""
