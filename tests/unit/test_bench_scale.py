"""bench/scale.py's deployment block: the critical path's arithmetic on given rows."""

from __future__ import annotations

import pytest

from bench.scale import critical_path


def _rows() -> list[dict]:
    return [
        {"mode": "distributed", "n": 3, "bus_overhead_ms": {"median": 4.0}},
        {"mode": "centralised", "n": 3, "step_ms": {"median": 2.0}},
        {"mode": "sequential", "n": 3, "slowest_solve_ms": {"median": 0.5}},
        {"mode": "centralised", "n": 10, "step_ms": {"median": 10.0}},
        {"mode": "sequential", "n": 10, "slowest_solve_ms": {"median": 1.0}},
    ]


def test_the_critical_path_adds_the_one_way_plan_exchange_to_the_slowest_own_solve() -> None:
    doc = critical_path(_rows(), {"one_way_ms": {"median": 1.5}})
    three, ten = doc["by_n"][3], doc["by_n"][10]
    assert three["critical_path_ms"] == pytest.approx(2.0) and three["distributed_over_centralised"] == 1.0
    assert ten["critical_path_ms"] == pytest.approx(2.5) and ten["distributed_over_centralised"] == 0.25
    # the shared-cores figure, labelled apart: the N = 3 mission's bus overhead instead
    assert ten["shared_cores_over_centralised"] == pytest.approx(0.5)
    assert doc["distributed_wins_from_n"] == 10 and doc["shared_cores_wins_from_n"] == 10


def test_without_an_exchange_measured_only_the_shared_cores_figure_is_given() -> None:
    doc = critical_path(_rows(), None)
    assert "distributed_over_centralised" not in doc["by_n"][10]
    assert doc["distributed_wins_from_n"] is None and doc["shared_cores_wins_from_n"] == 10
