"""DAQP handed only the rows the box does not imply (agents/packed_rows.py): the same optimum."""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.packed_rows import PACK_ABOVE_ROWS, PackedDaqp, implied_by_box

INF = np.inf


def test_a_slack_row_the_slacks_bound_implies_is_found_and_one_it_does_not_is_kept() -> None:
    # x = (u, s) with u in [-1, 1] and s >= 0; rows on s alone, then one reading u
    a = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, -1.0], [1.0, 1.0], [1.0, 0.0]])
    a0 = np.array([1.0, -0.5, 0.0, 5.0, 0.0])
    lower = np.array([0.0, 0.0, -INF, 0.0, -2.0])
    upper = np.array([INF, INF, 0.0, INF, 2.0])
    lbx, ubx = np.array([-1.0, 0.0]), np.array([1.0, INF])
    found = implied_by_box(a, a0, lower, upper, lbx, ubx)
    # s + 1 >= 0 holds for s >= 0; s - 0.5 >= 0 does not; -s <= 0 does; the last two read u
    # (the fourth is implied, the fifth too, but a row reading a bounded variable is kept)
    assert found.tolist() == [True, False, True, False, False]


def test_an_empty_row_whose_bounds_exclude_zero_is_kept_so_the_qp_stays_infeasible() -> None:
    a = np.zeros((1, 2))
    assert not implied_by_box(a, np.zeros(1), np.array([1.0]), np.array([INF]), -np.ones(2), np.ones(2))[0]


def _random_qp(rng: np.random.Generator, n_u: int, n_s: int, n_rows: int) -> dict[str, np.ndarray]:
    """A box QP in (u, s) whose rows are separation-like: posed ones on u and a slack, left-out
    ones on a slack alone (``s_j >= -1``)."""
    n = n_u + n_s
    m = rng.standard_normal((n, n))
    h = m @ m.T + n * np.eye(n)
    g = rng.standard_normal(n)
    a = np.zeros((n_rows, n))
    posed = rng.random(n_rows) < 0.3
    a[posed, :n_u] = rng.standard_normal((int(posed.sum()), n_u))
    a[np.arange(n_rows), n_u + rng.integers(0, n_s, n_rows)] = 1.0
    lba = np.where(posed, rng.uniform(-1.0, 0.5, n_rows), -1.0)
    return {
        "h": h,
        "g": g,
        "a": a,
        "lba": lba,
        "uba": np.full(n_rows, INF),
        "lbx": np.r_[-np.ones(n_u), np.zeros(n_s)],
        "ubx": np.r_[np.ones(n_u), np.full(n_s, INF)],
    }


def test_the_packed_solve_is_the_full_solve() -> None:
    rng = np.random.default_rng(3)
    n_u, n_s, n_rows = 12, 4, PACK_ABOVE_ROWS + 21
    n = n_u + n_s
    full = ca.conic(
        "full",
        "daqp",
        {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(n_rows, n)},
        {"error_on_fail": False},
    )
    packed = PackedDaqp(n, n_rows)
    for _ in range(20):
        qp = _random_qp(rng, n_u, n_s, n_rows)
        ref = full(
            h=qp["h"], g=qp["g"], a=qp["a"], lba=qp["lba"], uba=qp["uba"], lbx=qp["lbx"], ubx=qp["ubx"]
        )
        keep = ~implied_by_box(qp["a"], np.zeros(n_rows), qp["lba"], qp["uba"], qp["lbx"], qp["ubx"])
        pk = packed.packing_for(qp["a"], np.zeros(n_rows), qp["lba"], qp["uba"], qp["lbx"], qp["ubx"])
        assert np.array_equal(pk.kept, np.flatnonzero(keep))
        assert pk.size == pk.kept.size < n_rows  # the left-out rows made it smaller
        sol = packed(
            pk,
            h=qp["h"],
            g=qp["g"],
            lbx=qp["lbx"],
            ubx=qp["ubx"],
            a=pk.take(qp["a"]),
            lba=pk.take(qp["lba"]),
            uba=pk.take(qp["uba"]),
        )
        np.testing.assert_allclose(sol["x"], np.array(ref["x"]).ravel(), atol=1e-10)
        lam_rows = pk.unpack(sol["lam_a"])
        np.testing.assert_allclose(lam_rows, np.array(ref["lam_a"]).ravel(), atol=1e-9)
        assert np.all(lam_rows[~keep] == 0.0)


def test_a_small_problem_is_solved_whole_with_its_own_arrays() -> None:
    rng = np.random.default_rng(4)
    qp = _random_qp(rng, 6, 2, PACK_ABOVE_ROWS)
    family = PackedDaqp(8, PACK_ABOVE_ROWS)
    assert not family.packs
    pk = family.packing_for(qp["a"], np.zeros(PACK_ABOVE_ROWS), qp["lba"], qp["uba"], qp["lbx"], qp["ubx"])
    assert pk.size == PACK_ABOVE_ROWS and pk.take(qp["a"]) is qp["a"]  # no test, no copy
