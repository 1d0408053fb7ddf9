"""A formation plug-in: the followers in a column below the leader, leaning back by
``options.lean_m`` per place (``[formation.options]``, or ``--set formation.options={...}``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from quad_formation import Formation, ScenarioError, from_offsets

OPTIONS = {"lean_m": 0.0}
"""The column's options and their defaults: each follower's offset behind the one above (m)."""


def column(
    leader: str,
    followers: tuple[str, ...],
    *,
    spacing_m: float,
    d_leader_follower_m: float,
    d_follower_follower_m: float,
    slots: tuple[tuple[float, float], ...],
    options: Mapping[str, Any] | None = None,
) -> Formation:
    """Follower i at ``spacing_m * (i + 1)`` (m) below the leader (-z) and ``lean_m * (i + 1)``
    (m) behind it (-y), in the order given; each held by its distances to the two nearest
    agents placed before it."""
    lean = float({**OPTIONS, **(options or {})}["lean_m"])
    offsets = [(-lean * (i + 1), -spacing_m * (i + 1)) for i in range(len(followers))]
    return from_offsets(leader, followers, offsets)


def validate_options(options: dict[str, Any], path: str) -> None:
    """The scenario's check of ``formation.options`` (``path`` names them)."""
    for key, value in options.items():
        if key not in OPTIONS:
            raise ScenarioError(f"{path}.{key}", f"unknown option (known: {', '.join(OPTIONS)})")
        if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
            raise ScenarioError(f"{path}.{key}", f"must be a number >= 0 (m), got {value!r}")


column.validate_options = validate_options
