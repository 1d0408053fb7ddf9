"""Coming back to its place from a displaced start (bench/recovery.py), in one process."""

from __future__ import annotations

import numpy as np
import pytest

from bench.recovery import fly_displaced, place_error, settle_time_s
from common import scenario as scn
from mission.closed_loop import run_closed_loop
from plant.sim import Plant


def test_settle_time_is_from_the_last_sample_outside_the_band() -> None:
    t = np.arange(5) * 0.05
    assert settle_time_s(np.array([0.2, 0.04, 0.06, 0.01, 0.0]), t, 0.05) == pytest.approx(0.15)
    assert settle_time_s(np.zeros(5), t, 0.05) == 0.0
    assert settle_time_s(np.array([0.0, 0.0, 0.0, 0.0, 0.1]), t, 0.05) is None  # ends outside


def test_a_follower_a_quarter_metre_behind_its_slot_is_back_within_two_and_a_half_seconds() -> None:
    """The paper's loop from 0.25 m behind f1's slot: back under 0.05 m at 1.75 s (the
    noise-free loop is deterministic; 2.5 s leaves room for another machine's rounding)."""
    s = scn.load(overrides={"noise.kind": "none", "time.duration_s": 4.0})
    row = fly_displaced(s, "f1", "y", 0.25, 0.05)
    assert row["settle_s"] is not None and row["settle_s"] < 2.5, row
    assert row["worst_m"] < 0.3, row  # no overshoot past where it started (0.227 m)


def test_in_place_every_error_is_zero() -> None:
    s = scn.load(overrides={"noise.kind": "none"})
    states = {a: np.tile(x, (3, 1)) for a, x in s.initial_states().items()}
    for agent in s.agents.ids[1:]:
        np.testing.assert_allclose(place_error(s, states, agent, np.zeros(3)), 0.0, atol=1e-12)
    np.testing.assert_allclose(place_error(s, states, s.leader, np.zeros(3)), 0.0, atol=1e-12)


def test_a_plant_starts_where_it_is_told_and_refuses_a_missing_agent() -> None:
    s = scn.load(overrides={"noise.kind": "none"})
    start = s.initial_states()
    start["f1"] = start["f1"] + np.array([-1.0, 0, 0, 0, 0, 0])
    plant = Plant(s, start)
    assert list(plant.states) == list(s.agents.ids)
    np.testing.assert_array_equal(plant.states["f1"], start["f1"])
    del start["f2"]
    with pytest.raises(ValueError, match="initial_states"):
        Plant(s, start)


def test_a_displaced_start_is_where_each_agent_believes_it_starts() -> None:
    """The closed loop's estimators start from the plant's initial states, not the places."""
    s = scn.load(overrides={"noise.kind": "none", "time.duration_s": 0.1})
    start = s.initial_states()
    start["f1"] = start["f1"] + np.array([-2.0, 0, 0.5, 0, 0, 0])
    result = run_closed_loop(s, initial_states=start)
    np.testing.assert_allclose(result.states["f1"][0], start["f1"])
    np.testing.assert_allclose(result.estimates["f1"][0], start["f1"], atol=1e-9)


@pytest.mark.parametrize("agent", ["leader", "f1"])
def test_from_ten_metres_at_rest_every_agent_comes_back(agent: str) -> None:
    """The widest recovery measured (docs/reliability.md, "Coming back from a distance"):
    10 m behind its place, hovering still, under the paper's torque bound; the stoppable
    terminal box (agents/terminal.py) brings it back under 0.05 m (bench.recovery with
    Ipopt: the leader at 8.5 s, f1 at 7.15 s), where the window without it diverged to
    hundreds of metres.  The fast methods take the same problem, in a fraction of the time."""
    s = scn.load(
        overrides={
            "noise.kind": "none",
            "time.duration_s": 12.0,
            "solver.leader_method": "daqp",
            "solver.follower_method": "gn",
        }
    )
    row = fly_displaced(s, agent, "y", 10.0, 0.05, at_rest=True)
    assert row["settle_s"] is not None and row["settle_s"] < 11.0, row
    assert row["worst_m"] < 10.5 and row["roll_max_rad"] < 0.5, row  # no overshoot, no tumbling


def test_a_cold_first_solve_far_from_its_slot_is_given_the_iterations_it_needs() -> None:
    """Attitude-bound f1 10 m behind its slot, at rest: its first solve needs over 100
    Ipopt iterations; a cold solve has solver.cold_max_iter, and f1 is back at 3.40 s
    (bench.recovery), where with 100 it hovered in place for good."""
    s = scn.load(
        scn.DEFAULT_SCENARIO.parent / "attitude-bound.toml",
        {"noise.kind": "none", "time.duration_s": 6.0},
    )
    row = fly_displaced(s, "f1", "y", 10.0, 0.05, at_rest=True)
    assert row["settle_s"] is not None and row["settle_s"] < 5.0, row
    capped = scn.load(
        scn.DEFAULT_SCENARIO.parent / "attitude-bound.toml",
        {"noise.kind": "none", "time.duration_s": 1.0, "solver.cold_max_iter": 100},
    )
    assert fly_displaced(capped, "f1", "y", 10.0, 0.05, at_rest=True)["final_m"] > 9.9  # never moved
