"""A mirror of the liveliness tokens under a key expression, reconciled by asking.

A liveliness subscriber hears tokens come and go as deltas.  A delta can be lost for good:
in the network lab a leader cut off for 2 s logged f1 neither leaving nor coming back (its
side of the link apparently never closed), and after the heal never heard of the claim and
the votes f1 and f2 had declared meanwhile: it led on beside its successor to the end.
So the mirror also asks for the tokens alive now (a liveliness query goes to the peers,
which answer from their own declarations) and applies the difference within what it asked
for: a token the answer holds and the mirror lacks has come; a token
the mirror holds and two complete answers in a row lack has gone.  What it asks for is
the consumer's ``scopes()``, key expressions within the mirror's: an insider may declare
thousands of tokens its certificate allows (``leader/f2/<any term>``), and a question
whose answer grows with them, asked by every process every second, stalled a mission (the
agents' own queries for plans waited behind them); the leadership asks only for the terms
that matter now.  An answer cut short by its timeout takes nothing away, and an answer
says nothing of a key the subscriber has heard of since the question was asked (the
answer may be older than that change).

It asks when a transport to another session opens or closes (a partition ends or begins:
when deltas are lost), at each of ``EVENT_ASK_DELAYS_S`` after the event, since a peer back
from a partition declares its tokens again over the new link a moment after it opens; and
every ``period_s`` besides (1 s), for a change lost with no transport event: in the lab the
cut leader's own side of its link may never close, so no event tells it of the heal.  A
5 s period (the asks are a 20-agent mission's 66 a second) once let such a leader fly a
whole fast lockstep flight on without stepping down, the suite beside a busy core
(docs/decisions.md, "At N = 20").

Changes are applied, and ``on_change(key, alive)`` called, on the mirror's own thread, in
the order they came, each once: a Zenoh thread only queues them, so it never waits on the
consumer's locks, and the consumer may call into Zenoh (declare, undeclare) from the
callback.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import zenoh

RESYNC_PERIOD_S = 1.0
"""How often the mirror asks for the tokens alive with no transport event (s): a change
lost without one is repaired within it."""
EVENT_ASK_DELAYS_S = (0.1, 1.0)
"""When the mirror asks after a transport opens or closes (s after the event)."""
QUERY_TIMEOUT_S = 0.5
"""How long one ask waits for its answers (s); one that takes longer removes nothing."""
MISSES_TO_DROP = 2
"""Complete answers in a row a token must be missing from before the mirror drops it."""


@dataclass(frozen=True)
class _Answer:
    """What an ask for ``scope`` found: the live keys, whether the answer is complete, when
    it was asked."""

    scope: str
    keys: frozenset[str]
    complete: bool
    asked_at: float

    def covers(self, key: str) -> bool:
        return zenoh.KeyExpr(self.scope).includes(zenoh.KeyExpr(key))


class LiveSet:
    """The keys of the live tokens matching ``key_expr``: a subscriber with history, and an
    ask for each of ``scopes()`` (default: ``key_expr`` whole) that repairs lost changes,
    after each transport event and every ``period_s`` (s; 0 or less: only :meth:`resync`
    asks).
    ``on_change(key, alive)`` runs on the mirror's thread, never two at once."""

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        on_change: Callable[[str, bool], None],
        *,
        period_s: float = RESYNC_PERIOD_S,
        log: logging.Logger | None = None,
        scopes: Callable[[], Iterable[str]] | None = None,
    ) -> None:
        self._session = session
        self._key_expr = key_expr
        self._on_change = on_change
        self._scopes = scopes or (lambda: (key_expr,))
        self._log = log or logging.getLogger(__name__)
        self._keys: set[str] = set()  # the dispatcher's alone: no lock
        self._heard_at: dict[str, float] = {}  # when the subscriber last changed each key
        self._missing: dict[str, int] = {}
        self.repaired = 0
        """Changes the asks found that the subscriber had not delivered."""
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._closed = threading.Event()
        self._dispatcher = threading.Thread(target=self._dispatch, name=f"liveset {key_expr}", daemon=True)
        self._dispatcher.start()
        self._sub = session.liveliness().declare_subscriber(key_expr, self._sample, history=True)
        self._asker: threading.Thread | None = None
        self._wake = threading.Condition()
        self._asks_due: list[float] = []  # monotonic s, after transport events
        if period_s > 0:
            self._asker = threading.Thread(target=self._ask_every, args=(period_s,), daemon=True)
            self._asker.start()
            self._transports = session.info.declare_transport_events_listener(self._transport_event)

    def _transport_event(self, _event: object) -> None:
        now = time.monotonic()
        with self._wake:
            self._asks_due.extend(now + d for d in EVENT_ASK_DELAYS_S)
            self._wake.notify()

    def _sample(self, sample: zenoh.Sample) -> None:
        self._events.put((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, time.monotonic()))

    def resync(self, scope: str | None = None, timeout_s: float = QUERY_TIMEOUT_S) -> bool:
        """Ask for the live tokens within ``scope`` (a key expression within the mirror's;
        default all of it) and have the difference applied (before the changes the
        subscriber delivers after this returns); False if the answer was cut short by
        ``timeout_s`` (s) or the session is closing (then it takes nothing away)."""
        scope = scope or self._key_expr
        asked_at = time.monotonic()
        try:
            replies = self._session.liveliness().get(scope, timeout=timeout_s)
            found = frozenset(str(r.ok.key_expr) for r in replies if r.ok is not None)
        except zenoh.ZError:
            return False  # the session is closing
        complete = time.monotonic() - asked_at < 0.9 * timeout_s
        done = threading.Event()
        self._events.put((_Answer(scope, found, complete, asked_at), done))
        done.wait(timeout=5.0)
        return complete

    def _ask_every(self, period_s: float) -> None:
        backstop = time.monotonic() + period_s
        while not self._closed.is_set():
            with self._wake:
                due = min([backstop, *self._asks_due])
                wait_s = due - time.monotonic()
                if wait_s > 0:
                    self._wake.wait(wait_s)
                    continue  # woken by an event (or the close): look again
                now = time.monotonic()
                self._asks_due = [t for t in self._asks_due if t > now]
            backstop = time.monotonic() + period_s
            for scope in self._scopes():
                if self._closed.is_set():
                    return
                self.resync(scope)

    def _dispatch(self) -> None:
        while True:
            event = self._events.get()
            if event is None:
                return
            try:
                if isinstance(event[0], _Answer):
                    self._reconcile(event[0])
                    event[1].set()
                else:
                    key, alive, at = event
                    self._heard_at[key] = at
                    self._apply(key, alive)
            except Exception:  # a consumer's bug must not stop every later change
                self._log.exception("liveliness change on %s not applied", self._key_expr)

    def _apply(self, key: str, alive: bool, *, repair: bool = False) -> None:
        if (key in self._keys) == alive:
            return
        if alive:
            self._keys.add(key)
        else:
            self._keys.discard(key)
        self._missing.pop(key, None)
        if repair:
            self.repaired += 1
            self._log.info("token %s %s (a change the subscriber missed)", key, "found" if alive else "gone")
        self._on_change(key, alive)

    def _reconcile(self, answer: _Answer) -> None:
        def unheard(key: str) -> bool:  # no change heard of since the question
            return self._heard_at.get(key, -1.0) < answer.asked_at

        for key in sorted(answer.keys - self._keys):
            if unheard(key):
                self._apply(key, True, repair=True)
        for key in answer.keys:
            self._missing.pop(key, None)
        if not answer.complete:
            return
        for key in sorted(self._keys - answer.keys):
            if not unheard(key) or not answer.covers(key):
                continue
            self._missing[key] = self._missing.get(key, 0) + 1
            if self._missing[key] >= MISSES_TO_DROP:
                self._apply(key, False, repair=True)

    def close(self) -> None:
        """Stop asking and hearing; no callback runs after this returns."""
        self._closed.set()
        self._sub.undeclare()
        if self._asker is not None:
            self._transports.undeclare()
            with self._wake:
                self._wake.notify()
            self._asker.join(timeout=2 * QUERY_TIMEOUT_S + 6.0)
        self._events.put(None)
        if self._dispatcher is not threading.current_thread():
            self._dispatcher.join(timeout=5.0)
