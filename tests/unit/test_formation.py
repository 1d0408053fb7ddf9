"""The paper's triangle: slots behind the leader at the prescribed distances."""

from __future__ import annotations

import numpy as np
import pytest

from common.formation import from_slots, triangle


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
