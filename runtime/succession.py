"""Who may lead: terms, the scenario's succession order and the vacancy votes
(agents/leadership.py acts on it; the logger records by it).

The rule (docs/architecture.md, "Leadership"):

- A claim is (term, agent), held as the liveliness token ``leader/<agent>/<term>``.  The
  first leader of a flight, the first of the succession order, claims term 0; a term-0
  claim by anyone else is never genuine.
- An agent that loses the liveliness of the leader it follows (term t) **votes** the
  vacancy: the liveliness token ``vote/<itself>/<t>``, which only its own certificate may
  declare.  It withdraws the vote if that leader comes back while it still follows it
  (a partition that healed before anyone took the lead).
- When the leader is gone, the next live agent after it in the succession order claims
  the next term, but only if it sees a **quorum**: more than half of the deployment's
  agents alive (itself included).  A partitioned minority therefore never claims, and
  cannot override the majority's leader when the partition heals.
- A term t >= 1 is **admissible** only with a quorum of live votes for t - 1 (Raft's
  pre-vote): the lead changes hands only when a majority has itself lost the leader, so a
  compromised successor cannot seize it from a live leader, before the start or after.
- A settled view takes an admissible claim that is (a) the one it holds, (b) of the same
  term by an agent earlier in the succession order (two successors that claimed at once:
  the earlier wins), or (c) of a later term by the successor of the leader it holds (the
  lead passed while it could not see it: a partition healing, an agent coming back).  A
  joining view takes the best admissible claim of the history.  Anything else is ignored
  and counted: an older term (a leader returning from a minority), or a claim without a
  vacancy (an agent's own certificate lets it declare ``leader/<itself>/*``).
- A claimant that takes a better claim than its own withdraws its token at once.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass, field
from typing import TypeVar

from runtime.throttle import LogThrottle, held_note
from runtime.wire.codecs import WireError


@dataclass(frozen=True, order=False)
class Claim:
    """A claim to lead: ``agent`` for ``term`` (0 for the flight's first leader)."""

    term: int
    agent: str


@dataclass(frozen=True)
class Vote:
    """``agent`` has lost the liveliness of the leader of ``term``."""

    term: int
    agent: str


def vacant(term: int, votes: Iterable[Vote], succession: tuple[str, ...]) -> bool:
    """Whether a quorum of the deployment's agents votes the leader of ``term`` gone."""
    return quorum(succession, {v.agent for v in votes if v.term == term})


def admissible(claim: Claim, succession: tuple[str, ...], votes: Iterable[Vote]) -> bool:
    """Whether ``claim`` can be genuine: the first leader's term 0, or a later term whose
    vacancy (of the term before it) a quorum has voted."""
    if claim.term == 0:
        return claim.agent == succession[0]
    return vacant(claim.term - 1, votes, succession)


def successor(succession: tuple[str, ...], gone: str, alive: Iterable[str]) -> str | None:
    """The next agent after ``gone`` in ``succession`` (cyclic) that is alive, else None."""
    alive = frozenset(alive)
    i = succession.index(gone)
    for agent in succession[i + 1 :] + succession[:i]:
        if agent in alive:
            return agent
    return None


def quorum(succession: tuple[str, ...], alive: Iterable[str]) -> bool:
    """Whether more than half of the deployment's agents are among ``alive``."""
    return 2 * len(frozenset(alive) & frozenset(succession)) > len(succession)


def better(a: Claim, b: Claim, succession: tuple[str, ...]) -> bool:
    """``a`` beats ``b``: a later term, or the same term by an agent earlier in succession."""
    if a.term != b.term:
        return a.term > b.term
    return succession.index(a.agent) < succession.index(b.agent)


def stands(
    claim: Claim,
    current: Claim,
    succession: tuple[str, ...],
    alive: Iterable[str],
    votes: Iterable[Vote],
) -> bool:
    """Whether a settled view that holds ``current`` takes ``claim`` (the module's rule)."""
    if claim == current:
        return True
    if not admissible(claim, succession, votes):
        return False
    if claim.term == current.term:
        return better(claim, current, succession)
    if claim.term < current.term:
        return False
    return claim.agent == successor(succession, current.agent, frozenset(alive) | {claim.agent})


def next_claim(current: Claim, succession: tuple[str, ...], alive: Iterable[str]) -> Claim | None:
    """The claim due when ``current``'s leader is gone, as seen with ``alive`` live agents:
    its successor's, for the next term; None without a quorum or a live successor."""
    alive = frozenset(alive) - {current.agent}
    nxt = successor(succession, current.agent, alive)
    if nxt is None or not quorum(succession, alive):
        return None
    return Claim(current.term + 1, nxt)


def best_admissible(
    claims: Iterable[Claim], succession: tuple[str, ...], votes: Iterable[Vote]
) -> Claim | None:
    """What a joining view takes from the history: the best admissible claim (None: none)."""
    votes = tuple(votes)
    best = None
    for claim in claims:
        if admissible(claim, succession, votes) and (best is None or better(claim, best, succession)):
            best = claim
    return best


@dataclass
class ClaimBook:
    """The claims to lead and the vacancy votes alive (their tokens), and the claims a view
    has ignored over the flight (each counted once, even when its token goes and comes
    back: a session that reconnects declares its tokens again).  Not thread-safe: its
    owner's lock guards it."""

    succession: tuple[str, ...]
    live: set[Claim] = field(default_factory=set)
    votes: set[Vote] = field(default_factory=set)
    ignored: set[Claim] = field(default_factory=set)

    def claim_changed(self, claim: Claim, alive: bool) -> bool:
        """A claim's token came (True: consider it now) or went."""
        if alive:
            self.live.add(claim)
            return True
        self.live.discard(claim)
        return False

    def vote_changed(self, vote: Vote, alive: bool, current: Claim) -> list[Claim]:
        """A vote's token came or went; the live claims other than ``current`` to consider
        again, best first (a claim that came before its votes may stand now)."""
        if not alive:
            self.votes.discard(vote)
            return []
        self.votes.add(vote)
        rank = lambda c: (c.term, -self.succession.index(c.agent))  # noqa: E731 - best first
        return sorted(self.live - {current}, key=rank, reverse=True)

    def ignore(self, claim: Claim) -> bool:
        """Note ``claim`` ignored; True the first time in the flight."""
        if claim in self.ignored:
            return False
        self.ignored.add(claim)
        return True


TokenT = TypeVar("TokenT", "Claim", "Vote")


def screened(
    token: TokenT | None,
    key: str,
    alive: bool,
    agents: Collection[str],
    reject: Callable[[str, WireError], None],
    where: str,
) -> TokenT | None:
    """``token`` (a claim or vote parsed from ``key``) if it names one of ``agents``; else
    None, and the key rejected as ``malformed_key`` under ``where`` once: when it comes
    (``alive``), not again when it goes."""
    if token is not None and token.agent in agents:
        return token
    if alive:
        reject(where, WireError("malformed_key", key))
    return None


@dataclass(frozen=True)
class TokenJudge:
    """What a view of the lead (an agent's, the logger's) does with its liveliness mirrors'
    changes: each claim or vote :func:`screened`, kept in the view's ``book`` under its
    ``lock``, and each claim that may stand now put to the view's ``consider`` (which says
    whether it took it), outside the lock."""

    book: ClaimBook
    lock: threading.Lock
    agents: Collection[str]
    reject: Callable[[str, WireError], None]
    current: Callable[[], Claim]
    """The claim the view follows now; called with ``lock`` held."""
    consider: Callable[[Claim], bool]

    def vote_changed(self, vote: Vote | None, key: str, alive: bool) -> None:
        """A vacancy vote (parsed from ``key``) came or went: a claim that came before its
        votes may stand now."""
        vote = screened(vote, key, alive, self.agents, self.reject, "vote")
        if vote is None:
            return
        with self.lock:
            waiting = self.book.vote_changed(vote, alive, self.current())
        for claim in waiting:
            if self.consider(claim):
                break

    def claim_changed(self, claim: Claim | None, key: str, alive: bool) -> None:
        """A claim to lead (parsed from ``key``) came or went."""
        claim = screened(claim, key, alive, self.agents, self.reject, "leader")
        if claim is None:
            return
        with self.lock:
            again = self.book.claim_changed(claim, alive)
        if again:
            self.consider(claim)


def log_ignored(log: logging.Logger, throttle: LogThrottle, claim: Claim, current: Claim) -> None:
    """Warn that ``claim`` is ignored while ``current`` leads: once per claimant and
    ``throttle`` interval, with how many were held back since."""
    held = throttle.due(claim.agent)
    if held is not None:
        log.warning(
            "ignoring %s's claim to lead (term %d): %s leads (term %d)%s",
            claim.agent,
            claim.term,
            current.agent,
            current.term,
            held_note(held),
        )
