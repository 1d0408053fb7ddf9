"""Who is alive in a run, learned from Zenoh liveliness tokens (not from timeouts), their
lost changes repaired by asking (runtime/liveliness.py)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import zenoh

from common import names
from runtime import wire
from runtime.bus import Keys
from runtime.liveliness import LiveSet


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
        self._tokens = LiveSet(session, keys.all("alive"), self._change)

    def _change(self, key: str, arrived: bool) -> None:
        name = self._keys.last_segment(key)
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

    def wait_gone(self, name: str, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Block until ``name`` is not alive (True), ``timeout_s`` (s) has passed or ``stop``
        is set (False)."""
        with self.changed:
            return (
                self.changed.wait_for(
                    lambda: name not in self._alive or (stop is not None and stop.is_set()), timeout=timeout_s
                )
                and name not in self._alive
            )

    def undeclare(self) -> None:
        self._tokens.close()


LINGER_S = 30.0
"""How long the plant and the agents stay after the end for the logger to write its files
and leave (s): the logger is the last of a mission to go, so `docker compose up
--exit-code-from logger` (which stops everything once any container exits) never cuts its
writing short."""
START_GRACE_S = 10.0
"""How long a process waits for a plant that left before the flight started (s): a plant
that goes before step 0 has aborted (its abort event may be lost on a bad link), and no
partition before the start is worth the minute of the start timeout."""


class PlantWatch:
    """Whether the mission is lost from this process's side: the plant said so (an
    ``abort`` event), or its liveliness has been gone longer than ``grace_s`` (s; a
    partition that heals within it is survived, a dead plant is not), or, before the
    flight has started (:meth:`started`), longer than ``start_grace_s``."""

    def __init__(self, grace_s: float, start_grace_s: float = START_GRACE_S) -> None:
        self.grace_s = grace_s
        self.start_grace_s = min(start_grace_s, grace_s)
        # made once the plant has answered: absent until its token is seen (a token that never
        # gets through a bad link is a plant gone from the start)
        self._gone_at: float | None = time.monotonic()
        self._aborted: str | None = None
        self._started = False

    def started(self) -> None:
        """The flight is under way (its first measurement or start event came)."""
        self._started = True

    def changed(self, name: str, arrived: bool) -> None:
        """A presence change (Presence's ``on_change``)."""
        if name == names.PLANT:
            self._gone_at = None if arrived else time.monotonic()

    def event(self, msg: wire.Event) -> None:
        """A mission event: ``abort`` carries the plant's reason; ``start`` starts the flight."""
        if msg.event == "abort":
            self._aborted = f"the plant aborted the mission ({msg.detail.get('reason', 'no reason given')})"
        elif msg.event == "start":
            self.started()

    def lost(self) -> str | None:
        """Why the mission is lost, or None while it may still fly."""
        if self._aborted is not None:
            return self._aborted
        gone = self._gone_at
        grace = self.grace_s if self._started else self.start_grace_s
        if gone is not None and time.monotonic() - gone > grace:
            when = "" if self._started else " before the flight started"
            return f"the plant left{when} {grace:.0f} s ago and has not come back"
        return None
