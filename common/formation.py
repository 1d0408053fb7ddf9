"""Formation geometry: slots as offsets from the leader and the distance graph they imply.

Y is the direction of travel; "behind" the leader is -Y.  A slot is an offset (m) in the
inertial YZ-plane from the leader's position; the formation does not rotate with the path,
as in the paper's figure of the triangle flying the sine.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from itertools import combinations
from typing import Any, Protocol

import numpy as np

from common.plugins import FORMATIONS, UnknownPlugin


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

    slots: dict[str, tuple[float, ...]]
    """(y, z) in the plane; (x, y, z) in space (common/spatial_formation.py)."""
    edges: tuple[Edge, ...]

    def offset(self, agent: str) -> np.ndarray:
        """Slot offset of ``agent`` from the leader, shape (2,) in the plane, (3,) in space, m."""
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
    slots: dict[str, tuple[float, ...]], leader: str, pairs: tuple[tuple[str, str], ...] | None = None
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


def wedge_offsets(
    n_followers: int, spacing_m: float, half_angle_rad: float = np.pi / 6
) -> list[tuple[float, float]]:
    """A V of rows behind the leader: follower i on arm (+z, -z alternating), row ceil(i/2),
    ``spacing_m`` apart along each arm.  With 2 followers and 30 deg it is the paper's triangle."""
    out = []
    for i in range(n_followers):
        row = i // 2 + 1
        side = 1.0 if i % 2 == 0 else -1.0
        out.append(
            (-row * spacing_m * np.cos(half_angle_rad), side * row * spacing_m * np.sin(half_angle_rad))
        )
    return out


def line_offsets(n_followers: int, spacing_m: float, abreast: bool) -> list[tuple[float, float]]:
    """Abreast: alternately above and below the leader; in trail: one behind the other."""
    if not abreast:
        return [(-(i + 1) * spacing_m, 0.0) for i in range(n_followers)]
    return [(0.0, (i // 2 + 1) * spacing_m * (1.0 if i % 2 == 0 else -1.0)) for i in range(n_followers)]


def polygon_offsets(n_followers: int, spacing_m: float) -> list[tuple[float, float]]:
    """A regular polygon of side ``spacing_m`` with the leader at its front vertex."""
    n = n_followers + 1
    radius = spacing_m / (2 * np.sin(np.pi / n))
    angles = np.pi + 2 * np.pi * np.arange(1, n) / n  # the leader sits at angle pi from the centre
    centre = np.array([-radius, 0.0])
    return [tuple(centre + radius * np.array([-np.cos(a), np.sin(a)])) for a in angles]


def sparse_rigid(
    slots: dict[str, tuple[float, ...]], leader: str, ties: int = 2, general_position: bool = False
) -> tuple[tuple[str, str], ...]:
    """A distance graph of 2N - 3 edges in the plane (``ties`` 2), 3N - 6 in space (3), by
    Henneberg construction.

    Agents are added nearest to the leader first; each new one is tied to the ``ties``
    nearest already placed (fewer while fewer are placed).  Every follower keeps a few
    neighbours, however many agents fly, so its OCP does not grow with N.  The nearest alone
    may stand in line with the new agent (in the planar wedge from 5 followers on, the two
    before it on its arm), and a point tied to points in line with it moves freely across
    the line (infinitesimally), whatever the distances say; with ``general_position`` the
    anchors are the nearest that stand in general position with it, so the graph is
    minimally rigid (the nearest where none do: all the agents on a line).
    """
    pos = {a: np.asarray(v, dtype=float) for a, v in slots.items()}
    order = sorted((a for a in slots if a != leader), key=lambda a: (np.linalg.norm(pos[a] - pos[leader]), a))
    placed = [leader]
    pairs: list[tuple[str, str]] = []
    for agent in order:
        wanted = min(ties, len(placed))
        nearest = sorted(placed, key=lambda b: (np.linalg.norm(pos[agent] - pos[b]), b))
        anchors = _in_general_position(pos, agent, nearest, wanted) if general_position else nearest[:wanted]
        pairs += [(b, agent) for b in anchors]
        placed.append(agent)
    return tuple(pairs)


def _in_general_position(
    pos: dict[str, np.ndarray], agent: str, nearest: list[str], wanted: int
) -> list[str]:
    """The first ``wanted`` of ``nearest`` that span, with ``agent``, a simplex (the nearest
    ``wanted`` when they cannot)."""
    anchors: list[str] = []
    for b in nearest:
        spans = np.array([pos[c] - pos[agent] for c in [*anchors, b]])
        if np.linalg.matrix_rank(spans, tol=1e-9) == len(anchors) + 1:
            anchors.append(b)
        if len(anchors) == wanted:
            return anchors
    return nearest[:wanted]


class FormationFactory(Protocol):
    """A formation plug-in (common/plugins.py, group ``quad_formation.formations``): the
    slots of ``followers`` behind ``leader`` from the scenario's ``[formation]`` numbers
    (m); raises ValueError("formation: ...") for a follower count it cannot place.  A
    factory with settings of its own also takes ``options`` (``formation.options``, passed
    when the scenario gives any) and has ``validate_options(options, path)``."""

    def __call__(
        self,
        leader: str,
        followers: tuple[str, ...],
        *,
        spacing_m: float,
        d_leader_follower_m: float,
        d_follower_follower_m: float,
        slots: tuple[tuple[float, float], ...],
    ) -> Formation: ...


def build(
    kind: str,
    leader: str,
    followers: tuple[str, ...],
    *,
    spacing_m: float,
    d_leader_follower_m: float,
    d_follower_follower_m: float,
    slots: tuple[tuple[float, float], ...] = (),
    options: Mapping[str, Any] | None = None,
) -> Formation:
    """The formation ``kind`` (a registered name, common/plugins.py) for these agents
    (followers take slots in the order given); ``options`` (``formation.options``) go to a
    plug-in factory as ``options=`` when there are any."""
    try:
        factory: FormationFactory = FORMATIONS.load(kind)
    except UnknownPlugin as exc:
        raise ValueError(f"formation: {exc}") from None
    extra = {"options": dict(options)} if options else {}  # only a plug-in that has options takes them
    return factory(
        leader,
        followers,
        spacing_m=spacing_m,
        d_leader_follower_m=d_leader_follower_m,
        d_follower_follower_m=d_follower_follower_m,
        slots=slots,
        **extra,
    )


def from_offsets(
    leader: str, followers: tuple[str, ...], offsets, ties: int = 2, general_position: bool = False
) -> Formation:
    """The formation of ``followers`` at ``offsets`` (m, (y, z) in the plane, (x, y, z) in
    space) from ``leader``, each follower held by its distances to ``ties`` agents placed
    before it (sparse_rigid)."""
    n = len(followers)
    if len(offsets) != n:
        raise ValueError(f"formation: {n} followers need {n} slots, got {len(offsets)}")
    dims = len(offsets[0]) if n else 2
    all_slots = {
        leader: (0.0,) * dims,
        **{f: tuple(float(v) for v in o) for f, o in zip(followers, offsets, strict=True)},
    }
    return from_slots(all_slots, leader=leader, pairs=sparse_rigid(all_slots, leader, ties, general_position))


def triangle_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """The paper's triangle: exactly two followers, at d_leader_follower_m from the leader
    and d_follower_follower_m from each other (m)."""
    if len(followers) != 2:
        raise ValueError(f"formation: the triangle needs exactly 2 followers, got {len(followers)}")
    return triangle(
        leader, (followers[0], followers[1]), numbers["d_leader_follower_m"], numbers["d_follower_follower_m"]
    )


def wedge_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """A V of rows behind the leader, spacing_m apart (wedge_offsets)."""
    return from_offsets(leader, followers, wedge_offsets(len(followers), numbers["spacing_m"]))


def line_abreast_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """A line across the direction of travel, spacing_m apart (line_offsets)."""
    return from_offsets(leader, followers, line_offsets(len(followers), numbers["spacing_m"], abreast=True))


def line_trail_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """A line behind the leader, spacing_m apart (line_offsets)."""
    return from_offsets(leader, followers, line_offsets(len(followers), numbers["spacing_m"], abreast=False))


def polygon_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """The followers on a regular polygon around the leader (polygon_offsets)."""
    return from_offsets(leader, followers, polygon_offsets(len(followers), numbers["spacing_m"]))


def slots_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """The scenario's own slots (m), one per follower in order: (y, z) in the plane, each
    tied to two agents before it; (x, y, z) in space, to three in general position."""
    slots = [tuple(s) for s in numbers["slots"]]
    if slots and len(slots[0]) == 3:
        return from_offsets(leader, followers, slots, ties=3, general_position=True)
    return from_offsets(leader, followers, slots)
