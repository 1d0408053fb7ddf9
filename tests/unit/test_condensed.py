"""The condensed Hessian and rows against CasADi on the condensed expression and the full rows."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from agents.condensed import Condensing, constant
from agents.controller import AgentController
from common import scenario as scn


@pytest.mark.parametrize("agent", ["leader", "f1"])
@pytest.mark.parametrize("path", [None, "scenarios/helix.toml"], ids=["plane", "space"])
def test_the_condensed_hessian_is_the_condensed_expressions_hessian(path: str | None, agent: str) -> None:
    """``T' H T`` from the full vector's Hessian is the Hessian in the inputs of the cost
    with the states put in (the leader's whole cost, a follower's quadratic part)."""
    methods = {"solver.leader_method": "daqp", "solver.follower_method": "gn"}
    scenario = scn.load(path, overrides=methods) if path else scn.load(overrides=methods)
    ocp = AgentController(scenario, agent).ocp
    t = ocp.transcription
    cond = Condensing(t.problem, t.n_dyn)
    expr = t.problem["f"] if agent == "leader" else t.least_squares["quadratic"]
    want = constant(ca.hessian(cond.substitute(expr), cond.inputs)[0], t.problem["x"], cond.p)
    got = cond.hessian(expr)
    assert got.shape == want.shape == (cond.inputs.numel(), cond.inputs.numel())
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())
    np.testing.assert_array_equal(got, got.T)
    assert np.linalg.eigvalsh(got).min() > 0.0  # what DAQP's Cholesky needs


@pytest.mark.parametrize(
    ("path", "overrides"),
    [
        ("scenarios/helix.toml", {}),
        (None, {"safety.separation_m": 0.0, "cost.terminal_set": "none"}),  # no rows at all
    ],
    ids=["space", "plane-without-rows"],
)
def test_the_condensed_rows_are_the_full_rows_at_the_states_the_inputs_give(path, overrides) -> None:
    """``A V + a0`` is the full problem's rows after the dynamics at ``(X(V), V)``, sized
    (n_rows, n_inputs) even when there are none."""
    methods = {"solver.leader_method": "daqp", "solver.follower_method": "gn", **overrides}
    scenario = scn.load(path, overrides=methods) if path else scn.load(overrides=methods)
    t = AgentController(scenario, "leader").ocp.transcription
    cond = Condensing(t.problem, t.n_dyn)
    rng = np.random.default_rng(7)
    p = rng.standard_normal(cond.p.numel())
    v = rng.standard_normal(cond.inputs.numel())
    a, a0 = cond.rows(p)
    assert a.shape == (cond.n_rows, cond.inputs.numel()) and a0.shape == (cond.n_rows,)
    g = ca.Function("g", [t.problem["x"], cond.p], [t.problem["g"]])
    x = np.concatenate([cond.mv @ v + cond.affine_offset(p), v])
    want = g(x, p).full().ravel()[t.n_dyn :]
    scale = 1.0 + np.abs(want).max(initial=0.0)
    np.testing.assert_allclose(a @ v + a0, want, rtol=1e-12, atol=1e-12 * scale)
