"""Formations in space: slots as (x, y, z) offsets from the leader (m), and the distance
graph they imply (common/formation.py's Formation and from_slots, in three dimensions).
Numerics only: the product flies the planar formations today."""

from __future__ import annotations

import numpy as np

from common.formation import Formation, from_slots, triangle_slots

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
