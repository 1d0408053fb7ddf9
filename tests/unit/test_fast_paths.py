"""The fast methods of each role (solver.leader_method, solver.follower_method) against a
tight Ipopt on problems recorded from a closed loop, and their fallback to Ipopt."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
import pytest

from agents.condensed import CondensedQP
from agents.controller import AgentController
from agents.gauss_newton import ROW_TOL, _Rows, box_qp_optimal
from agents.packed_rows import Packing
from common import scenario as scn
from common.model import NX
from mission.closed_loop import run_closed_loop


def _record(overrides: dict) -> tuple[scn.Scenario, dict[str, AgentController]]:
    """Two seconds of the paper mission under process noise (the bounds are reached), every
    agent's problems recorded."""
    scenario = scn.load(overrides={"noise.kind": "process", "seed": 3, "time.duration_s": 2.0, **overrides})
    controllers = {a: AgentController(scenario, a) for a in scenario.agents.ids}
    for c in controllers.values():
        c.ocp.record = []
    run_closed_loop(scenario, controllers=controllers)
    return scenario, controllers


ON = {"safety.separation_m": 0.3}
"""The separation's rows in every problem (paper.toml leaves them out)."""


@pytest.fixture(scope="module")
def recorded() -> tuple[scn.Scenario, dict[str, AgentController]]:
    return _record(ON)


WITHOUT_SOFT_ROWS = {"safety.separation_m": 0.0, "cost.terminal_set": "none"}
"""sqp flies only without soft rows: the separation's and the stoppable terminal box's
(common/scenario.py)."""


@pytest.fixture(scope="module")
def recorded_without_separation() -> tuple[scn.Scenario, dict[str, AgentController]]:
    """For sqp, which flies only without soft rows (common/scenario.py)."""
    return _record(WITHOUT_SOFT_ROWS)


def _recorded_for(method: str, request: pytest.FixtureRequest) -> tuple[scn.Scenario, dict, dict]:
    """The recorded flight a follower method is tested on, and the overrides it flies with."""
    if method == "sqp":
        return (*request.getfixturevalue("recorded_without_separation"), WITHOUT_SOFT_ROWS)
    return (*request.getfixturevalue("recorded"), ON)


@pytest.mark.parametrize(("method", "within"), [("daqp", 1e-6), ("piqp", 2e-2)])
def test_the_leaders_qp_methods_give_the_tight_optimum(recorded, method, within) -> None:
    """DAQP on the condensed QP is within 1e-6 of the bounds of a tight Ipopt on every
    problem; PIQP at its 1e-9 tolerance only within about 1e-2 (bench/ocp.py --record)."""
    scenario, controllers = recorded
    leader = controllers[scenario.leader]
    fast = AgentController(scn.load(overrides={"solver.leader_method": method, **ON}), scenario.leader).ocp
    assert fast.method == method
    tight = leader.ocp.tight_reference()
    problems = leader.ocp.record
    assert len(problems) == 41
    worst = 0.0
    for args in problems:
        expected = fast.first_input_scaled(tight(**args)["x"])
        assert tight.stats()["success"]
        got = fast.solve_problem(args)
        assert got.success, got.status
        worst = max(worst, float(np.max(np.abs(got.control / fast.params.input_bounds - expected))))
    assert worst < within
    assert fast.fast_failures == 0


def test_the_condensed_qp_is_far_better_conditioned_than_the_sparse_one(recorded) -> None:
    scenario, controllers = recorded
    ocp = controllers[scenario.leader].ocp
    condensed = np.linalg.eigvalsh(
        CondensedQP(ocp.problem_dict, NX * (scenario.time.horizon_steps + 1)).hessian
    )
    assert condensed.min() > 0  # strictly convex in the inputs: one optimum
    assert condensed.max() / condensed.min() < 1e7


@pytest.mark.parametrize("method", ["sqp", "gn"])
def test_a_failed_fast_solve_falls_back_to_ipopt_and_is_counted(request, method) -> None:
    """One iteration is not enough for the fast method (nor for Ipopt) from a cold start:
    Ipopt is tried after it, and then the safe control is flown, never an exception."""
    _, controllers, flown = _recorded_for(method, request)
    overrides = {"solver.follower_method": method, "solver.max_iter": 1, "solver.cold_max_iter": 1, **flown}
    fast = AgentController(scn.load(overrides=overrides), "f1").ocp
    last = controllers["f1"].ocp.record[-1]
    cold = last | {k: np.zeros_like(last[k]) for k in ("x0", "lam_x0", "lam_g0")}  # far from the optimum
    got = fast.solve_problem(cold)
    assert fast.fast_failures == 1
    assert not got.success and f"{method} failed" in got.status and "ipopt" in got.status
    assert np.all(np.isfinite(got.control))


def test_the_followers_cost_splits_into_a_quadratic_and_least_squares(recorded) -> None:
    """What the Gauss-Newton method linearises adds up to the cost Ipopt minimises."""
    _, controllers = recorded
    ocp = controllers["f1"].ocp
    problem, split = ocp.problem_dict, ocp.least_squares
    total = ca.Function("f", [problem["x"], problem["p"]], [problem["f"]])
    parts = ca.Function(
        "q", [problem["x"], problem["p"]], [split["quadratic"] + ca.sumsqr(split["residuals"])]
    )
    assert split["residuals"].numel() == 2 * 30  # two neighbours, one residual a step each
    for args in ocp.record[::10]:
        f = float(total(args["x0"], args["p"]))
        assert float(parts(args["x0"], args["p"])) == pytest.approx(f, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize(("method", "within", "most_iterations"), [("sqp", 5e-3, 20), ("gn", 1e-3, 4)])
def test_the_followers_fast_methods_give_the_tight_optimum(request, method, within, most_iterations) -> None:
    """Nonconvex: each method stops on its own measure.  The SQP (tol 1e-8 on its own
    measure) within 5e-3 of the bounds of the tight optimum on every problem (1.8e-3
    measured); Gauss-Newton, which stops once its next step is predicted below 1e-4,
    within 1e-3 (3.3e-4 measured) in at most 4 QPs.  Ipopt at the scenario's tol is itself
    within 4.4e-4 (bench/ocp.py --record).  Neither hands a solve to Ipopt."""
    _, controllers, flown = _recorded_for(method, request)
    for agent in ("f1", "f2"):
        follower = controllers[agent]
        fast = AgentController(scn.load(overrides={"solver.follower_method": method, **flown}), agent).ocp
        assert fast.method == method
        tight = follower.ocp.tight_reference()
        worst = 0.0
        for args in follower.ocp.record:
            expected = fast.first_input_scaled(tight(**args)["x"])
            got = fast.solve_problem(args)
            assert got.success, got.status
            assert got.iterations <= most_iterations
            worst = max(worst, float(np.max(np.abs(got.control / fast.params.input_bounds - expected))))
        assert worst < within
        assert fast.fast_failures == 0


def test_every_box_qp_answer_is_checked_before_it_is_flown() -> None:
    """A QP answer that is not stationary (what a failed active-set solve returns) is refused."""
    h = np.array([[2.0, 0.0], [0.0, 4.0]])
    g = np.array([-2.0, 8.0])
    assert box_qp_optimal(h, g, np.array([1.0, -1.0]), np.array([0.0, -4.0]))  # x2 at its lower bound -1
    assert not box_qp_optimal(h, g, np.array([1.0, -1.0]), np.zeros(2))
    assert not box_qp_optimal(h, g, np.array([np.nan, -1.0]), np.array([0.0, -4.0]))


def test_a_condensed_method_with_a_soft_roll_bound_is_a_scenario_error() -> None:
    for key, method in (("solver.follower_method", "gn"), ("solver.leader_method", "daqp")):
        with pytest.raises(scn.ScenarioError, match=key.replace(".", r"\.")):
            scn.load(overrides={key: method, "cost.roll_bound_rad": 0.3})


def test_a_wedge_flown_by_the_fast_methods_is_ipopts_flight() -> None:
    """Five agents in a wedge (followers with up to four neighbours, where a first SQP
    failed every problem) under process noise: the same states as Ipopt's loop to 1e-4 m,
    every fast solve its own (none handed to Ipopt)."""
    overrides = {
        "agents.ids": ["leader", "f1", "f2", "f3", "f4"],
        "formation.kind": "wedge",
        "noise.kind": "process",
        "time.duration_s": 1.5,
    }
    scenario = scn.load(overrides=overrides)
    fast_scenario = scn.load(
        overrides=overrides | {"solver.leader_method": "daqp", "solver.follower_method": "gn"}
    )
    controllers = {a: AgentController(fast_scenario, a) for a in fast_scenario.agents.ids}
    fast = run_closed_loop(fast_scenario, controllers=controllers)
    reference = run_closed_loop(scenario)
    assert sum(c.fast_failures for c in controllers.values()) == 0
    assert sum(fast.failures.values()) == 0
    for agent in scenario.agents.ids:
        assert np.max(np.abs(fast.states[agent] - reference.states[agent])) < 1e-4


def test_a_row_violated_within_daqps_tolerance_counts_as_met_in_the_merit() -> None:
    """Counted, a 1e-6 violation times the merit's weight (about 200 under separation) was
    taken for a decrease no QP step could deliver: the line search failed at the optimum
    (14 of 3,606 gn solves, paper mission, seeds 0-2, 30 s) and Ipopt was called."""
    a = np.array([[1.0, 0.0], [0.0, 1.0]])
    rows = _Rows(
        a, np.zeros(2), np.array([0.0, 0.0]), np.array([1.0, 1.0]), np.zeros(2), Packing(np.arange(2), 2)
    )
    rows.weight = 200.0
    assert rows.merit(np.array([-0.5 * ROW_TOL, 1.0 + 0.9 * ROW_TOL])) == 0.0
    assert rows.merit(np.array([-3 * ROW_TOL, 0.5])) == pytest.approx(200.0 * 2 * ROW_TOL)


def test_a_fast_solve_at_its_cap_is_flown_only_when_ipopt_could_not_make_the_tick() -> None:
    """gn stopped at its iteration cap (here 1), its iterate feasible: flown as it is when the
    answer is due before Ipopt could give it (a real-time tick), else Ipopt takes over."""
    scenario = scn.load(overrides={"solver.follower_method": "gn", "solver.max_iter": 1, **ON})
    _, controllers = _record({"solver.follower_method": "gn", **ON})
    args = controllers["f1"].ocp.record[25]
    ocp = AgentController(scenario, "f1").ocp
    capped = ocp.solve_problem(args, solve_by=time.monotonic())  # Ipopt not timed yet: too slow
    assert capped.success and "flown" in capped.status
    assert (ocp.fast_capped, ocp.fast_failures) == (1, 0)
    bounds = scenario.vehicle.params().input_bounds
    assert np.all(np.abs(capped.inputs[:, 1]) <= bounds[1] * (1 + 1e-9))
    ocp.solve_problem(args)  # no deadline (lockstep): Ipopt takes over
    assert (ocp.fast_capped, ocp.fast_failures) == (1, 1)
    ocp.solve_problem(args, solve_by=time.monotonic() + 60.0)  # Ipopt, now timed, makes it
    assert (ocp.fast_capped, ocp.fast_failures) == (1, 2)


def test_gauss_newton_for_a_new_flight_solves_as_one_just_built(recorded) -> None:
    """gn keeps how far its last solve's first step reached, to hand DAQP only the
    constraints the next can reach (agents/daqp_ldp.py): a new flight forgets it, so a
    shared build (AgentOCP.for_new_flight) solves as a fresh one, to the bit."""
    _, controllers = recorded
    overrides = {"solver.follower_method": "gn", **ON}
    problems = controllers["f1"].ocp.record
    flown_before = AgentController(scn.load(overrides=overrides), "f1").ocp
    for args in problems[::-1]:  # a flight of its own first, ending far from where the next begins
        flown_before.solve_problem(args)
    shared = flown_before.for_new_flight()
    fresh = AgentController(scn.load(overrides=overrides), "f1").ocp
    for args in problems[:20]:
        np.testing.assert_array_equal(shared.solve_problem(args).inputs, fresh.solve_problem(args).inputs)
