"""The condensed Hessian against CasADi differentiating the condensed expression."""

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
