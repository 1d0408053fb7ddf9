"""Who leads: terms, a quorum, the succession order and vacancy votes
(runtime/succession.py has the rule).

The leader holds a liveliness token ``formation/<run>/leader/<id>/<term>``.  When the
leader leaves (its ``alive`` token vanishes), every agent that saw it go votes the vacancy
(``vote/<id>/<term>``) and computes the same next claim: the next live agent after it in
the scenario's succession order, for the next term, if a quorum of agents is alive.  That
successor declares its token; the others follow it.  A later term stands only with a
quorum of live votes for the term before it, so no agent takes the lead from a live
leader.  An agent that starts late (or comes back) takes the best admissible claim in the
tokens' history and joins as a follower.  Once settled, it takes only the claims the rule
lets stand (reconsidered as votes arrive: a claim may come before its votes); a leader
that sees a better claim than its own (it was cut off while the majority moved on)
withdraws its token and follows.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import zenoh

from runtime import wire
from runtime.bus import Keys
from runtime.liveliness import LiveSet
from runtime.presence import Presence
from runtime.succession import (
    Claim,
    ClaimBook,
    TokenJudge,
    Vote,
    admissible,
    better,
    log_ignored,
    next_claim,
    quorum,
    stands,
)
from runtime.throttle import LogThrottle

VOTE_GRACE_S = 2.0
"""How long a vacancy vote outlives its leader's return (s): longer than a claim made with it
takes to arrive, short enough that a stale vote never lends a later false claim a quorum."""


class Leadership:
    """This agent's view of the current leader; thread-safe.  ``reject`` counts a token
    whose key is not a claim or a vote (RejectCounter.reject)."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        me: str,
        succession: tuple[str, ...],
        presence: Presence,
        log: logging.Logger,
        reject: Callable[[str, wire.WireError], None] | None = None,
    ) -> None:
        self._session = session
        self._keys = keys
        self._me = me
        self._succession = succession
        self._presence = presence
        self._log = log
        self._reject = reject or (lambda where, error: None)
        self._throttle = LogThrottle()
        self._lock = threading.Lock()
        self._current = Claim(0, succession[0])
        # the last claim seen live and taken: _current may be one computed but not yet seen
        # (the successor's), which a cut-off agent may compute from a stale view
        self._confirmed = self._current
        self._seen = False  # a joining view has taken an admissible claim of the history
        self._book = ClaimBook(succession)
        self._followed: dict[str, Claim] = {}  # what each agent's latest plan says it follows
        self._token: zenoh.LivelinessToken | None = None
        self._mine: Claim | None = None
        self._my_votes: dict[int, zenoh.LivelinessToken] = {}
        self._withdrawals: dict[int, threading.Timer] = {}
        self._frozen = False
        self._settled = False
        self.ignored_claims = 0
        self._judge = TokenJudge(
            self._book, self._lock, succession, self._reject, lambda: self._current, self._consider
        )
        # votes first: a claim's votes are then mostly in before the claim itself
        self._vote_tokens = LiveSet(
            session, keys.votes, self._vote_changed, log=log, scopes=lambda: keys.vote_scopes(self._term())
        )
        self._claim_tokens = LiveSet(
            session,
            keys.leaders,
            self._claim_changed,
            log=log,
            scopes=lambda: keys.claim_scopes(self._term()),
        )

    def _term(self) -> int:
        """The term of the claim this view follows (what its mirrors ask about)."""
        with self._lock:
            return self._current.term

    def current(self) -> str:
        with self._lock:
            return self._current.agent

    def claim(self) -> Claim:
        """The claim this agent follows (or holds)."""
        with self._lock:
            return self._current

    def settle(self, wait_s: float = 0.5) -> None:
        """At start: learn an existing leader from the tokens' history, or claim the lead if
        this agent is first in succession and no admissible claim is held."""
        deadline = time.monotonic() + wait_s
        try:
            while time.monotonic() < deadline:
                with self._lock:
                    if self._seen:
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
        """``name``'s liveliness (its ``alive/`` token) is gone: if it led, vote the vacancy
        and pass the lead on (with a quorum).  A leader token going is no departure: its
        holder withdrew it."""
        with self._lock:
            if name != self._current.agent or self._frozen:
                return
            term = self._current.term
            alive = (self._presence.alive() | {self._me}) - {name}
            nxt = next_claim(self._current, self._succession, alive)
            if nxt is not None:
                self._current = nxt
        self._vote(term)
        if nxt is None:
            self._log.warning("leader %s left; no quorum of agents here: nobody takes the lead", name)
            return
        self._log.info("leader %s left; %s leads now (term %d)", name, nxt.agent, nxt.term)
        self._claim_if_mine()

    def arrived(self, name: str) -> None:
        """``name``'s liveliness is back.  If it is the leader this agent last saw lead and
        the successor it computed has not claimed (a partition that healed before anyone
        took the lead, or a view that lost the leader alone), follow it again; withdraw the
        vacancy vote :data:`VOTE_GRACE_S` later, unless the lead has passed by then (a claim
        already on its way still finds the vote it was made with)."""
        with self._lock:
            if name != self._confirmed.agent or self._frozen:
                return
            term = self._confirmed.term
            computed = self._current
            back = computed != self._confirmed and computed not in self._book.live
            if back:
                self._current = self._confirmed
            stale = self._votes_above(term)
            if term in self._my_votes and term not in self._withdrawals:
                timer = threading.Timer(VOTE_GRACE_S, self._withdraw, (term, name))
                timer.daemon = True
                self._withdrawals[term] = timer
                timer.start()
        for token in stale:
            token.undeclare()
        if back:
            self._log.info(
                "leader %s is back before %s claimed (term %d): following it again",
                name,
                computed.agent,
                computed.term,
            )

    def heard(self, sender: str, follows: tuple[int, str] | None) -> None:
        """``sender``'s plan says which claim it follows (the leadership in band, besides
        the tokens).  A claim better than ours that a quorum of the live agents follows, its
        claimant among them, is the majority's leader even if its token never reached us
        (seen in the lab: a leader cut off and healed heard of neither its successor's claim
        nor its votes, by subscriber or by query, though their plans came): follow it, and
        withdraw our own claim if it loses."""
        if follows is None or sender not in self._succession or follows[1] not in self._succession:
            return
        claim = Claim(*follows)
        with self._lock:
            self._followed[sender] = claim
            if self._frozen or not self._settled or not better(claim, self._current, self._succession):
                return
            alive = self._presence.alive() | {self._me}
            backers = {a for a, c in self._followed.items() if c == claim and a in alive}
            # the claimant among them: it holds the claim, not merely a view that computed it
            if claim.agent not in backers or not quorum(self._succession, backers):
                return
            stale, own = self._take(claim)
        self._log.warning(
            "%s follow %s (term %d), a quorum, though its claim never reached me: following it",
            ", ".join(sorted(backers)),
            claim.agent,
            claim.term,
        )
        self._taken(claim, stale, own, changed=True)

    def _take(self, claim: Claim) -> tuple[list[zenoh.LivelinessToken], zenoh.LivelinessToken | None]:
        """Follow ``claim`` from now on.  Call with the lock held; returns what to undeclare
        without it (:meth:`_taken`): our votes for later terms, and our own claim if it is
        another."""
        own = None
        if claim != self._current and self._mine is not None and self._mine != claim:
            own, self._token, self._mine = self._token, None, None
        self._current = self._confirmed = claim
        self._seen = True
        self._book.ignored.discard(claim)
        return self._votes_above(claim.term), own

    def _taken(
        self,
        claim: Claim,
        stale: list[zenoh.LivelinessToken],
        own: zenoh.LivelinessToken | None,
        *,
        changed: bool,
    ) -> None:
        """Undeclare what :meth:`_take` gave back, and say what changed."""
        for vote in stale:
            vote.undeclare()
        if own is not None:
            own.undeclare()
            self._log.warning("withdrawing my claim: %s leads (term %d)", claim.agent, claim.term)
        if changed:
            self._log.info("%s leads the formation (term %d)", claim.agent, claim.term)

    def _votes_above(self, term: int) -> list[zenoh.LivelinessToken]:
        """Take this agent's votes for terms after ``term``, the one it now follows: they were
        for leaders it computed and no longer follows, and must lend no later claim a
        quorum.  Call with the lock held; undeclare what it returns without it."""
        stale = [t for t in self._my_votes if t > term]
        return [self._my_votes.pop(t) for t in stale]

    def _withdraw(self, term: int, name: str) -> None:
        with self._lock:
            self._withdrawals.pop(term, None)
            if self._current.term != term or not self._presence.is_alive(name):
                return  # the lead passed, or the leader went again: the vacancy stands
            token = self._my_votes.pop(term, None)
        if token is not None:
            token.undeclare()
            self._log.info("leader %s is back: vacancy vote withdrawn (term %d)", name, term)

    def _vote(self, term: int) -> None:
        with self._lock:
            if term in self._my_votes:
                return
        token = self._session.liveliness().declare_token(self._keys.vote(Vote(term, self._me)))
        with self._lock:
            self._my_votes[term] = token

    def _vote_changed(self, key: str, alive: bool) -> None:
        self._judge.vote_changed(self._keys.vote_of(key), key, alive)

    def _claim_changed(self, key: str, alive: bool) -> None:
        self._judge.claim_changed(self._keys.claim_of(key), key, alive)

    def _consider(self, claim: Claim) -> bool:
        """Take ``claim`` if the rule lets it stand (True), else ignore it (counted once)."""
        with self._lock:
            if claim not in self._book.live:
                return False
            if self._settled and claim.agent != self._me and not self._presence.is_alive(claim.agent):
                # its holder has gone and its token not yet (the two go apart): no claim to
                # take back, nor to count as forged; its holder's return is arrived()'s
                return False
            votes = self._book.votes
            if not self._settled:  # joining: the best admissible claim of the history
                taken = admissible(claim, self._succession, votes) and (
                    not self._seen or claim == self._current or better(claim, self._current, self._succession)
                )
            else:
                alive = self._presence.alive()
                # the claim it computed itself from a vacancy it saw needs no one else's vote
                taken = claim == self._current or stands(
                    claim, self._confirmed, self._succession, alive, votes
                )
            changed = taken and claim != self._current
            first_ignored = not taken and self._book.ignore(claim)
            if taken:
                stale, own = self._take(claim)
            elif first_ignored:
                self.ignored_claims += 1
            current = self._current
        if taken:
            self._taken(claim, stale, own, changed=changed)
        elif first_ignored:
            log_ignored(self._log, self._throttle, claim, current)
        return taken

    def close(self) -> None:
        self._claim_tokens.close()  # first: our own token's departure is no handover
        self._vote_tokens.close()
        with self._lock:
            token, self._token = self._token, None
            votes, self._my_votes = list(self._my_votes.values()), {}
            timers, self._withdrawals = list(self._withdrawals.values()), {}
        for timer in timers:
            timer.cancel()
        for t in [token, *votes]:
            if t is not None:
                t.undeclare()
