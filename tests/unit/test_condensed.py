"""The condensed rows against CasADi's own condensing of the same expressions."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from agents.condensed import Condensing
from agents.controller import AgentController
from common import scenario as scn


@pytest.mark.parametrize("sparse_above", [0, None, 10**9], ids=["by-pattern", "by-size", "dense"])
@pytest.mark.parametrize("path", [None, "scenarios/helix.toml"], ids=["plane", "space"])
def test_the_condensed_rows_are_the_rows_with_the_states_put_in(path, sparse_above) -> None:
    """``A V + a0`` is the rows' expression with ``X = Mv V + X0(p)`` substituted, for any
    parameters (the rows are linear in them only through their coefficients), whichever
    way they are condensed."""
    scenario = scn.load(path) if path else scn.load()
    t = AgentController(scenario, "f1").ocp.transcription
    cond = Condensing(t.problem, t.n_dyn, sparse_above)
    rows = cond.substitute(t.problem["g"][t.n_dyn :])
    v = cond.inputs
    reference = ca.Function(
        "rows",
        [cond.p],
        [ca.densify(ca.jacobian(rows, v)), ca.substitute(rows, v, ca.DM.zeros(v.numel()))],
    )
    rng = np.random.default_rng(7)
    for _ in range(3):
        p = rng.normal(size=cond.p.numel())
        a, a0 = cond.rows(p)
        want_a, want_a0 = (np.array(m) for m in reference(p))
        assert a.shape == want_a.shape == (cond.n_rows, v.numel())
        np.testing.assert_allclose(a, want_a, rtol=0, atol=1e-12 * max(1.0, np.abs(want_a).max()))
        np.testing.assert_allclose(a0, want_a0.ravel(), rtol=0, atol=1e-12 * max(1.0, np.abs(want_a0).max()))
        np.testing.assert_array_equal(cond.rows(p, cond.affine_offset(p))[0], a)
