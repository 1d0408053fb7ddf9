"""The nonlinear planning model and the real-time iteration (agents/plan_model.py,
agents/rti.py): the model is the plant's, one RTI step on a QP is its optimum, the
nonlinear optimum is an RTI fixed point, and methods that cannot plan on it say so."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from agents.ocp import AgentOCP, OcpShape
from agents.plan_model import PlanModel, plan_model
from agents.rti import RealTimeIteration
from common import scenario as scn
from common.model import RK4_SUBSTEPS, continuous_model, discretise, nonlinear_step, step

ATTITUDE_BOUND = "scenarios/attitude-bound.toml"


def _model(paper: scn.Scenario, kind: str, substeps: int = 1) -> PlanModel:
    params = paper.vehicle.params()
    return PlanModel(discretise(continuous_model(params), paper.time.dt_s), params, kind, substeps)


def _expr_step(plan: PlanModel, x: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
    xs, us, ws = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("w", 6)
    f = ca.Function("f", [xs, us, ws], [plan.step_expr(xs, us, ws)])
    return f(x, u, w).full().ravel()


def test_the_nonlinear_plan_steps_as_the_plant() -> None:
    """The same equations and integrator as the plant (common/model.py): at the plant's
    substeps the plan's step (expression and numbers) is the plant's to rounding."""
    paper = scn.load()
    plan = _model(paper, "nonlinear", RK4_SUBSTEPS)
    params = plan.params
    x = np.array([0.3, 0.8, 1.2, -0.4, 0.25, -0.6])
    u = np.array([1.1 * params.hover_thrust_n, 0.3 * params.torque_max_n_m])
    w = np.array([0.0, 0.1, 0.0, -0.2, 0.0, 0.05])
    truth = nonlinear_step(x, u, w, params, paper.time.dt_s)
    np.testing.assert_allclose(_expr_step(plan, x, u, w), truth, rtol=0, atol=1e-13)
    np.testing.assert_allclose(
        plan.step(x, u), nonlinear_step(x, u, np.zeros(6), params, paper.time.dt_s), atol=1e-13
    )
    # one RK4 step (the default) is within 1e-6 of the plant over an interval at 0.25 rad
    coarse = _model(paper, "nonlinear", 1)
    assert np.abs(_expr_step(coarse, x, u, w) - truth).max() < 1e-6


def test_the_linear_plan_steps_as_the_exact_zoh() -> None:
    paper = scn.load()
    plan = _model(paper, "linear")
    x = np.array([0.3, 0.8, 1.2, -0.4, 0.25, -0.6])
    u = np.array([0.3, 1e-6])
    w = np.array([0.0, 0.1, 0.0, -0.2, 0.0, 0.05])
    np.testing.assert_allclose(_expr_step(plan, x, u, w), step(plan.linear, x, u, w), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(plan.step(x, u), step(plan.linear, x, u))


def _leader_problem(scenario: scn.Scenario) -> tuple[AgentOCP, np.ndarray, np.ndarray]:
    plan = plan_model(scenario)
    n = scenario.time.horizon_steps
    ocp = AgentOCP(plan.linear, plan.params, scenario.cost, OcpShape(n, 0, True), scenario.solver, plan=plan)
    x0 = scenario.initial_states()["leader"].copy()
    x0[[0, 2]] += (0.6, -0.4)  # off the reference, so the bounds and the roll bound are met
    t = np.arange(n + 1) * scenario.time.dt_s
    return ocp, x0, scenario.reference.trajectory().state(t)


def test_one_rti_step_on_the_leaders_qp_is_its_optimum() -> None:
    """Linear dynamics, quadratic cost: the one QP is the problem, from any warm start."""
    scenario = scn.load(overrides={"noise.kind": "none"})
    ocp, x0, ref = _leader_problem(scenario)
    ocp.record = []
    ocp.solve(x0, ref)
    args = ocp.record[0]
    rng = np.random.default_rng(3)
    args = {**args, "x0": args["x0"] + rng.normal(0.0, 0.1, args["x0"].shape)}  # a poor guess
    rti = RealTimeIteration(ocp.problem_dict, ocp.least_squares, 6 * (scenario.time.horizon_steps + 1))
    sol = rti(**args)
    assert rti.stats()["success"]
    best = ocp.tight_reference()(**args)
    worst = np.abs(ocp.first_input_scaled(sol["x"]) - ocp.first_input_scaled(best["x"])).max()
    assert worst < 1e-6
    assert float(sol["f"][0]) == pytest.approx(float(best["f"][0]), rel=1e-7)


def test_the_nonlinear_optimum_is_a_fixed_point_of_the_rti() -> None:
    """At Ipopt's optimum of the nonlinear problem (attitude-bound: torque authority, the
    soft roll bound's rows), the RTI step is zero: it converges to the NMPC's answer."""
    scenario = scn.load(ATTITUDE_BOUND, {"noise.kind": "none", "solver.plan_model": "nonlinear"})
    ocp, x0, ref = _leader_problem(scenario)
    ocp.record = []
    ocp.solve(x0, ref)
    args = ocp.record[0]
    best = ocp.tight_reference()(**args)
    at_optimum = {
        **args,
        "x0": np.ravel(best["x"]),
        "lam_x0": np.ravel(best["lam_x"]),
        "lam_g0": np.ravel(best["lam_g"]),
    }
    rti = RealTimeIteration(ocp.problem_dict, ocp.least_squares, 6 * (scenario.time.horizon_steps + 1))
    sol = rti(**at_optimum)
    assert rti.stats()["success"]
    n_dyn = 6 * (scenario.time.horizon_steps + 1)
    step_size = np.abs(sol["x"][n_dyn:] - np.ravel(best["x"])[n_dyn:]).max()
    # in fractions of the bounds; the cost is nearly flat in a torque of this authority
    assert step_size < 1e-5
    assert float(sol["f"][0]) == pytest.approx(float(best["f"][0]), rel=1e-9)
    # and its first input is not the linear plan's: the model matters at this roll
    assert np.abs(np.ravel(best["x"])[4::6]).max() > 0.2


@pytest.mark.parametrize(
    ("role", "method"), [("leader", "daqp"), ("leader", "piqp"), ("follower", "gn"), ("follower", "sqp")]
)
def test_a_method_that_plans_linear_only_says_so(role: str, method: str) -> None:
    overrides = {
        "solver.plan_model": "nonlinear",
        f"solver.{role}_method": method,
        "safety.separation_m": 0.0,
    }
    with pytest.raises(scn.ScenarioError) as err:
        scn.load(overrides={**overrides, "cost.terminal_set": "none"})
    assert err.value.path == f"solver.{role}_method" and "linear model only" in str(err.value)


def test_the_rti_takes_the_nonlinear_model_and_the_roll_bound() -> None:
    s = scn.load(
        ATTITUDE_BOUND,
        {"solver.plan_model": "nonlinear", "solver.leader_method": "rti", "solver.follower_method": "rti"},
    )
    assert s.solver.plan_model == "nonlinear"
    with pytest.raises(scn.ScenarioError) as err:
        scn.load(overrides={"solver.plan_model": "quadratic"})
    assert err.value.path == "solver.plan_model"
