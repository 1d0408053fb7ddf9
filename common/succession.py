"""Who may lead: the scenario's succession order, agreed without a vote (agents/leadership.py
acts on it; the logger records by it)."""

from __future__ import annotations


def successor(succession: tuple[str, ...], gone: str, alive: frozenset[str]) -> str | None:
    """The next agent after ``gone`` in ``succession`` (cyclic) that is alive, else None."""
    i = succession.index(gone)
    for agent in succession[i + 1 :] + succession[:i]:
        if agent in alive:
            return agent
    return None


def rightful_claim(claimant: str, current: str, succession: tuple[str, ...], alive: frozenset[str]) -> bool:
    """Whether ``claimant``'s claim to lead stands: it is the leader ``current`` already, or
    ``current`` is gone and ``claimant`` is its successor among the live agents."""
    if claimant == current:
        return True
    if current in alive:
        return False
    return claimant == successor(succession, current, alive | {claimant})
