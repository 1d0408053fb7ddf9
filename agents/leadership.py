"""Who leads, agreed without a vote: terms, a quorum and the succession order
(common/succession.py has the rule).

The leader holds a liveliness token ``formation/<run>/leader/<id>/<term>``.  When the
leader leaves (its tokens vanish), every agent computes the same next claim: the next
live agent after it in the scenario's succession order, for the next term, if a quorum
of agents is alive.  That successor declares its token; the others follow it.  An agent
that starts late (or comes back) takes the best claim in the tokens' history and joins
as a follower.  Once settled, it takes only the claims the rule lets stand; a leader
that sees a better claim than its own (it was cut off while the majority moved on)
withdraws its token and follows.
"""

from __future__ import annotations

import logging
import threading
import time

import zenoh

from common.bus import Keys
from common.presence import Presence
from common.succession import Claim, better, next_claim, stands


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
        self._current = Claim(0, succession[0])
        # the last claim seen live and taken: _current may be one computed but not yet seen
        # (the successor's), which a cut-off agent may compute from a stale view
        self._confirmed = self._current
        self._live: set[Claim] = set()  # leader tokens seen alive
        self._token: zenoh.LivelinessToken | None = None
        self._mine: Claim | None = None
        self._frozen = False
        self._settled = False
        self.ignored_claims = 0
        self._sub = session.liveliness().declare_subscriber(keys.leaders, self._sample, history=True)

    def current(self) -> str:
        with self._lock:
            return self._current.agent

    def claim(self) -> Claim:
        """The claim this agent follows (or holds)."""
        with self._lock:
            return self._current

    def settle(self, wait_s: float = 0.5) -> None:
        """At start: learn an existing leader from the tokens' history, or claim the lead if
        this agent is first in succession and nobody holds it."""
        deadline = time.monotonic() + wait_s
        try:
            while time.monotonic() < deadline:
                with self._lock:
                    if self._live:
                        return
                time.sleep(0.02)
            self._claim_if_mine()
        finally:
            with self._lock:
                self._settled = True

    def _claim_if_mine(self) -> None:
        with self._lock:
            claim = self._current
            if claim.agent != self._me or self._mine == claim:
                return
            old, self._token, self._mine = self._token, None, claim
        if old is not None:
            old.undeclare()
        token = self._session.liveliness().declare_token(self._keys.leader(claim))
        with self._lock:
            self._token = token
        self._log.info("leading the formation (term %d)", claim.term)

    def freeze(self) -> None:
        """The mission is over: agents leaving now are shutting down, not failing."""
        with self._lock:
            self._frozen = True

    def departed(self, name: str) -> None:
        """``name``'s liveliness (its ``alive/`` token) is gone: if it led, pass the lead on
        (with a quorum).  A leader token going is no departure: its holder withdrew it."""
        with self._lock:
            if name != self._current.agent or self._frozen:
                return
            alive = (self._presence.alive() | {self._me}) - {name}
            nxt = next_claim(self._current, self._succession, alive)
            if nxt is None:
                self._log.warning("leader %s left; no quorum of agents here: nobody takes the lead", name)
                return
            self._current = nxt
        self._log.info("leader %s left; %s leads now (term %d)", name, nxt.agent, nxt.term)
        self._claim_if_mine()

    def _sample(self, sample: zenoh.Sample) -> None:
        claim = self._keys.claim_of(str(sample.key_expr))
        if claim is None or claim.agent not in self._succession:
            return
        if sample.kind != zenoh.SampleKind.PUT:
            with self._lock:
                self._live.discard(claim)
            return
        with self._lock:
            self._live.add(claim)
            if not self._settled:  # joining: the best claim of the history
                taken = self._current == Claim(0, self._succession[0]) or better(
                    claim, self._current, self._succession
                )
            else:
                alive = self._presence.alive()
                taken = claim == self._current or stands(claim, self._confirmed, self._succession, alive)
            changed = taken and claim != self._current
            if taken:
                self._current = self._confirmed = claim
            else:
                self.ignored_claims += 1
            withdraw = changed and self._mine is not None and self._mine != claim
            token = self._token if withdraw else None
            if withdraw:
                self._token, self._mine = None, None
        if token is not None:
            token.undeclare()
            self._log.warning("withdrawing my claim: %s leads (term %d)", claim.agent, claim.term)
        if changed:
            self._log.info("%s leads the formation (term %d)", claim.agent, claim.term)
        elif not taken:
            self._log.warning(
                "ignoring %s's claim to lead (term %d): %s leads (term %d)",
                claim.agent,
                claim.term,
                self._current.agent,
                self._current.term,
            )

    def close(self) -> None:
        self._sub.undeclare()  # first: our own token's departure is no handover
        with self._lock:
            token, self._token = self._token, None
        if token is not None:
            token.undeclare()
