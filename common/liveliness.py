"""A mirror of the liveliness tokens under a key expression, reconciled by asking.

A liveliness subscriber hears tokens come and go as deltas.  A delta can be lost for good:
in the network lab a leader cut off for 2 s logged f1 neither leaving nor coming back (its
side of the link apparently never closed), and after the heal never heard of the claim and
the votes f1 and f2 had declared meanwhile: it led on beside its successor to the end.
So the mirror also asks, every ``period_s``, for the tokens alive now (a liveliness query
goes to the peers, which answer from their own declarations) and applies the difference: a token the answer
holds and the mirror lacks has come; a token the mirror holds and two complete answers in
a row lack has gone.  An answer cut short by its timeout takes nothing away.

The callback sees each key's changes in order and once: ``on_change(key, alive)``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

RESYNC_PERIOD_S = 1.0
"""How often the mirror asks for the tokens alive (s): a lost token is learnt within it."""
QUERY_TIMEOUT_S = 0.5
"""How long one ask waits for its answers (s); one that takes longer removes nothing."""
MISSES_TO_DROP = 2
"""Complete answers in a row a token must be missing from before the mirror drops it."""


class LiveSet:
    """The keys of the live tokens matching ``key_expr``: a subscriber with history, and a
    background ask every ``period_s`` (s; 0 or less: never) that repairs lost deltas.
    ``on_change(key, alive)`` runs on a Zenoh thread or the mirror's own, never two at once,
    under the mirror's lock: it must not wait on a thread that may be in another callback."""

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        on_change: Callable[[str, bool], None],
        *,
        period_s: float = RESYNC_PERIOD_S,
        log: logging.Logger | None = None,
    ) -> None:
        self._session = session
        self._key_expr = key_expr
        self._on_change = on_change
        self._log = log
        self._lock = threading.RLock()  # re-entrant: a callback may undeclare a token of ours
        self._keys: set[str] = set()
        self._missing: dict[str, int] = {}
        self.repaired = 0
        """Changes the asks found that the subscriber had not delivered."""
        self._closed = threading.Event()
        self._sub = session.liveliness().declare_subscriber(key_expr, self._sample, history=True)
        self._thread: threading.Thread | None = None
        if period_s > 0:
            self._thread = threading.Thread(
                target=self._run, args=(period_s,), name=f"liveset {key_expr}", daemon=True
            )
            self._thread.start()

    def _sample(self, sample: zenoh.Sample) -> None:
        self._apply(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def _apply(self, key: str, alive: bool, *, repair: bool = False) -> None:
        with self._lock:
            if self._closed.is_set() or (key in self._keys) == alive:
                return
            if alive:
                self._keys.add(key)
            else:
                self._keys.discard(key)
            self._missing.pop(key, None)
            if repair:
                self.repaired += 1
                if self._log is not None:
                    self._log.info(
                        "token %s %s (a change the subscriber missed)", key, "found" if alive else "gone"
                    )
            self._on_change(key, alive)

    def resync(self, timeout_s: float = QUERY_TIMEOUT_S) -> bool:
        """Ask for the live tokens and apply the difference; False if the answer was cut short
        by ``timeout_s`` (s) or the session is closing (then nothing is taken away)."""
        began = time.monotonic()
        try:
            replies = self._session.liveliness().get(self._key_expr, timeout=timeout_s)
            found = {str(r.ok.key_expr) for r in replies if r.ok is not None}
        except zenoh.ZError:
            return False  # the session is closing
        complete = time.monotonic() - began < 0.9 * timeout_s
        with self._lock:
            for key in sorted(found - self._keys):
                self._apply(key, True, repair=True)
            if not complete:
                return False
            for key in sorted(self._keys - found):
                self._missing[key] = self._missing.get(key, 0) + 1
                if self._missing[key] >= MISSES_TO_DROP:
                    self._apply(key, False, repair=True)
            for key in found:
                self._missing.pop(key, None)
        return True

    def _run(self, period_s: float) -> None:
        while not self._closed.wait(period_s):
            self.resync()

    def close(self) -> None:
        """Stop asking and hearing; no callback runs after this returns."""
        self._closed.set()
        self._sub.undeclare()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2 * QUERY_TIMEOUT_S + 1.0)
        with self._lock:  # a callback under way ends before close returns
            pass
