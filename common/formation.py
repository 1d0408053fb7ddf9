"""Formation geometry: slots as offsets from the leader and the distance graph they imply.

Y is the direction of travel; "behind" the leader is -Y.  A slot is an offset (m) in the
inertial YZ-plane from the leader's position; the formation does not rotate with the path,
as in the paper's figure of the triangle flying the sine.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np


@dataclass(frozen=True)
class Edge:
    """A distance constraint ``||Gamma_a - Gamma_b|| = distance_m`` between two agents."""

    a: str
    b: str
    distance_m: float

    @property
    def name(self) -> str:
        return f"{self.a}-{self.b}"


@dataclass(frozen=True)
class Formation:
    """Slots of every agent (offsets from the leader, m) and the distance graph."""

    slots: dict[str, tuple[float, float]]
    edges: tuple[Edge, ...]

    def offset(self, agent: str) -> np.ndarray:
        """Slot offset of ``agent`` from the leader, shape (2,) in m."""
        return np.asarray(self.slots[agent], dtype=float)

    def neighbours(self, agent: str) -> dict[str, float]:
        """Neighbours of ``agent`` in the distance graph with their desired distances (m)."""
        out: dict[str, float] = {}
        for edge in self.edges:
            if edge.a == agent:
                out[edge.b] = edge.distance_m
            elif edge.b == agent:
                out[edge.a] = edge.distance_m
        return out


def triangle_slots(
    d_leader_follower_m: float, d_follower_follower_m: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The paper's triangle: two followers behind the leader, symmetric about its Y line.

    The followers sit ``d_ff / 2`` above and below the leader's altitude, at the depth that
    makes their distance to the leader ``d_Lf``.
    """
    half = d_follower_follower_m / 2.0
    if d_leader_follower_m <= half:
        raise ValueError(
            f"formation: d_leader_follower_m ({d_leader_follower_m}) must exceed half of "
            f"d_follower_follower_m ({d_follower_follower_m}) for a triangle"
        )
    depth = float(np.sqrt(d_leader_follower_m**2 - half**2))
    return (-depth, half), (-depth, -half)


def triangle(
    leader: str, followers: tuple[str, str], d_leader_follower_m: float, d_follower_follower_m: float
) -> Formation:
    """The paper's three-agent formation (leader at the apex) with its full distance graph."""
    upper, lower = triangle_slots(d_leader_follower_m, d_follower_follower_m)
    slots = {leader: (0.0, 0.0), followers[0]: upper, followers[1]: lower}
    return from_slots(slots, leader=leader)


def from_slots(
    slots: dict[str, tuple[float, float]], leader: str, pairs: tuple[tuple[str, str], ...] | None = None
) -> Formation:
    """A formation from explicit slots; the distance graph is every pair unless ``pairs`` given.

    Distances are read off the slots, so the graph is consistent with them by construction.
    """
    if leader not in slots:
        raise ValueError(f"formation: leader {leader!r} has no slot")
    lead = np.asarray(slots[leader], dtype=float)
    shifted = {k: tuple(float(v) for v in np.asarray(s, dtype=float) - lead) for k, s in slots.items()}
    chosen = pairs if pairs is not None else tuple(combinations(slots, 2))
    edges = []
    for a, b in chosen:
        d = float(np.linalg.norm(np.subtract(shifted[a], shifted[b])))
        if d <= 0:
            raise ValueError(f"formation: agents {a!r} and {b!r} share a slot")
        edges.append(Edge(a, b, d))
    return Formation(slots=shifted, edges=tuple(edges))
