"""DAQP handed the least-distance form of a QP, formed by LAPACK and BLAS.

DAQP solves ``min 1/2 x'H x + g'x  s.t.  lower <= x <= upper, lba <= A x <= uba`` as the
least-distance problem ``min 1/2 |u|^2  s.t.  lower' <= M u <= upper'`` of ``u = R x +
R^-T g`` (``H = R'R``), ``M = [R^-1; A R^-1]``: the factorisation and ``M`` are its setup,
almost all of a solve here, and its own loops form them row by row.  Formed by LAPACK's
Cholesky and one triangular solve for every column at once, and handed to DAQP with no
Hessian (its least-distance problem as it is), the same answer (to 1e-10) took 0.26 ms a
call against 0.71 ms through CasADi's ``conic`` on a follower's QPs in space (132
variables, 108 rows) and 0.08 ms against 0.13 ms in the plane (66 and 68): the whole
solves' ratios are ``python -m bench.ocp --record``'s.  A constant Hessian's factor is
formed once (:meth:`LeastDistanceQP.bind_hessian`).

A Gauss-Newton step moves its constraints little, and most of them sit far from their
bounds: on the helix a follower's QP keeps its 12 slacks at zero and almost never a row
of its 108 active, and its first step changes no row's value by more than 0.22 m, its
second by more than 3 mm.  Handed a :class:`Reach` (the step's expected reach), a solve
hands DAQP only the constraints within twice that of their bounds, and those its warm
start holds active: ``M`` then has a few dozen rows, not ``n + m``.  The answer is checked
against every constraint left out; one it breaks joins the next round, so the answer is
always the whole QP's.

And most QPs are answered by their warm start's active set: given a Hessian, a solve first
takes the Newton step of the free variables with the start's active bounds held and no
row, and keeps it when the KKT conditions hold there (every bound and row kept, the held
bounds' multipliers of their side's sign): a Cholesky factor of the free block and two
triangular solves, no least-distance form and no DAQP.  A start holding rows active is
tried so too, unless the last such start's answer held a row (a swarm's close neighbour):
the rows an interior point's answer holds active are mostly degenerate (the helix
followers' problems recorded from Ipopt's flight start with their terminal box's rows
active, and 0.4 % of their QPs then reach DAQP, against 44 % without the try).

The multipliers of the least-distance problem's rows are the QP's (the rows are the same
constraints in other variables), with CasADi's sign: negative at a lower bound.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import daqp
import numpy as np
from scipy.linalg import lapack

INFINITY = 1e30
"""DAQP's infinity (its ``DAQP_INF``): a bound beyond it is no bound."""
_ACTIVE = 1
"""DAQP's sense of an inequality in the starting active set (its warm start) ..."""
_LOWER = 2
"""... at its lower bound (added to ``_ACTIVE``)."""
WARM_START_TOL = 1e-6
"""A multiplier below this fraction of the largest (or of 1) starts its constraint
inactive: an interior-point answer (Ipopt's, after a takeover) holds a tiny multiplier
for every constraint, and DAQP started with all of them active spends its iterations
dropping them (the helix followers' problems recorded from Ipopt: 4.7 ms a solve against
1.7 ms)."""

REACH_MARGIN = 2.0
"""A constraint within this many times a step's expected reach of its bound is handed to
DAQP (:class:`Reach`)."""
BREAK_TOL = 1e-9
"""A constraint left out is broken by an answer beyond it by more than this (its units)."""
DUAL_TOL = 1e-12
"""An active bound's multiplier of the wrong sign beyond this fraction of the gradient's
largest entry (or of 1) rules its start's active set out."""


@dataclass(frozen=True)
class QpAnswer:
    """A QP's solution ``x`` and multipliers (CasADi's sign): of the box ``lam_x`` (n,) and
    of the general rows ``lam_a`` (m,); ``cost`` is ``1/2 x'H x + g'x``; ``kkt_checked``:
    the solve checked the KKT conditions at it (the hot start's answer), so a caller's
    check of DAQP's answers may skip it."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_a: np.ndarray
    cost: float
    kkt_checked: bool = False


class Hessian(Protocol):
    """A QP's Hessian (n, n), symmetric: what a solve reads of it."""

    @property
    def dense(self) -> np.ndarray:
        """The whole matrix."""

    def times(self, x: np.ndarray) -> np.ndarray:
        """``H x``."""

    def block(self, kept: np.ndarray) -> np.ndarray:
        """The block of the variables ``kept`` (ascending indices), ``H[kept][:, kept]``."""


@dataclass(frozen=True)
class DenseHessian:
    """A Hessian given whole."""

    matrix: np.ndarray

    @property
    def dense(self) -> np.ndarray:
        return self.matrix

    def times(self, x: np.ndarray) -> np.ndarray:
        return self.matrix @ x

    def block(self, kept: np.ndarray) -> np.ndarray:
        return _square_block(self.matrix, kept)


@dataclass(frozen=True)
class GaussNewtonHessian:
    """A Gauss-Newton step's Hessian ``base + 2 J'J`` by its parts (``base`` (n, n)
    symmetric, ``jac`` (m, n)): the hot start forms only its free variables' block, and
    the whole is formed when a solve comes to DAQP."""

    base: np.ndarray
    jac: np.ndarray

    @cached_property
    def dense(self) -> np.ndarray:
        return self.base + 2.0 * (self.jac.T @ self.jac)

    def times(self, x: np.ndarray) -> np.ndarray:
        return self.base @ x + 2.0 * (self.jac.T @ (self.jac @ x))

    def block(self, kept: np.ndarray) -> np.ndarray:
        jac = self.jac[:, : kept.size] if _leading(kept) else self.jac[:, kept]
        out = jac.T @ jac
        out *= 2.0
        out += _square_block(self.base, kept)
        return out


def _leading(kept: np.ndarray) -> bool:
    """Whether the ascending indices ``kept`` are the first ``kept.size``: their block is a
    view, no gather."""
    return bool(kept[-1] == kept.size - 1)


def _square_block(matrix: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """``matrix[kept][:, kept]`` (a view when ``kept`` is leading)."""
    if _leading(kept):
        return matrix[: kept.size, : kept.size]
    # rows first, then columns: numpy's two one-axis takes cost a quarter of np.ix_'s
    return matrix[kept][:, kept]


class LeastDistanceQP:
    """DAQP on box QPs in ``n`` variables with any number of general rows, each handed its
    least-distance form; a constant Hessian may be bound once (:meth:`bind_hessian`)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._bound: tuple[np.ndarray, np.ndarray] | None = None  # (H, L^-1) of a constant H
        self._rhs: dict[int, np.ndarray] = {}  # by row count: [I, A', g], I filled once
        self._bound_rows: dict[int, np.ndarray] = {}  # by row count: [R^-1; A R^-1], R^-1 filled once
        self.forget()

    def forget(self) -> None:
        """Forget what the last solves found (a solver just built): whether the last QP
        whose start held a row active answered with one active (:meth:`solve`)."""
        self._rows_held = False

    def bind_hessian(self, h: np.ndarray) -> None:
        """Factorise the constant Hessian ``h`` (n, n) once, for every later solve without one."""
        h = np.asarray(h, dtype=float)
        self._bound = (h, _inverse_factor(h))
        self._bound_rows.clear()

    def _right_hand_sides(self, m: int) -> np.ndarray:
        """The (n, n + m + 1) array ``[I, A', g]`` of ``m`` rows, its identity written once."""
        rhs = self._rhs.get(m)
        if rhs is None:
            rhs = self._rhs[m] = np.zeros((self.n, self.n + m + 1), order="F")
            rhs[:, : self.n] = np.eye(self.n)
        return rhs

    def _rows_of_bound(self, m: int) -> np.ndarray:
        """The (n + m, n) array ``[R^-1; A R^-1]`` of the bound Hessian for ``m`` rows, its
        ``R^-1`` written once."""
        rows = self._bound_rows.get(m)
        if rows is None:
            rows = self._bound_rows[m] = np.zeros((self.n + m, self.n))
            rows[: self.n] = self._bound[1].T
        return rows

    def solve(
        self,
        g: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        lam_x: np.ndarray | None = None,
        a: np.ndarray | None = None,
        lba: np.ndarray | None = None,
        uba: np.ndarray | None = None,
        lam_a: np.ndarray | None = None,
        h: np.ndarray | Hessian | None = None,
        reach: Reach | None = None,
    ) -> QpAnswer | None:
        """The optimum, warm-started from the active set of the multipliers given; ``h``
        (an array or a :class:`Hessian`; default: the bound one) must be positive definite.
        None when ``h`` is not, or when DAQP reports no optimum (infeasible, cycling, its
        iteration limit).

        With ``reach``, DAQP is handed only the constraints that can bind (:class:`Reach`);
        the others are checked at its answer, and any it breaks joins a solve again, so
        the answer is the whole QP's."""
        n = self.n
        if a is None:
            a, lba, uba = np.zeros((0, n)), np.zeros(0), np.zeros(0)
        a = np.asarray(a, dtype=float).reshape(-1, n)
        m = a.shape[0]
        lam_x = np.zeros(n) if lam_x is None else np.asarray(lam_x, dtype=float)
        lam_a = np.zeros(m) if lam_a is None else np.asarray(lam_a, dtype=float)
        sense = _warm_sense(np.concatenate([lam_x, lam_a]))
        if h is None:
            if self._bound is None:
                raise ValueError("no Hessian given and none bound")
            bound = _Objective(self._bound[0], g, None, self._bound[1])
            return self._solve_rounds(bound, (lower, upper), (a, lba, uba), sense, reach)
        if isinstance(h, np.ndarray):
            h = DenseHessian(np.asarray(h, dtype=float))
        rows_start = bool(sense[n:].any())
        # a start's active rows are often wrong (an interior point's degenerate
        # multipliers, a neighbour that moved away): the answer with none is tried
        # first unless the last such start's answer held a row
        if not (rows_start and self._rows_held):
            got = _on_start_active_set(h, g, (lower, upper, sense[:n]), (a, lba, uba))
            if got is not None:
                return got
        h = h.dense
        # h is symmetric: its transpose is the Fortran-ordered array LAPACK takes, uncopied
        factor, info = lapack.dpotrf(h.T, lower=1, clean=1)
        if info != 0:
            return None  # not positive definite
        got = self._solve_rounds(_Objective(h, g, factor, None), (lower, upper), (a, lba, uba), sense, reach)
        if rows_start and got is not None:
            self._rows_held = bool(got.lam_a.any())
        return got

    def _solve_rounds(
        self,
        objective: _Objective,
        box: tuple[np.ndarray, np.ndarray],
        rows: tuple[np.ndarray, np.ndarray, np.ndarray],
        sense: np.ndarray,
        reach: Reach | None,
    ) -> QpAnswer | None:
        """DAQP's optimum, handed the constraints within ``reach`` (all when None) and then
        every one its answer breaks, until it breaks none (:meth:`_solve_kept`'s arguments)."""
        n = self.n
        (lower, upper), (a, lba, uba) = box, rows
        m = a.shape[0]
        if reach is None:
            keep_x, keep_a = None, None
        else:
            keep_x = _can_bind(lower, upper, sense[:n] != 0, reach.bounds)
            keep_a = _can_bind(lba, uba, sense[n:] != 0, reach.rows)
        for _ in range(n + m + 1):  # each round keeps one constraint more, at least
            got = self._solve_kept(objective, (lower, upper), (a, lba, uba), sense, keep_x, keep_a)
            if got is None or keep_x is None:
                return got
            broken_x = ~keep_x & _breaks(got.x, lower, upper)
            broken_a = ~keep_a & _breaks(a @ got.x, lba, uba)
            if not (broken_x.any() or broken_a.any()):
                return got
            keep_x, keep_a = keep_x | broken_x, keep_a | broken_a
            sense = _warm_sense(np.concatenate([got.lam_x, got.lam_a]))
        raise AssertionError("unreachable: every constraint is kept by the last round")

    def _solve_kept(
        self,
        objective: _Objective,
        box: tuple[np.ndarray, np.ndarray],
        rows: tuple[np.ndarray, np.ndarray, np.ndarray],
        sense: np.ndarray,
        keep_x: np.ndarray | None,
        keep_a: np.ndarray | None,
    ) -> QpAnswer | None:
        """The optimum under the ``box`` (lower, upper) where ``keep_x`` and the ``rows`` (A,
        lower, upper) where ``keep_a`` (all when None), from the start's DAQP ``sense`` of
        every constraint."""
        n = self.n
        h, g, factor, l_inv = objective.h, objective.g, objective.factor, objective.l_inv
        (lower, upper), (a, lba, uba) = box, rows
        if keep_x is not None:
            lower, upper, a, lba, uba = lower[keep_x], upper[keep_x], a[keep_a], lba[keep_a], uba[keep_a]
            sense = sense[np.concatenate([keep_x, keep_a])]
        k, m = lower.size, a.shape[0]
        if factor is None:
            if keep_x is None:
                m_rows = self._rows_of_bound(m)
                np.matmul(a, m_rows[:n], out=m_rows[n:])
            else:
                m_rows = np.concatenate([l_inv.T[keep_x], a @ l_inv.T])
            v = l_inv @ g
        else:
            if keep_x is None:
                rhs = self._right_hand_sides(m)
            else:  # the kept bounds' columns of I only: the rows of M a solve is handed
                rhs = np.zeros((n, k + m + 1), order="F")
                rhs[np.flatnonzero(keep_x), np.arange(k)] = 1.0
            rhs[:, k:-1] = a.T
            rhs[:, -1] = g
            # one triangular solve gives (the kept columns of) L^-1, L^-1 A' and L^-1 g at once
            solved, info = lapack.dtrtrs(factor, rhs, lower=1)
            if info != 0:
                return None
            m_rows, v = solved[:, :-1].T, solved[:, -1]
            if keep_x is None:
                l_inv = solved[:, :n]
        shift = m_rows @ v
        hi = np.minimum(np.concatenate([upper, uba]) + shift, INFINITY)
        lo = np.maximum(np.concatenate([lower, lba]) + shift, -INFINITY)
        u, _, flag, info = daqp.solve(None, None, np.ascontiguousarray(m_rows), hi, lo, sense)
        if flag <= 0:
            return None
        if l_inv is not None:
            x = l_inv.T @ (np.asarray(u) - v)
        else:
            x, info_t = lapack.dtrtrs(factor, np.asarray(u) - v, lower=1, trans=1)
            if info_t != 0:
                return None
        lam = np.asarray(info["lam"], dtype=float)
        if keep_x is None:
            lam_x, lam_a = lam[:n], lam[n:]
        else:
            lam_x, lam_a = np.zeros(n), np.zeros(keep_a.size)
            lam_x[keep_x], lam_a[keep_a] = lam[:k], lam[k:]
        return QpAnswer(x, lam_x, lam_a, float(0.5 * x @ h @ x + g @ x))


@dataclass(frozen=True)
class _Objective:
    """A QP's objective ``1/2 x'h x + g'x`` with ``h`` factorised: its lower Cholesky factor
    ``factor``, or (a bound Hessian) ``l_inv``, the inverse of that factor; the other None."""

    h: np.ndarray
    g: np.ndarray
    factor: np.ndarray | None
    l_inv: np.ndarray | None


@dataclass(frozen=True)
class Reach:
    """How far a QP's answer is expected to move its constraints from ``x = 0``: at most
    ``bounds`` for a variable and ``rows`` for a row's value (their units).  A constraint
    farther than REACH_MARGIN times that from its bound at ``x = 0``, and inactive in the
    warm start, binds only where the expectation is wrong: DAQP is not handed it, and
    :meth:`LeastDistanceQP.solve` checks it at the answer instead."""

    bounds: float
    rows: float


def _can_bind(lower: np.ndarray, upper: np.ndarray, active: np.ndarray, reach: float) -> np.ndarray:
    """Which constraints ``lower <= . <= upper`` (whose value is 0 at the start) lie within
    REACH_MARGIN times ``reach`` of a bound, or are ``active`` in the warm start."""
    margin = REACH_MARGIN * reach
    return active | (lower >= -margin) | (upper <= margin)


def _breaks(values: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Which of ``lower <= values <= upper`` an answer breaks (beyond BREAK_TOL)."""
    return (values < lower - BREAK_TOL) | (values > upper + BREAK_TOL)


def _on_start_active_set(
    h: Hessian,
    g: np.ndarray,
    box: tuple[np.ndarray, np.ndarray, np.ndarray],
    rows: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> QpAnswer | None:
    """The optimum when it holds the start's active bounds (DAQP's ``sense`` of each in
    ``box``, with its lower and upper) and no row: the free variables' Newton step with the
    active ones at their bounds, if it keeps every bound and row (``rows``: A, lower, upper)
    and its active bounds' multipliers have their side's sign (the KKT conditions, so it is
    the optimum); None otherwise, and when ``h`` restricted to the free ones is not
    positive definite."""
    lower, upper, sense = box
    a, lba, uba = rows
    at_lower, at_upper = sense == _ACTIVE + _LOWER, sense == _ACTIVE
    x = np.where(at_lower, lower, np.where(at_upper, upper, 0.0))
    free = ~(at_lower | at_upper)
    if free.all():
        h_free, g_free = h.dense, g
    elif free.any():
        kept = np.flatnonzero(free)
        h_free, g_free = h.block(kept), g[kept]
        if x.any():  # x is zero but at the held bounds: (H x)[kept] is H[kept][:, held] x[held]
            g_free = g_free + h.times(x)[kept]
    else:
        h_free, g_free = None, g[:0]
    if g_free.size:
        # symmetric: its transpose is the Fortran-ordered array LAPACK takes (uncopied
        # when contiguous)
        factor, info = lapack.dpotrf(h_free.T, lower=1, clean=0)
        if info != 0:
            return None
        step, info = lapack.dpotrs(factor, -g_free, lower=1)
        if info != 0:
            return None
        x[free] = step
    else:
        step = g_free
    if _breaks(step, lower[free], upper[free]).any() or _breaks(a @ x, lba, uba).any():
        return None
    gradient = h.times(x) + g
    lam_x = np.where(free, 0.0, -gradient)  # CasADi's sign: negative at a lower bound
    tol = DUAL_TOL * (1.0 + float(np.max(np.abs(g), initial=0.0)))
    if (lam_x[at_lower] > tol).any() or (lam_x[at_upper] < -tol).any():
        return None
    return QpAnswer(x, lam_x, np.zeros(a.shape[0]), float(0.5 * x @ (gradient + g)), kkt_checked=True)


def _inverse_factor(h: np.ndarray) -> np.ndarray:
    """``L^-1`` of ``h = L L'`` (raises numpy's LinAlgError when ``h`` is not positive definite)."""
    lower_factor = np.linalg.cholesky(h)
    return np.linalg.solve(lower_factor, np.eye(h.shape[0]))  # once per solver: no need for speed


def _warm_sense(start: np.ndarray) -> np.ndarray:
    """DAQP's senses of a start from multipliers ``start``: active on the side of its sign."""
    floor = WARM_START_TOL * max(1.0, float(np.abs(start).max(initial=0.0)))
    sense = (start > floor).astype(np.intc)  # _ACTIVE where true
    sense[start < -floor] = _ACTIVE + _LOWER
    return sense
