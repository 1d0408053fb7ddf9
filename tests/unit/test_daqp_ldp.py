"""DAQP in least-distance form handed only the constraints within a step's reach
(agents/daqp_ldp.py): the answer is the whole QP's, whatever the reach."""

from __future__ import annotations

import numpy as np
import pytest

from agents.daqp_ldp import DenseHessian, GaussNewtonHessian, LeastDistanceQP, Reach

INF = np.inf


def _qp(rng: np.random.Generator, n: int, n_rows: int) -> dict[str, np.ndarray]:
    """A strictly convex QP in the step ``x`` from a feasible start ``x = 0``, whose
    unconstrained optimum lies far outside its box and rows, so that some of each bind."""
    m = rng.standard_normal((n, n))
    h = m @ m.T + n * np.eye(n)
    g = 8.0 * n * rng.standard_normal(n)
    return {
        "h": h,
        "g": g,
        "lower": -rng.uniform(0.05, 1.0, n),
        "upper": rng.uniform(0.05, 1.0, n),
        "a": rng.standard_normal((n_rows, n)),
        "lba": np.where(rng.random(n_rows) < 0.5, -rng.uniform(0.1, 2.0, n_rows), -INF),
        "uba": rng.uniform(0.1, 2.0, n_rows),
    }


def _solve(solver: LeastDistanceQP, qp: dict[str, np.ndarray], reach: Reach | None, bound: bool):
    return solver.solve(
        qp["g"],
        qp["lower"],
        qp["upper"],
        a=qp["a"],
        lba=qp["lba"],
        uba=qp["uba"],
        h=None if bound else qp["h"],
        reach=reach,
    )


@pytest.mark.parametrize("bound", [False, True], ids=["hessian-given", "hessian-bound"])
@pytest.mark.parametrize("reach", [0.0, 1e-3, 0.1, 10.0])
def test_a_solve_handed_the_constraints_within_reach_is_the_whole_qps(reach: float, bound: bool) -> None:
    rng = np.random.default_rng(11)
    binding = 0
    for _ in range(20):
        qp = _qp(rng, 14, 9)
        solver = LeastDistanceQP(14)
        if bound:
            solver.bind_hessian(qp["h"])
        whole = _solve(solver, qp, None, bound)
        screened = _solve(solver, qp, Reach(reach, reach), bound)
        assert whole is not None and screened is not None
        binding += int(np.count_nonzero(whole.lam_x) + np.count_nonzero(whole.lam_a))
        np.testing.assert_allclose(screened.x, whole.x, atol=1e-9)
        np.testing.assert_allclose(screened.lam_x, whole.lam_x, atol=1e-7)
        np.testing.assert_allclose(screened.lam_a, whole.lam_a, atol=1e-7)
        assert screened.cost == pytest.approx(whole.cost, rel=1e-10)
    assert binding > 40  # the problems bind bounds and rows, so a reach of 0 leaves binding ones out


def test_a_reach_too_short_costs_a_solve_again_and_a_long_enough_one_does_not(monkeypatch) -> None:
    rng = np.random.default_rng(5)
    qp = _qp(rng, 10, 6)
    solver = LeastDistanceQP(10)
    rounds: list[int] = []
    kept = solver._solve_kept

    def counted(*args, **kwargs):
        rounds.append(1)
        return kept(*args, **kwargs)

    monkeypatch.setattr(solver, "_solve_kept", counted)
    whole = _solve(solver, qp, None, False)
    reach = float(np.max(np.abs(whole.x)))
    moved = float(np.max(np.abs(qp["a"] @ whole.x)))
    rounds.clear()
    _solve(solver, qp, Reach(reach, moved), False)
    assert len(rounds) == 1
    rounds.clear()
    _solve(solver, qp, Reach(0.0, 0.0), False)
    assert len(rounds) > 1


def test_a_start_active_constraint_is_handed_to_daqp_however_far_the_reach() -> None:
    # min (x - 2)^2 / 2 on -1 <= x <= 1 from a start that knows the upper bound binds
    solver = LeastDistanceQP(1)
    got = solver.solve(
        np.array([-2.0]),
        np.array([-1.0]),
        np.array([1.0]),
        lam_x=np.array([1.0]),
        h=np.eye(1),
        reach=Reach(0.0, 0.0),
    )
    assert got is not None
    assert got.x[0] == pytest.approx(1.0)
    assert got.lam_x[0] == pytest.approx(1.0)


def _box_qp(rng: np.random.Generator, n: int, n_rows: int) -> dict[str, np.ndarray]:
    """A QP like :func:`_qp` whose rows do not bind (they lie beyond the box)."""
    qp = _qp(rng, n, n_rows)
    qp["lba"], qp["uba"] = np.full(n_rows, -INF), np.abs(qp["a"]).sum(axis=1) + 1.0
    return qp


def test_a_start_holding_the_optimums_active_bounds_is_solved_without_daqp(monkeypatch) -> None:
    rng = np.random.default_rng(7)
    for _ in range(10):
        qp = _box_qp(rng, 12, 5)
        solver = LeastDistanceQP(12)
        whole = _solve(solver, qp, None, False)
        assert np.count_nonzero(whole.lam_x) > 0 and not np.any(whole.lam_a)
        with monkeypatch.context() as patch:
            patch.setattr(solver, "_solve_kept", lambda *args, **kwargs: pytest.fail("DAQP was called"))
            hot = solver.solve(
                qp["g"], qp["lower"], qp["upper"], whole.lam_x, qp["a"], qp["lba"], qp["uba"], h=qp["h"]
            )
        np.testing.assert_allclose(hot.x, whole.x, atol=1e-9)
        np.testing.assert_allclose(hot.lam_x, whole.lam_x, atol=1e-7)
        assert hot.cost == pytest.approx(whole.cost, rel=1e-10)


@pytest.mark.parametrize("wrong", ["a bound too many", "a bound too few", "the wrong side", "a row"])
def test_a_start_whose_active_set_is_wrong_still_gives_the_whole_qps_optimum(wrong: str) -> None:
    rng = np.random.default_rng(13)
    for _ in range(10):
        qp = _qp(rng, 12, 5)
        solver = LeastDistanceQP(12)
        whole = _solve(solver, qp, None, False)
        lam_x, lam_a = whole.lam_x.copy(), whole.lam_a.copy()
        active, inactive = np.flatnonzero(lam_x), np.flatnonzero(lam_x == 0)
        if wrong == "a bound too many":
            lam_x[inactive[0]] = 1.0
        elif wrong == "a bound too few":
            lam_x[active[0]] = 0.0
        elif wrong == "the wrong side":
            lam_x[active[0]] = -lam_x[active[0]]
        else:
            lam_a[:] = 0.0
            lam_a[0] = -1.0
        got = solver.solve(
            qp["g"], qp["lower"], qp["upper"], lam_x, qp["a"], qp["lba"], qp["uba"], lam_a, h=qp["h"]
        )
        np.testing.assert_allclose(got.x, whole.x, atol=1e-9)
        np.testing.assert_allclose(got.lam_x, whole.lam_x, atol=1e-7)
        np.testing.assert_allclose(got.lam_a, whole.lam_a, atol=1e-7)


def _no_daqp(patch: pytest.MonkeyPatch, solver: LeastDistanceQP) -> None:
    patch.setattr(solver, "_solve_kept", lambda *args, **kwargs: pytest.fail("DAQP was called"))


def _hot(solver: LeastDistanceQP, qp: dict[str, np.ndarray], lam_x: np.ndarray, lam_a: np.ndarray):
    return solver.solve(
        qp["g"], qp["lower"], qp["upper"], lam_x, qp["a"], qp["lba"], qp["uba"], lam_a, h=qp["h"]
    )


def test_a_start_holding_a_row_the_optimum_leaves_is_solved_without_daqp(monkeypatch) -> None:
    """An interior point's degenerate multipliers hold rows active that the optimum does
    not need: the answer with the start's bounds and no row is tried first."""
    rng = np.random.default_rng(11)
    for _ in range(10):
        qp = _box_qp(rng, 12, 5)
        solver = LeastDistanceQP(12)
        whole = _solve(solver, qp, None, False)
        lam_a = np.zeros(5)
        lam_a[2] = 30.0
        with monkeypatch.context() as patch:
            _no_daqp(patch, solver)
            hot = _hot(solver, qp, whole.lam_x, lam_a)
        np.testing.assert_allclose(hot.x, whole.x, atol=1e-9)
        assert not np.any(hot.lam_a)


def test_a_start_holding_a_row_goes_to_daqp_first_after_one_whose_row_held_until_forgotten(
    monkeypatch,
) -> None:
    rng = np.random.default_rng(5)
    binding = _qp(rng, 12, 5)
    solver = LeastDistanceQP(12)
    whole = _solve(solver, binding, None, False)
    assert np.any(whole.lam_a)
    _hot(solver, binding, whole.lam_x, whole.lam_a)  # its row held: remembered
    free = _box_qp(rng, 12, 5)
    free_whole = _solve(LeastDistanceQP(12), free, None, False)
    lam_a = np.zeros(5)
    lam_a[0] = 30.0
    calls = []
    original = solver._solve_kept
    with monkeypatch.context() as patch:
        patch.setattr(solver, "_solve_kept", lambda *a, **k: calls.append(1) or original(*a, **k))
        got = _hot(solver, free, free_whole.lam_x, lam_a)
    assert calls, "the hot start was tried though the last such start's row held"
    np.testing.assert_allclose(got.x, free_whole.x, atol=1e-9)
    solver.forget()
    with monkeypatch.context() as patch:
        _no_daqp(patch, solver)
        _hot(solver, free, free_whole.lam_x, lam_a)


@pytest.mark.parametrize("kept", [np.arange(9), np.array([0, 2, 3, 7, 10, 11])], ids=["leading", "scattered"])
def test_a_hessian_by_its_parts_reads_as_the_whole_matrix(kept: np.ndarray) -> None:
    rng = np.random.default_rng(3)
    m = rng.standard_normal((12, 12))
    base, jac = m @ m.T + np.eye(12), rng.standard_normal((7, 12))
    whole = base + 2.0 * jac.T @ jac
    x = rng.standard_normal(12)
    for h in (GaussNewtonHessian(base, jac), DenseHessian(whole)):
        np.testing.assert_allclose(h.dense, whole, rtol=1e-13)
        np.testing.assert_allclose(h.times(x), whole @ x, rtol=1e-12)
        np.testing.assert_allclose(h.block(kept), whole[np.ix_(kept, kept)], rtol=1e-13)


def test_a_solve_given_the_hessian_by_its_parts_is_the_one_given_it_whole() -> None:
    rng = np.random.default_rng(17)
    for _ in range(10):
        qp = _qp(rng, 12, 5)
        jac = rng.standard_normal((7, 12))
        parts = GaussNewtonHessian(qp["h"], jac)
        qp["h"] = qp["h"] + 2.0 * jac.T @ jac
        whole = _solve(LeastDistanceQP(12), qp, None, False)
        for lam_x, lam_a in ((None, None), (whole.lam_x, whole.lam_a)):
            got = LeastDistanceQP(12).solve(
                qp["g"], qp["lower"], qp["upper"], lam_x, qp["a"], qp["lba"], qp["uba"], lam_a, h=parts
            )
            np.testing.assert_allclose(got.x, whole.x, atol=1e-9)
            np.testing.assert_allclose(got.lam_x, whole.lam_x, atol=1e-7)
