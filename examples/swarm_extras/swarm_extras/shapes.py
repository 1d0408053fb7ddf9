"""A formation plug-in: the followers in a column straight below the leader."""

from __future__ import annotations

from common.formation import Formation, from_offsets


def column(
    leader: str,
    followers: tuple[str, ...],
    *,
    spacing_m: float,
    d_leader_follower_m: float,
    d_follower_follower_m: float,
    slots: tuple[tuple[float, float], ...],
) -> Formation:
    """Follower i at ``spacing_m * (i + 1)`` (m) below the leader (-z), in the order given;
    each held by its distances to the two nearest agents placed before it."""
    return from_offsets(leader, followers, [(0.0, -spacing_m * (i + 1)) for i in range(len(followers))])
