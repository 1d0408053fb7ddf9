"""Who leads, agreed without a vote.

The leader holds a liveliness token ``formation/<run>/leader/<id>``.  When the leader
leaves (its tokens vanish), every agent picks the same successor: the next live agent
after it in the scenario's succession order.  The successor claims the token; an agent
that starts late (or comes back) learns the current leader from the token's history and
joins as a follower.  Once settled, an agent takes a claim only from the leader it knows
or, when that leader is gone, from its rightful successor: a claim without a vacancy (an
agent's own certificate lets it declare ``leader/<itself>``) is ignored and counted.
"""

from __future__ import annotations

import logging
import threading
import time

import zenoh

from common.bus import Keys
from common.presence import Presence
from common.succession import rightful_claim, successor


class Leadership:
    """This agent's view of the current leader; thread-safe."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        me: str,
        succession: tuple[str, ...],
        presence: Presence,
        log: logging.Logger,
    ) -> None:
        self._session = session
        self._keys = keys
        self._me = me
        self._succession = succession
        self._presence = presence
        self._log = log
        self._lock = threading.Lock()
        self._current = succession[0]
        self._claimed: set[str] = set()  # leader tokens seen alive
        self._token = None
        self._frozen = False
        self._settled = False
        self.ignored_claims = 0
        self._sub = session.liveliness().declare_subscriber(keys.all("leader"), self._sample, history=True)

    def current(self) -> str:
        with self._lock:
            return self._current

    def settle(self, wait_s: float = 0.5) -> None:
        """At start: learn an existing leader from the tokens' history, or claim the lead if
        this agent is first in succession and nobody holds it."""
        deadline = time.monotonic() + wait_s
        try:
            while time.monotonic() < deadline:
                with self._lock:
                    if self._claimed:
                        return
                time.sleep(0.02)
            self.claim_if_mine()
        finally:
            with self._lock:
                self._settled = True

    def claim_if_mine(self) -> None:
        with self._lock:
            mine = self._current == self._me and self._token is None
        if mine:
            self._token = self._session.liveliness().declare_token(self._keys.leader(self._me))
            self._log.info("leading the formation")

    def freeze(self) -> None:
        """The mission is over: agents leaving now are shutting down, not failing."""
        with self._lock:
            self._frozen = True

    def departed(self, name: str) -> None:
        """``name``'s liveliness is gone: if it led, pass the lead on."""
        with self._lock:
            if name != self._current or self._frozen:
                return
            alive = self._presence.alive() - {name}
            nxt = successor(self._succession, name, alive | {self._me})
            if nxt is None:
                return
            self._current = nxt
        self._log.info("leader %s left; %s leads now", name, nxt)
        self.claim_if_mine()

    def _sample(self, sample: zenoh.Sample) -> None:
        name = self._keys.last_segment(str(sample.key_expr))
        if name not in self._succession:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            with self._lock:
                if self._settled and not self._rightful(name):
                    self.ignored_claims += 1
                    ignored = True
                else:
                    ignored = False
                    self._claimed.add(name)
                    changed = name != self._current
                    self._current = name
            if ignored:
                self._log.warning("ignoring %s's claim to lead: %s leads", name, self._current)
            elif changed:
                self._log.info("%s leads the formation", name)
        else:
            with self._lock:
                self._claimed.discard(name)
            self.departed(name)

    def _rightful(self, claimant: str) -> bool:
        """A claim by the leader we know, or by its successor once it is gone (lock held)."""
        return rightful_claim(claimant, self._current, self._succession, self._presence.alive())

    def close(self) -> None:
        self._sub.undeclare()  # first: our own token's departure is no handover
        if self._token is not None:
            self._token.undeclare()
