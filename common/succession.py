"""Who may lead: terms and the scenario's succession order, agreed without a vote
(agents/leadership.py acts on it; the logger records by it).

The rule (docs/architecture.md, "Leadership"):

- A claim is (term, agent), held as the liveliness token ``leader/<agent>/<term>``.  The
  first leader of a flight claims term 0.
- When the leader is gone, the next live agent after it in the succession order claims
  the next term, but only if it sees a **quorum**: more than half of the deployment's
  agents alive (itself included).  A partitioned minority therefore never claims, and
  cannot override the majority's leader when the partition heals.
- A settled view takes a claim that is (a) the one it holds, (b) of the same term by an
  agent earlier in the succession order (two successors that claimed at once: the earlier
  wins), or (c) of a later term by the successor of the leader it holds (the lead passed
  while it could not see it: a partition healing, an agent coming back).  Anything else
  is ignored and counted: an older term (a leader returning from a minority), or a claim
  without a vacancy (an agent's own certificate lets it declare ``leader/<itself>/*``).
- A claimant that takes a better claim than its own withdraws its token at once.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True, order=False)
class Claim:
    """A claim to lead: ``agent`` for ``term`` (0 for the flight's first leader)."""

    term: int
    agent: str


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


def stands(claim: Claim, current: Claim, succession: tuple[str, ...], alive: Iterable[str]) -> bool:
    """Whether a settled view that holds ``current`` takes ``claim`` (the module's rule)."""
    if claim == current:
        return True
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
