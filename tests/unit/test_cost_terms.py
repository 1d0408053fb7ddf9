"""A cost term from outside (``[[cost.terms]]``, agents/problem.py) reaches every solve
method that can take it, and the centralised baseline; a method that cannot says so."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from agents.controller import AgentController
from common import scenario as scn
from mission.closed_loop import run_closed_loop

VELOCITY = {"cost.terms": [{"kind": "velocity", "weight": 20.0}]}
SHORT = {"noise.kind": "process", "seed": 3, "time.duration_s": 1.0}


def _fly(overrides: dict) -> dict[str, np.ndarray]:
    scenario = scn.load(overrides=SHORT | overrides)
    controllers = {a: AgentController(scenario, a) for a in scenario.agents.ids}
    result = run_closed_loop(scenario, controllers=controllers)
    assert sum(c.fast_failures for c in controllers.values()) == 0  # every fast solve its own
    assert sum(result.failures.values()) == 0
    return result.states


def test_the_velocity_term_changes_the_flight_and_every_method_flies_it_alike() -> None:
    """With the term, Ipopt's flight moves (more than 1 mm), and the fast paths (DAQP for
    the leader, Gauss-Newton for the followers) fly Ipopt's flight to 1e-4 m."""
    without = _fly({})
    with_term = _fly(VELOCITY)
    fast = _fly(VELOCITY | {"solver.leader_method": "daqp", "solver.follower_method": "gn"})
    moved = max(np.max(np.abs(with_term[a] - without[a])) for a in with_term)
    assert moved > 1e-3, moved
    for agent, states in with_term.items():
        assert np.max(np.abs(fast[agent] - states)) < 1e-4, agent


def test_the_velocity_term_is_a_quadratic_the_leaders_qp_takes() -> None:
    scenario = scn.load(overrides=VELOCITY)
    leader = AgentController(scn.load(overrides=VELOCITY | {"solver.leader_method": "daqp"}), scenario.leader)
    assert leader.ocp.method == "daqp"
    # the gn split holds the term in its quadratic part: the split still adds up to f
    follower = AgentController(scenario, "f1").ocp
    ls = follower.least_squares
    f = follower.problem_dict["f"]
    split = ls["quadratic"] + ca.sumsqr(ls["residuals"])
    args = ca.veccat(follower.problem_dict["x"], follower.problem_dict["p"])
    rng = np.random.default_rng(0)
    point = 0.1 + np.abs(rng.normal(size=args.numel()))  # every weight (nbw) positive
    diff = ca.Function("d", [args], [f - split])(point)
    assert abs(float(diff)) < 1e-9


def test_the_centralised_baseline_takes_the_term() -> None:
    from agents.centralised import CentralisedOCP

    base = scn.load(overrides={"noise.kind": "none"})
    x0 = base.initial_states()
    x0["f1"] = x0["f1"] + np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0])  # f1 moving off its slot's speed
    plain = CentralisedOCP(base).solve(0, x0)
    damped = CentralisedOCP(scn.load(overrides={"noise.kind": "none"} | VELOCITY)).solve(0, x0)
    assert plain.success and damped.success
    # damped, f1's planned speed error shrinks faster
    speed_error = {
        name: np.abs(sol.states["f1"][5, 1] - sol.states["leader"][5, 1])
        for name, sol in (("plain", plain), ("damped", damped))
    }
    assert speed_error["damped"] < speed_error["plain"] - 1e-3, speed_error


BUMPY = '''
import casadi as ca
from quad_formation import TermValue


def bumpy(spec):
    """A term that is neither quadratic nor least squares: weight sum_k cos(y_k)."""

    def term(trajectory, reference, dt_s):
        return TermValue(spec.weight * ca.sum2(ca.cos(trajectory.x[0, 1:])))

    return term
'''


@pytest.fixture
def with_bumpy(install_plugin):
    install_plugin("bumpy_term", BUMPY, {"quad_formation.cost_terms": {"bumpy": "bumpy_term:bumpy"}})


@pytest.mark.parametrize(
    ("role", "method", "said"),
    [("leader", "daqp", "is not quadratic"), ("follower", "gn", "neither quadratic nor least squares")],
)
def test_a_method_that_cannot_take_a_term_says_so_in_one_line(with_bumpy, role, method, said) -> None:
    terms = {"cost.terms": [{"kind": "velocity"}, {"kind": "bumpy", "weight": 0.1}]}
    scenario = scn.load(overrides=terms | {f"solver.{role}_method": method})
    agent = scenario.leader if role == "leader" else "f1"
    with pytest.raises(scn.ScenarioError) as err:
        AgentController(scenario, agent)
    line = str(err.value)
    assert line.startswith("cost.terms[1]: cost term 'bumpy' ") and said in line and "\n" not in line
    assert f"method {method!r} cannot take it" in line
    AgentController(scn.load(overrides=terms), agent)  # Ipopt takes it


def test_a_term_of_an_unknown_kind_names_the_registered_ones() -> None:
    with pytest.raises(
        scn.ScenarioError, match=r"cost\.terms\[0\]\.kind: unknown cost term 'nope'; registered: velocity"
    ):
        scn.load(overrides={"cost.terms": [{"kind": "nope"}]})


RATE = '''
import casadi as ca
from quad_formation import TermValue


def rate(spec):
    """weight dt sum_k ||(u_k - u_k-1) / u_max||^2, u_-1 the input applied last step."""

    def term(trajectory, reference, dt_s):
        per_bound = ca.diag(1.0 / ca.DM(trajectory.params.input_bounds))
        inputs = ca.horzcat(trajectory.last_input, trajectory.u)
        return TermValue(spec.weight * dt_s * ca.sumsqr(per_bound @ (inputs[:, 1:] - inputs[:, :-1])))

    return term
'''


def test_a_term_weighs_the_input_applied_last_step_alike_by_ipopt_and_daqp(install_plugin) -> None:
    """The term's context carries the last applied input and the vehicle's parameters: a
    heavy input-rate term holds the first torque near the one applied before, whichever it
    was, and DAQP (the term is quadratic) solves it as Ipopt does."""
    install_plugin("rate_term", RATE, {"quad_formation.cost_terms": {"rate": "rate_term:rate"}})
    firsts = {}
    for method in ("ipopt", "daqp"):
        s = scn.load(
            overrides={
                "noise.kind": "none",
                "cost.terms": [{"kind": "rate", "weight": 1e4, "roles": "leader"}],
                "solver.leader_method": method,
            }
        )
        ocp = AgentController(s, s.leader).ocp
        n, dt = s.time.horizon_steps, s.time.dt_s
        ref = s.reference.trajectory().state(np.arange(n + 1) * dt)
        hover, bounds = s.vehicle.params().hover_input, s.vehicle.params().input_bounds
        for torque in (-0.5, 0.5):
            last = hover + np.array([0.0, torque * bounds[1]])
            ocp.reset()
            firsts[method, torque] = ocp.solve(s.initial_states()[s.leader], ref, last_input=last).control
    for torque in (-0.5, 0.5):
        held = firsts["ipopt", torque][1] / bounds[1]
        assert abs(held - torque) < 0.05, (torque, held)
        gap = np.abs(firsts["daqp", torque] - firsts["ipopt", torque]) / bounds
        assert gap.max() < 1e-5, (torque, gap)
