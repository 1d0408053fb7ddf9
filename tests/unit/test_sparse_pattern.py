"""A sparse matrix of fixed pattern, and the followers' Jacobian formed with it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.controller import AgentController
from agents.sparse_pattern import SparsePattern
from common import scenario as scn


@given(st.integers(1, 8), st.integers(1, 8), st.integers(0, 2**32 - 1))
def test_a_filled_pattern_is_the_dense_matrix_of_its_triplets(n_rows: int, n_cols: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    cells = rng.permutation(n_rows * n_cols)[: rng.integers(1, n_rows * n_cols + 1)]
    row, col = np.divmod(cells, n_cols)
    values = rng.normal(size=cells.size)
    dense = np.zeros((n_rows, n_cols))
    dense[row, col] = values
    pattern = SparsePattern(row, col, (n_rows, n_cols))
    np.testing.assert_array_equal(pattern.filled(values).toarray(), dense)
    other = rng.normal(size=(n_cols, 3))
    np.testing.assert_allclose(pattern.filled(values) @ other, dense @ other, rtol=1e-14, atol=1e-14)


def test_a_position_twice_is_refused() -> None:
    with pytest.raises(ValueError, match="each position once"):
        SparsePattern(np.array([0, 0]), np.array([1, 1]), (2, 2))


@pytest.mark.parametrize("path", [None, "scenarios/helix.toml"], ids=["plane", "space"])
def test_the_followers_jacobian_is_the_dense_product(path: str | None) -> None:
    """Gauss-Newton's Jacobian in the inputs: the residuals' nonzeros, in the order CasADi's
    residual function gives them, scattered into the states they read, times the map from
    the inputs to those states."""
    methods = {"solver.leader_method": "daqp", "solver.follower_method": "gn"}
    scenario = scn.load(path, overrides=methods) if path else scn.load(overrides=methods)
    gn = AgentController(scenario, "f1").ocp._fast
    sparsity = gn._residuals.fn.sparsity_out("j")
    nonzeros = np.random.default_rng(3).normal(size=sparsity.nnz())
    rows, cols = sparsity.get_triplet()
    dense = np.zeros(sparsity.shape)
    dense[rows, cols] = nonzeros
    assert dense.shape[0] > 0 and gn._jac.nnz == sparsity.nnz()
    np.testing.assert_allclose(gn._jacobian(nonzeros), dense @ gn._positions_map, rtol=1e-13, atol=1e-13)
