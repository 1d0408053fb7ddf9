"""Metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from common import scenario as scn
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


def _record(sc, states, failsafe, handovers):
    from recorder.metrics import FlightRecord

    steps = sc.time.steps
    return FlightRecord(
        states=states,
        failsafe=failsafe,
        solve_s={a: [0.001] * steps for a in sc.agents.ids},
        fallbacks=dict.fromkeys(sc.agents.ids, 0),
        end=None,
        announced=steps,
        complete=steps,
        messages={"messages": {}, "lost_messages": {}},
        handovers=handovers,
        leader=handovers[-1]["leader"] if handovers else sc.leader,
        suspects={a: {} for a in sc.agents.ids},
        ignored_claims=0,
        rejected={},
    )


def test_the_logger_scores_tracking_on_whoever_led_and_pairs_on_the_steps_both_flew() -> None:
    """Everyone on its slot of the reference the whole flight; f1 leads from step 50 on (and
    is 0.5 m off the reference, its slot's distance from the leader's), f2 is on the
    failsafe for steps 100-119 (its pairs not scored there)."""
    from common import scenario as scn
    from recorder.metrics import flight_metrics

    sc = scn.load(overrides={"noise.kind": "none"})
    steps, dt = sc.time.steps, sc.time.dt_s
    t = np.arange(steps + 1) * dt
    ref = sc.reference.trajectory().position(t)
    slots = sc.formation_geometry()
    states = {}
    for a in sc.agents.ids:
        x = np.zeros((steps + 1, 6))
        x[:, [0, 2]] = ref + slots.offset(a)
        states[a] = x
    failsafe = {a: np.zeros(steps, dtype=bool) for a in sc.agents.ids}
    failsafe["f2"][100:120] = True
    handover = {"step": 50, "t_s": 50 * dt, "leader": "f1", "term": 1}
    doc = flight_metrics(sc, "test", _record(sc, states, failsafe, [handover]))
    assert doc["tracking_rmse_m"] == pytest.approx(0.5 * np.sqrt(150 / 200), rel=1e-12)
    assert doc["pair_steps_scored"] == {"leader-f1": 200, "leader-f2": 180, "f1-f2": 180}
    assert max(doc["pair_distance_rmse_m"].values()) < 1e-12  # the triangle held throughout
    assert doc["leader"] == "f1" and doc["handovers"] == [handover]
    assert doc["failsafe_steps"] == {"leader": 0, "f1": 0, "f2": 20} and doc["steps_scored"] == 200


def test_the_console_table_takes_pairs_never_both_recorded() -> None:
    """A pair whose separation is unknown (a flight whose truth never had both) is left out
    of the table's closest pair, not a crash (seen at N = 50)."""
    from mission.closed_loop import closed_loop_metrics, run_closed_loop
    from recorder.tables import rmse_table

    sc = scn.load(overrides={"noise.kind": "none", "time.duration_s": 0.2})
    doc = closed_loop_metrics(sc, run_closed_loop(sc), run="t")
    doc["pair_min_separation_m"] = {**doc["pair_min_separation_m"], "f1-f2": None}
    assert "min separation" in rmse_table(doc)
    doc["pair_min_separation_m"] = dict.fromkeys(doc["pair_min_separation_m"])
    assert "min separation" not in rmse_table(doc)
