"""Who is alive in a run, learned from Zenoh liveliness tokens (not from timeouts)."""

from __future__ import annotations

import threading
from collections.abc import Callable

import zenoh

from common.bus import Keys


class Presence:
    """The set of live process names under ``formation/<run>/alive/*``.

    ``changed`` is notified on every arrival or departure so waiting loops wake up.
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        on_change: Callable[[str, bool], None] | None = None,
    ) -> None:
        self._keys = keys
        self._alive: set[str] = set()
        self.changed = threading.Condition()
        self._on_change = on_change
        self._sub = session.liveliness().declare_subscriber(keys.all("alive"), self._sample, history=True)

    def _sample(self, sample: zenoh.Sample) -> None:
        name = self._keys.last_segment(str(sample.key_expr))
        arrived = sample.kind == zenoh.SampleKind.PUT
        with self.changed:
            before = name in self._alive
            if arrived:
                self._alive.add(name)
            else:
                self._alive.discard(name)
            self.changed.notify_all()
        if self._on_change is not None and before != arrived:
            self._on_change(name, arrived)

    def alive(self) -> frozenset[str]:
        with self.changed:
            return frozenset(self._alive)

    def is_alive(self, name: str) -> bool:
        with self.changed:
            return name in self._alive

    def wait_for(self, names: set[str], timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until every name is alive; False on timeout or ``stop``."""
        with self.changed:
            return (
                self.changed.wait_for(
                    lambda: names <= self._alive or (stop is not None and stop.is_set()), timeout=timeout_s
                )
                and names <= self._alive
            )

    def undeclare(self) -> None:
        self._sub.undeclare()
