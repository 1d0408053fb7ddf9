"""Formations in space: slots as (x, y, z) offsets from the leader (m), and the distance
graph they imply (common/formation.py's Formation and from_slots, in three dimensions).
A scenario names them as ``formation.kind``: tetrahedron, cone, ring (and slots with
(x, y, z) offsets)."""

from __future__ import annotations

import numpy as np

from common.formation import Formation, from_slots, triangle_slots
from common.formation import from_offsets as planar_from_offsets

TRAVEL = np.array([1.0, 0.0, 0.0])
"""The direction of travel in space, +x: "behind" the leader is -x."""


def tetrahedron_offsets(edge_m: float) -> list[tuple[float, float, float]]:
    """A regular tetrahedron with the leader at its apex: three followers behind it at the
    corners of an equilateral triangle (one above, two below), every edge ``edge_m`` (m)."""
    if not (np.isfinite(edge_m) and edge_m > 0):
        raise ValueError(f"formation: edge_m must be a positive finite number, got {edge_m!r}")
    depth = edge_m * np.sqrt(2.0 / 3.0)
    radius = edge_m / np.sqrt(3.0)
    angles = np.deg2rad([90.0, 210.0, 330.0])
    return [(-depth, float(radius * np.cos(a)), float(radius * np.sin(a))) for a in angles]


def tetrahedron(leader: str, followers: tuple[str, str, str], edge_m: float) -> Formation:
    """Four agents in a regular tetrahedron (the leader at the apex), all six pairs in its graph."""
    slots = {leader: (0.0, 0.0, 0.0)} | dict(zip(followers, tetrahedron_offsets(edge_m), strict=True))
    return from_slots(slots, leader=leader)


def triangle_in_plane(
    leader: str,
    followers: tuple[str, str],
    d_leader_follower_m: float,
    d_follower_follower_m: float,
    normal: np.ndarray,
    travel: np.ndarray = TRAVEL,
) -> Formation:
    """The paper's triangle laid in the plane through the leader with unit ``normal``: the
    followers behind it along ``travel`` (projected into the plane), one to each side.  With
    the normal along x and travel along y it is the paper's triangle in the YZ-plane."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    t = np.asarray(travel, dtype=float) - (np.asarray(travel, dtype=float) @ n) * n
    if np.linalg.norm(t) < 1e-9:
        raise ValueError("formation: the direction of travel must not be normal to the plane")
    t = t / np.linalg.norm(t)
    across = np.cross(n, t)
    (back_1, side_1), (back_2, side_2) = triangle_slots(d_leader_follower_m, d_follower_follower_m)
    slots = {
        leader: (0.0, 0.0, 0.0),
        followers[0]: tuple(float(v) for v in back_1 * t + side_1 * across),
        followers[1]: tuple(float(v) for v in back_2 * t + side_2 * across),
    }
    return from_slots(slots, leader=leader)


def cone_offsets(
    n_followers: int, spacing_m: float, half_angle_rad: float = np.pi / 6
) -> list[tuple[float, float, float]]:
    """The wedge in space: rows behind the leader on four arms around the direction of
    travel (above, below, left, right in turn), follower i in row i // 4 + 1, ``spacing_m``
    apart along each arm, each arm ``half_angle_rad`` off the travel axis."""
    arms = np.deg2rad([90.0, 270.0, 0.0, 180.0])  # about +x, from +y: up, down, left, right
    out = []
    for i in range(n_followers):
        row, arm = i // 4 + 1, arms[i % 4]
        radial = row * spacing_m * np.sin(half_angle_rad)
        out.append(
            (
                -row * spacing_m * np.cos(half_angle_rad),
                float(radial * np.cos(arm)),
                float(radial * np.sin(arm)),
            )
        )
    return out


def ring_offsets(n_followers: int, radius_m: float, depth_m: float) -> list[tuple[float, float, float]]:
    """Followers evenly on a ring of ``radius_m`` about the travel axis, ``depth_m`` behind
    the leader (the first straight above it)."""
    if n_followers < 1 or not radius_m > 0:
        raise ValueError(
            f"formation: a ring needs followers and a positive radius, got {n_followers}, {radius_m}"
        )
    angles = np.pi / 2 + 2 * np.pi * np.arange(n_followers) / n_followers
    return [(-depth_m, float(radius_m * np.cos(a)), float(radius_m * np.sin(a))) for a in angles]


def from_offsets(leader: str, followers: tuple[str, ...], offsets) -> Formation:
    """The formation in space of ``followers`` at ``offsets`` (m) from ``leader``, on a
    minimally rigid graph: each follower tied to three agents placed before it, in general
    position with it (common.formation.sparse_rigid)."""
    return planar_from_offsets(leader, followers, offsets, ties=3, general_position=True)


# -- the registered kinds in space (pyproject.toml, quad_formation.formations) --------------
def tetrahedron_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """Four agents in a regular tetrahedron of edge ``spacing_m`` (m), the leader at its apex."""
    if len(followers) != 3:
        raise ValueError(f"formation: the tetrahedron needs exactly 3 followers, got {len(followers)}")
    return tetrahedron(leader, (followers[0], followers[1], followers[2]), numbers["spacing_m"])


def cone_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """The wedge in space: rows behind the leader on four arms, ``spacing_m`` apart (cone_offsets)."""
    return from_offsets(leader, followers, cone_offsets(len(followers), numbers["spacing_m"]))


def ring_formation(leader: str, followers: tuple[str, ...], **numbers) -> Formation:
    """The followers on a ring of radius ``spacing_m`` about the travel axis, ``spacing_m``
    behind the leader (ring_offsets)."""
    spacing = numbers["spacing_m"]
    return from_offsets(leader, followers, ring_offsets(len(followers), spacing, spacing))


def triangle_in_plane_formation(
    leader: str, followers: tuple[str, ...], *, options: dict | None = None, **numbers
) -> Formation:
    """The paper's triangle (its two distances) in the plane through the leader whose unit
    normal is ``formation.options.normal`` (default (0, 0, 1): level), behind it along +x."""
    if len(followers) != 2:
        raise ValueError(f"formation: the triangle needs exactly 2 followers, got {len(followers)}")
    normal = np.asarray((options or {}).get("normal", (0.0, 0.0, 1.0)), dtype=float)
    return triangle_in_plane(
        leader,
        (followers[0], followers[1]),
        numbers["d_leader_follower_m"],
        numbers["d_follower_follower_m"],
        normal,
    )


def _validate_normal(options: dict, path: str) -> None:
    """``formation.options`` of ``triangle_in_plane``: ``normal``, three finite numbers not all
    zero and not along the direction of travel (x)."""
    from common.scenario import ScenarioError  # the scenario imports this module's kinds

    unknown = set(options) - {"normal"}
    if unknown:
        raise ScenarioError(f"{path}.{sorted(unknown)[0]}", "unknown option (known: normal)")
    normal = options.get("normal", (0.0, 0.0, 1.0))
    ok = isinstance(normal, list | tuple) and len(normal) == 3
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) for v in normal)
    if not ok or np.linalg.norm(np.cross(np.asarray(normal, dtype=float), TRAVEL)) < 1e-9:
        raise ScenarioError(f"{path}.normal", f"needs (nx, ny, nz), not zero and not along x, got {normal!r}")


triangle_in_plane_formation.validate_options = _validate_normal  # type: ignore[attr-defined]
