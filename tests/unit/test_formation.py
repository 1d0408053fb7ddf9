"""The paper's triangle: slots behind the leader at the prescribed distances."""

from __future__ import annotations

import numpy as np
import pytest

from common.formation import build, from_slots, triangle


def test_triangle_distances_and_shape() -> None:
    f = triangle("L", ("a", "b"), 0.5, 0.5)
    d = {e.name: e.distance_m for e in f.edges}
    assert d == pytest.approx({"L-a": 0.5, "L-b": 0.5, "a-b": 0.5}, abs=1e-15)
    assert f.offset("L").tolist() == [0.0, 0.0]
    # behind the leader (-Y), symmetric about its altitude
    assert f.offset("a")[0] < 0 and f.offset("a")[0] == f.offset("b")[0]
    assert f.offset("a")[1] == -f.offset("b")[1] > 0
    assert f.neighbours("a") == pytest.approx({"L": 0.5, "b": 0.5})


def test_unequal_triangle() -> None:
    f = triangle("L", ("a", "b"), 1.0, 0.6)
    assert np.linalg.norm(f.offset("a")) == pytest.approx(1.0)
    assert np.linalg.norm(f.offset("a") - f.offset("b")) == pytest.approx(0.6)


def test_impossible_triangle_is_refused() -> None:
    with pytest.raises(ValueError, match="d_leader_follower_m"):
        triangle("L", ("a", "b"), 0.2, 0.5)


def test_shared_slot_is_refused() -> None:
    with pytest.raises(ValueError, match="share a slot"):
        from_slots({"L": (0, 0), "a": (1, 1), "b": (1, 1)}, leader="L")


@pytest.mark.parametrize("kind", ["wedge", "line_abreast", "line_trail", "polygon"])
@pytest.mark.parametrize("n", [3, 5, 10, 20, 30])
def test_formations_are_minimally_rigid_and_sparse(kind: str, n: int) -> None:
    followers = tuple(f"f{i}" for i in range(1, n))
    f = build(kind, "L", followers, spacing_m=0.5, d_leader_follower_m=0.5, d_follower_follower_m=0.5)
    assert len(f.edges) == 2 * n - 3  # Laman count: minimally rigid in the plane
    degrees = [len(f.neighbours(a)) for a in followers]
    assert max(degrees) <= 6  # a follower's OCP does not grow with N
    slots = list(f.slots.values())
    gaps = [np.linalg.norm(np.subtract(a, b)) for i, a in enumerate(slots) for b in slots[i + 1 :]]
    assert min(gaps) > 0.49  # no two agents share or crowd a slot
    for e in f.edges:  # the graph's distances are the slots' distances
        assert e.distance_m == pytest.approx(np.linalg.norm(f.offset(e.a) - f.offset(e.b)))


def test_wedge_of_three_is_the_papers_triangle() -> None:
    w = build("wedge", "L", ("a", "b"), spacing_m=0.5, d_leader_follower_m=0.5, d_follower_follower_m=0.5)
    t = triangle("L", ("a", "b"), 0.5, 0.5)
    for agent in ("a", "b"):
        np.testing.assert_allclose(w.offset(agent), t.offset(agent), atol=1e-15)


def test_polygon_sides_and_line_spacing() -> None:
    p = build(
        "polygon",
        "L",
        ("a", "b", "c", "d"),
        spacing_m=0.5,
        d_leader_follower_m=0.5,
        d_follower_follower_m=0.5,
    )
    ring = ["L", "a", "b", "c", "d"]
    for x, y in zip(ring, ring[1:] + ring[:1], strict=True):
        assert np.linalg.norm(p.offset(x) - p.offset(y)) == pytest.approx(0.5)
    assert all(p.offset(a)[0] < 0 for a in ring[1:])  # behind the leader
    trail = build(
        "line_trail", "L", ("a", "b"), spacing_m=0.7, d_leader_follower_m=0.5, d_follower_follower_m=0.5
    )
    assert trail.offset("b").tolist() == [-1.4, 0.0]


def test_explicit_slots() -> None:
    f = build(
        "slots",
        "L",
        ("a", "b"),
        spacing_m=0.5,
        d_leader_follower_m=0.5,
        d_follower_follower_m=0.5,
        slots=((-1.0, 0.0), (0.0, 1.0)),
    )
    assert f.offset("a").tolist() == [-1.0, 0.0]
    with pytest.raises(ValueError, match="need 2 slots"):
        build("slots", "L", ("a", "b"), spacing_m=0.5, d_leader_follower_m=0.5, d_follower_follower_m=0.5)
