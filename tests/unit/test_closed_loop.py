"""The single-process closed loop and the paper's open-loop experiment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.controller import AgentController
from common import scenario as scn
from mission.closed_loop import closed_loop_metrics, run_closed_loop, run_closed_loops
from mission.paper import paper_experiment


@pytest.fixture(scope="module")
def nominal_doc(nominal: scn.Scenario) -> dict:
    return closed_loop_metrics(nominal, run_closed_loop(nominal), run="t")


def test_nominal_closed_loop_tracks_and_holds_formation(nominal_doc: dict) -> None:
    assert nominal_doc["steps"] == 200
    assert nominal_doc["tracking_rmse_m"] < 1e-4
    assert all(v < 1e-3 for v in nominal_doc["formation_rmse_m"].values())
    assert set(nominal_doc["pair_distance_rmse_m"]) == {"leader-f1", "leader-f2", "f1-f2"}
    assert nominal_doc["solver_failures"] == {"leader": 0, "f1": 0, "f2": 0}


def test_closed_loop_is_deterministic(nominal: scn.Scenario) -> None:
    short = scn.load(overrides={"noise.kind": "both", "time.duration_s": 1.0, "seed": 5})
    a, b = run_closed_loop(short), run_closed_loop(short)
    for agent in short.agents.ids:
        np.testing.assert_array_equal(a.states[agent], b.states[agent])


@pytest.mark.parametrize(
    ("kind", "leader_median_m"),
    # bench.quality's medians over seeds 0-9 of the full 10 s flight are 0.06-0.12 m
    # (docs/results.md); these 5 s flights get a margin above them
    [("process", 0.12), ("localisation", 0.09), ("both", 0.16)],
)
def test_noisy_closed_loop_stays_in_a_band_over_ten_seeds(kind: str, leader_median_m: float) -> None:
    """Noisy saturated loops are sensitive to the seed: a band over seeds 0-9, no runaway
    (the controllers built once: run_closed_loops, AgentController.for_seed, tested below)."""
    tracking, pairs = [], []
    seeds = [scn.load(overrides={"noise.kind": kind, "seed": k, "time.duration_s": 5.0}) for k in range(10)]
    for s, result in zip(seeds, run_closed_loops(seeds), strict=True):
        doc = closed_loop_metrics(s, result, run="t")
        tracking.append(doc["tracking_rmse_m"])
        pairs.extend(doc["pair_distance_rmse_m"].values())
    assert 1e-3 < np.median(tracking) < leader_median_m, tracking
    assert max(tracking) < 0.5 and max(pairs) < 0.5, (tracking, pairs)  # no runaway


@pytest.mark.parametrize("methods", [{}, {"solver.leader_method": "daqp", "solver.follower_method": "gn"}])
def test_a_controller_for_another_seed_flies_as_one_built_for_it(methods: dict) -> None:
    """AgentController.for_seed shares what was built: flights of two other seeds by
    controllers of one build, itself flown first, equal those of controllers built for
    them to the bit; a scenario that differs in more than its seed is refused."""
    base = scn.load(overrides={"noise.kind": "both", "seed": 0, "time.duration_s": 1.0, **methods})
    built = {a: AgentController(base, a) for a in base.agents.ids}
    run_closed_loop(base, controllers=built)  # nothing of this flight may carry over
    for seed in (1, 2):
        s = dataclasses.replace(base, seed=seed)
        shared = run_closed_loop(s, controllers={a: c.for_seed(s) for a, c in built.items()})
        fresh = run_closed_loop(s)
        for agent in s.agents.ids:
            np.testing.assert_array_equal(shared.states[agent], fresh.states[agent])
            np.testing.assert_array_equal(shared.estimates[agent], fresh.estimates[agent])
            np.testing.assert_array_equal(shared.controls[agent], fresh.controls[agent])
    looped = list(run_closed_loops([dataclasses.replace(base, seed=k) for k in (1, 2)]))
    np.testing.assert_array_equal(looped[1].states["f2"], fresh.states["f2"])  # seed 2's, as built
    with pytest.raises(ValueError, match="more than its seed"):
        built["f1"].for_seed(
            dataclasses.replace(base, seed=1, time=dataclasses.replace(base.time, duration_s=2.0))
        )


def test_paper_experiment_nominal_and_noisy() -> None:
    result = paper_experiment(scn.load(scn.TABLE2_SCENARIO))  # what `formation paper` flies
    nominal = result["nominal"]
    assert nominal["tracking_rmse_m"] < 1e-4
    assert all(v < 1e-3 for v in nominal["formation_rmse_m"].values())
    # noise known to the plan: compensated up to the roll channel's authority
    assert result["process_noise"]["tracking_rmse_m"] < 0.05
    # the nominal plan replayed open loop drifts away: no feedback, no tracking
    assert result["process_noise_replayed"]["tracking_rmse_m"] > 1.0
    assert result["paper"]["nominal"]["leader"] == 1.18e-7
    # our Table III as docs/results.md prints it (4 digits): the receding horizon's terminal
    # ingredients (agents/terminal.py) never reach the paper's open-loop problem
    ours = {
        "nominal": (1.744e-5, 1.209e-5, 1.217e-5),
        "process_noise": (9.636e-4, 7.973e-4, 9.911e-4),
    }
    for case, (leader, f1, f2) in ours.items():
        doc = result[case]
        assert doc["tracking_rmse_m"] == pytest.approx(leader, rel=5e-4), case
        assert doc["formation_rmse_m"]["f1"] == pytest.approx(f1, rel=5e-4), case
        assert doc["formation_rmse_m"]["f2"] == pytest.approx(f2, rel=5e-4), case


def test_table_iii_does_not_depend_on_the_machines_speed() -> None:
    """The open-loop experiment is offline: the flight's time cap on a solve does not reach
    it.  A cap of 1 ms, which a whole-mission solve passes on any machine (a loaded one
    passed 0.5 s), gives the same figures; with the flight's cap the process noise row
    was 16.8 m (the hover fail-safe flown)."""
    short_cap = scn.load(scn.TABLE2_SCENARIO, overrides={"solver.max_wall_time_s": 1e-3})
    result = paper_experiment(short_cap)
    assert result["process_noise"]["tracking_rmse_m"] == pytest.approx(9.636e-4, rel=5e-4)
    assert result["nominal"]["tracking_rmse_m"] == pytest.approx(1.744e-5, rel=5e-4)


def test_centralised_baseline_flies_the_same_mission(nominal: scn.Scenario) -> None:
    import dataclasses

    from mission.closed_loop import run_centralised

    short = dataclasses.replace(nominal, time=dataclasses.replace(nominal.time, duration_s=2.0))
    doc = closed_loop_metrics(short, run_centralised(short), run="central")
    assert doc["tracking_rmse_m"] < 1e-4
    assert all(v < 1e-3 for v in doc["formation_rmse_m"].values())
    assert doc["solver_failures"] == {"leader": 0, "f1": 0, "f2": 0}


def test_ten_agent_wedge_holds_formation() -> None:
    from common.scenario_cli import agent_ids

    s = scn.load(
        overrides={
            "agents.ids": agent_ids(10),
            "formation.kind": "wedge",
            "noise.kind": "none",
            "time.duration_s": 3.0,
        }
    )
    doc = closed_loop_metrics(s, run_closed_loop(s), run="wedge")
    assert len(doc["formation_rmse_m"]) == 9
    assert max(doc["formation_rmse_m"].values()) < 0.05 and doc["tracking_rmse_m"] < 1e-4
