"""Each agent's OCP: bounds, slot distances, warm start and the failure path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.ipopt_options import ipopt_options
from agents.ocp import AgentOCP, OcpShape
from common import scenario as scn
from common.model import POSITION, continuous_model, discretise
from common.plan import aged
from mission.closed_loop import closed_loop_metrics, run_closed_loop


def _bounds_hold(inputs: np.ndarray, scenario: scn.Scenario) -> bool:
    p = scenario.vehicle.params()
    tol = 1e-9
    return bool(
        np.all(inputs[:, 0] >= -tol)
        and np.all(inputs[:, 0] <= p.thrust_max_n * (1 + tol))
        and np.all(np.abs(inputs[:, 1]) <= p.torque_max_n_m * (1 + tol))
    )


@pytest.fixture(scope="module")
def noisy_run(paper: scn.Scenario):
    scenario = scn.load(overrides={"noise.kind": "both", "seed": 11})
    return scenario, run_closed_loop(scenario)


def test_bounds_hold_in_every_solution(noisy_run) -> None:
    scenario, result = noisy_run
    for agent, u in result.controls.items():
        assert _bounds_hold(u, scenario), agent
    # the noisy loop does reach the bounds, so the check is not vacuous
    torque = np.concatenate([u[:, 1] for u in result.controls.values()])
    assert np.max(np.abs(torque)) == pytest.approx(scenario.vehicle.params().torque_max_n_m, rel=1e-6)


def test_follower_plans_hold_slot_distances(nominal: scn.Scenario) -> None:
    """Every follower plan of the nominal closed loop keeps its distances within 1e-3 m of d
    to the neighbours' plans it was solved against (their step k-1 plans, shifted), once
    the first exchanges have replaced the hover priors of step 0 (k >= 5).  Table II's cost
    (no roll-rate damping, which trades a little distance for a calmer roll)."""
    nominal = dataclasses.replace(nominal, cost=dataclasses.replace(nominal.cost, attitude_diag=(0.0, 0.0)))
    worst: dict[tuple[str, str], float] = {}
    previous: dict = {}
    geometry = nominal.formation_geometry()
    model = discretise(continuous_model(nominal.vehicle.params()), nominal.time.dt_s)

    def check(k: int, _total: int, decisions: dict) -> None:
        for f in nominal.followers if k >= 5 else ():
            for n, d in geometry.neighbours(f).items():
                against = aged(previous[n].plan, k, model)[:, list(POSITION)]
                gap = np.linalg.norm(decisions[f].plan.positions() - against, axis=1)
                worst[(f, n)] = max(worst.get((f, n), 0.0), float(np.max(np.abs(gap - d))))
        previous.update(decisions)

    short = dataclasses.replace(nominal, time=dataclasses.replace(nominal.time, duration_s=3.0))
    run_closed_loop(short, on_step=check)
    assert len(worst) == 4
    assert max(worst.values()) < 1e-3, worst


def test_warm_start_gives_the_cold_solution(nominal: scn.Scenario) -> None:
    """The leader's QP has one optimum: warm and cold starts agree.  The followers' problem
    is flat in the (nearly free) torque, so there only the figures are compared."""
    short = dataclasses.replace(nominal, time=dataclasses.replace(nominal.time, duration_s=2.0))
    warm = run_closed_loop(short)
    cold = run_closed_loop(short, warm_start=False)
    np.testing.assert_allclose(warm.states["leader"], cold.states["leader"], atol=1e-7)
    assert np.mean(warm.iterations["f1"]) < np.mean(cold.iterations["f1"])
    a = closed_loop_metrics(short, warm, "w")["formation_rmse_m"]
    b = closed_loop_metrics(short, cold, "c")["formation_rmse_m"]
    assert max(a.values()) < 1e-3 and max(b.values()) < 1e-3


def test_failure_returns_the_shifted_plan_then_hover(nominal: scn.Scenario) -> None:
    params = nominal.vehicle.params()
    model = discretise(continuous_model(params), nominal.time.dt_s)
    n = nominal.time.horizon_steps
    ocp = AgentOCP(model, params, nominal.cost, OcpShape(n, 0, True), nominal.solver)
    t = np.arange(n + 1) * nominal.time.dt_s
    ref = nominal.reference.trajectory()
    x0 = nominal.initial_states()["leader"]
    good = ocp.solve(x0, ref.state(t))
    assert good.success
    bad_x0 = x0.copy()
    bad_x0[2] = np.nan  # Ipopt cannot evaluate the problem
    first = ocp.solve(bad_x0, ref.state(t + nominal.time.dt_s))
    assert not first.success and "shifted previous plan" in first.status
    np.testing.assert_array_equal(first.control, good.inputs[1])
    for _ in range(n):
        last = ocp.solve(bad_x0, ref.state(t))
    assert "hover" in last.status
    np.testing.assert_array_equal(last.control, params.hover_input)
    recovered = ocp.solve(x0, ref.state(t))
    assert recovered.success


def test_time_cap_gives_the_safe_control(nominal: scn.Scenario) -> None:
    params = nominal.vehicle.params()
    model = discretise(continuous_model(params), nominal.time.dt_s)
    n = nominal.time.horizon_steps
    capped = dataclasses.replace(nominal.solver, max_iter=1, cold_max_iter=1)  # warm and cold alike
    ocp = AgentOCP(model, params, nominal.cost, OcpShape(n, 2, False), capped, (0.5, 0.5), warm_start=False)
    x0 = nominal.initial_states()["f1"]
    ref = np.tile(x0, (n + 1, 1))
    far = np.full((2, n + 1, 2), 5.0)
    res = ocp.solve(x0, ref, far)
    assert not res.success and "hover failsafe" in res.status
    np.testing.assert_array_equal(res.control, params.hover_input)


def test_ipopt_options_are_complete() -> None:
    leader = ipopt_options(
        max_iter=10, tol=1e-8, max_wall_time_s=0.1, linear_solver="mumps", quadratic=True, warm_start=True
    )
    follower = ipopt_options(
        max_iter=10, tol=1e-8, max_wall_time_s=0.1, linear_solver="mumps", quadratic=False, warm_start=False
    )
    assert leader["ipopt"]["hessian_constant"] == "yes" and follower["ipopt"]["hessian_constant"] == "no"
    assert leader["ipopt"]["jac_c_constant"] == "yes" and leader["ipopt"]["warm_start_init_point"] == "yes"
    assert "warm_start_init_point" not in follower["ipopt"]
    assert leader["ipopt"]["max_wall_time"] == 0.1 and leader["print_time"] is False


def test_mumps_scaling_off_changes_no_solution(nominal: scn.Scenario, monkeypatch) -> None:
    """The shipped Ipopt options switch MUMPS's scaling off for speed: with it back on, the
    closed loop is the same to 1e-9."""
    import agents.ocp

    short = dataclasses.replace(nominal, time=dataclasses.replace(nominal.time, duration_s=2.0))
    without = run_closed_loop(short)

    def scaled(**kw):
        opts = ipopt_options(**kw)
        opts["ipopt"].update(mumps_permuting_scaling=7, mumps_scaling=77)  # MUMPS's defaults
        return opts

    monkeypatch.setattr(agents.ocp, "ipopt_options", scaled)
    with_scaling = run_closed_loop(short)
    for agent in short.agents.ids:
        np.testing.assert_allclose(with_scaling.states[agent], without.states[agent], rtol=0, atol=1e-9)


def test_compiled_path_gives_the_vm_solution_and_caches(nominal: scn.Scenario, tmp_path, monkeypatch) -> None:
    """solver.compiled: the closed loop on C compiled with cc equals CasADi's VM to 1e-12; the
    libraries land in the cache (one per problem shape) and a second build compiles nothing.
    A 0.25 s horizon: the same code path, and C that compiles in a fraction of the paper's
    problem's time (its compile is `formation up --compiled`'s test, tests/integration/test_up.py)."""
    monkeypatch.setenv("QUAD_FORMATION_CACHE", str(tmp_path))
    short = dataclasses.replace(
        nominal, time=dataclasses.replace(nominal.time, duration_s=1.0, horizon_s=0.25)
    )
    compiled = dataclasses.replace(short, solver=dataclasses.replace(short.solver, compiled=True))
    vm_run = run_closed_loop(short)
    cc_run = run_closed_loop(compiled)
    for agent in short.agents.ids:
        np.testing.assert_allclose(cc_run.states[agent], vm_run.states[agent], rtol=0, atol=1e-12)
    libraries = sorted(tmp_path.glob("ocp-*.so"))
    assert len(libraries) == 2  # the leader's problem, and the one both followers share
    stamps = [p.stat().st_mtime_ns for p in libraries]
    run_closed_loop(compiled)
    assert [p.stat().st_mtime_ns for p in sorted(tmp_path.glob("ocp-*.so"))] == stamps


def test_compiled_path_without_a_compiler_is_a_clear_error(tmp_path) -> None:
    from agents.compiled import CompileError, compiled_library

    with pytest.raises(CompileError, match="not on PATH"):
        compiled_library("int x;", tmp_path, compiler="no-such-cc")
    with pytest.raises(CompileError, match="failed"):
        compiled_library("this is not C", tmp_path)
    with pytest.raises(CompileError, match="no compiled library"):  # in flight: never compile
        compiled_library("int x;", tmp_path, compile_missing=False)
    assert not list(tmp_path.glob("ocp-*.so"))


def test_move_blocking_holds_each_move_over_its_block(nominal: scn.Scenario) -> None:
    """A 3 s window in blocks of 2 has the 30 free moves of the 1.5 s window of single
    intervals, each input held over its block; blocking of 1 is the unblocked problem."""
    params = nominal.vehicle.params()
    model = discretise(continuous_model(params), nominal.time.dt_s)
    n = 2 * nominal.time.horizon_steps
    ocp = AgentOCP(model, params, nominal.cost, OcpShape(n, 0, True, move_block=2), nominal.solver)
    assert ocp.shape.moves == nominal.time.horizon_steps
    t = np.arange(n + 1) * nominal.time.dt_s
    x0 = nominal.initial_states()["leader"].copy()
    x0[2] -= 0.5  # off the reference: the moves differ from hover
    res = ocp.solve(x0, nominal.reference.trajectory().state(t))
    assert res.success and res.inputs.shape == (n, 2)
    np.testing.assert_array_equal(res.inputs[0::2], res.inputs[1::2])
    assert np.ptp(res.inputs[:, 0]) > 1e-3
    with pytest.raises(ValueError, match="move_block"):
        OcpShape(n, 0, True, move_block=n + 1)
    with pytest.raises(scn.ScenarioError) as err:
        scn.load(overrides={"solver.move_block": 31})
    assert err.value.path == "solver.move_block"


def test_a_shape_the_roles_cannot_have_is_refused() -> None:
    with pytest.raises(ValueError, match="n_others"):
        OcpShape(30, 2, False, -1)
    with pytest.raises(ValueError, match="n_neighbours"):
        OcpShape(30, 2, True)
    with pytest.raises(ValueError, match="horizon_steps"):
        OcpShape(0, 0, True)
