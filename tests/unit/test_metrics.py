"""Metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from common.formation import triangle
from common.timing import timing_summary
from recorder.metrics import formation_rmse, pair_distance_rmse, tracking_rmse


def test_tracking_rmse_of_a_constant_offset() -> None:
    ref = np.column_stack([np.linspace(0, 5, 50), np.ones(50)])
    assert tracking_rmse(ref + [0.3, 0.4], ref) == pytest.approx(0.5)


def test_formation_rmse_on_a_perfect_and_a_stretched_triangle() -> None:
    f = triangle("L", ("a", "b"), 0.5, 0.5)
    lead = np.column_stack([np.linspace(0, 1, 10), np.zeros(10)])
    pos = {n: lead + f.offset(n) for n in ("L", "a", "b")}
    assert formation_rmse(pos, f, ("a", "b")) == pytest.approx({"a": 0.0, "b": 0.0}, abs=1e-15)
    stretched = {n: 2 * (lead + f.offset(n)) - lead for n in ("L", "a", "b")}  # every distance doubled
    assert stretched["L"] == pytest.approx(lead)
    assert pair_distance_rmse(stretched, f) == pytest.approx({"L-a": 0.5, "L-b": 0.5, "a-b": 0.5})
    assert formation_rmse(stretched, f, ("a",)) == pytest.approx({"a": 0.5})


def test_timing_summary_in_ms() -> None:
    s = timing_summary([0.001, 0.002, 0.003])
    assert s["median"] == pytest.approx(2.0) and s["max"] == pytest.approx(3.0)
