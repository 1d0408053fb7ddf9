"""A follower's OCP by Gauss-Newton SQP on its condensed problem.

The follower's cost is a convex quadratic in its scaled inputs V (control effort, roll,
slot and terminal terms, through the condensed dynamics of agents/condensed.py) plus the
distance terms, a sum of squares of residuals ``r`` of its planned positions
(agents/cost_terms.py).  Gauss-Newton replaces the residuals' curvature by ``2 J'J``, so
every subproblem is a strictly convex box QP in the 2N inputs::

    min_d  1/2 d' (Hq + 2 J'J) d + (Hq V + c(p) + 2 J' r)' d    s.t.  lb - V <= d <= ub - V

warm-started from the shifted plan (inputs and active bounds), with a backtracking line
search on the true cost.  A fixed point is a stationary point of the true problem (the
QP's linear term is the true gradient), so the method converges to the optimum Ipopt
finds, not to an approximation of it; the residuals are small there, so the linear rate
is fast (a step about 1/200 of the one before, on the paper's problems).

Structure, not a general solver, is what makes it fast: each residual depends on one
planned position, so ``J`` is a sparse row per residual times the constant map from the
inputs to the positions; each box QP is solved by DAQP (agents/daqp_ldp.py), a dual active-set
solver warm-started from the last QP's active set.  The rate being linear, the QP that
would only confirm convergence is not solved once the next step is predicted below
tolerance: most solves take two QPs (bench/ocp.py --record).

Constraint rows after the dynamics (linear in the inputs once condensed: the separating
half-planes, agents/separation.py) join each QP as general rows ``lba <= A (V + d) <= uba``;
the line search then measures the exact L1 merit ``cost + mu * violation`` (mu above the
rows' multipliers), so a start that violates them is led back, and a feasible one stays.

:class:`GaussNewtonQP` is called like the sparse problem's Ipopt and answers with the full
solution and Ipopt-like statistics (``success``, ``iter_count``, ``return_status``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.condensed import Condensing
from agents.daqp_ldp import GaussNewtonHessian, Reach
from agents.packed_rows import PackedDaqp, Packing
from agents.solver_call import SolverCall
from agents.sparse_pattern import SparsePattern

ARMIJO = 1e-4
"""Sufficient decrease of the line search (of the step's predicted decrease)."""
MIN_STEP = 1.0 / 64
"""The smallest step fraction the line search tries before it gives up (a failed solve)."""
RESOLUTION = 1e-10
"""A predicted decrease below this fraction of the cost is under the cost's rounding."""
KKT_TOL = 1e-8
"""Tolerance of the check of each QP's answer (stationarity, relative to its gradient)."""
MERIT_MIN = 1.0
"""The least weight of the rows' violation in the merit (cost units per unit of the rows)."""
ROW_TOL = 1e-6
"""A row violated by less than this (its units: m for a separating half-plane) counts as
met in the merit: DAQP's own primal tolerance, so a QP step cannot be asked to remove it.
Counted, it made the line search fail at the optimum (a violation of 1e-6 times a weight
of 200 taken for a decrease the step could not deliver), and Ipopt was called for nothing."""


class GaussNewtonQP:
    """Gauss-Newton SQP on a problem ``f = quadratic + sumsqr(residuals)`` whose only
    constraints are its ``n_dyn`` linear dynamics rows.

    ``least_squares``: ``{"quadratic": expr, "residuals": expr}`` of the problem's ``x`` and
    ``p`` (the residuals of its states alone), adding up to its ``f``; ``tol`` bounds the
    next step of the scaled inputs (a fraction of each input's bound), as the last one
    predicts it; at most ``max_iter`` QPs a solve.
    """

    def __init__(self, problem: dict, least_squares: dict, n_dyn: int, max_iter: int, tol: float) -> None:
        cond = self._cond = Condensing(problem, n_dyn)
        v, p, states = cond.inputs, cond.p, cond.states
        quadratic = cond.substitute(least_squares["quadratic"])
        residuals = least_squares["residuals"]
        if ca.depends_on(residuals, v):
            raise ValueError("the residuals must be of the states and parameters alone")
        self.hessian_quadratic = cond.hessian(least_squares["quadratic"])
        """The quadratic part's Hessian (constant, positive definite), (2N, 2N)."""
        zero = ca.DM.zeros(v.numel())
        linear = ca.substitute(ca.gradient(quadratic, v), v, zero)
        offset = ca.substitute(quadratic, v, zero)
        self._linear = SolverCall(ca.Function("gn_linear", [p], [linear, offset], ["p"], ["c", "offset"]))
        # only the states a residual reads (the planned positions) are formed each iteration
        _, cols = ca.jacobian(residuals, states).sparsity().get_triplet()
        used = np.unique(np.asarray(cols, dtype=int))
        read = ca.vertcat(*[states[int(i)] for i in used])
        jac = ca.jacobian(residuals, read)
        self._residuals = SolverCall(
            ca.Function("gn_residuals", [read, p], [residuals, jac], ["x", "p"], ["r", "j"])
        )
        rows, cols = jac.sparsity().get_triplet()
        self._jac = SparsePattern(rows, cols, (residuals.numel(), used.size))
        self._used = used
        self._positions_map = np.ascontiguousarray(cond.mv[used])  # d(states read) / dV, constant
        self._daqp = PackedDaqp(v.numel(), cond.n_rows)
        self._max_iter = int(max_iter)
        self._tol = float(tol)
        self._stats: dict = {}
        self.begin_flight()

    def begin_flight(self) -> None:
        """Forget how far the last flight's steps reached (agents/daqp_ldp.py ``Reach``) and
        what its QPs' active rows were: a new flight's first QP is solved as a solver just
        built solves it."""
        self._first_reach: Reach | None = None  # of the last solve's first QP
        self._daqp.forget()

    def __call__(self, **args: np.ndarray) -> dict[str, np.ndarray]:
        """Solve from the full problem's arguments; the full solution (states from the inputs)."""
        n = self._cond.n_dyn
        p = np.ravel(args["p"])
        lb, ub = np.ravel(args["lbx"])[n:], np.ravel(args["ubx"])[n:]
        v = np.clip(np.ravel(args["x0"])[n:], lb, ub)
        lam = np.ravel(args["lam_x0"])[n:].copy()
        offset_states = self._cond.affine_offset(p)
        rows = self._rows(args, p, lb, ub, offset_states)
        linear = self._linear(p=p)
        c, offset = linear["c"], float(linear["offset"][0])
        hq = self.hessian_quadratic
        fixed = offset_states[self._used]
        r, raw = self._evaluate(v, fixed, p)
        cost = _cost(hq, c, offset, v, r)
        at = rows.values(v) if rows is not None else None  # the rows' values at v
        status, iterations = "Maximum_Iterations_Exceeded", 0
        previous: float | None = None  # the size of the last step (fraction of the bounds)
        # a QP's step is expected within the last one's reach: its constraints beyond it
        # are checked, not solved (agents/daqp_ldp.py); the first from the last solve's first
        reach = self._first_reach
        while iterations < self._max_iter:
            iterations += 1
            jac = self._jacobian(raw)
            gradient = hq @ v + c + 2.0 * (jac.T @ r)
            solved = self._qp(GaussNewtonHessian(hq, jac), gradient, lb - v, ub - v, lam, rows, at, reach)
            if solved is None:
                status = "QP_Failed"
                break
            d, lam = solved
            qp_size = float(np.max(np.abs(d), initial=0.0))
            moved = rows.a @ d if rows is not None else None  # what the step does to the rows
            reach = Reach(qp_size, float(np.max(np.abs(moved), initial=0.0)) if rows is not None else 0.0)
            if iterations == 1:
                self._first_reach = reach
            if rows is not None:
                rows.weigh()
            # the merit's predicted decrease: the cost's, and the violation the step removes
            violated = rows.merit(at) if rows is not None else 0.0
            decrease = -float(gradient @ d) + violated
            # converged: the step is below tolerance, or its predicted decrease below what
            # the cost (a sum of terms that cancel) can resolve
            if qp_size <= self._tol or decrease <= RESOLUTION * abs(cost):
                v = np.clip(v + d, lb, ub)
                r, _ = self._evaluate(v, fixed, p)
                cost = _cost(hq, c, offset, v, r)
                status = "Solve_Succeeded"
                break
            found = self._line_search(v, d, decrease, cost + violated, (c, offset), fixed, p, rows, at, moved)
            if found is None:
                status = "Line_Search_Failed"
                break
            v, r, raw, cost, step = found
            if rows is not None:
                at = at + step * moved
            size = step * qp_size
            # the rate is linear: once the next step is predicted below tolerance, the
            # QP that would only confirm it is not solved
            if (
                step == 1.0
                and previous is not None
                and size * size / previous <= self._tol
                and size < previous
            ):
                status = "Solve_Succeeded"
                break
            previous = size
        self._stats = {
            "success": status == "Solve_Succeeded",
            "iter_count": iterations,
            "return_status": status,
            "feasible": rows is None or rows.violation(rows.values(v)) == 0.0,
        }
        v = np.clip(v, lb, ub)  # a QP's step may overshoot a bound by its tolerance
        if rows is None:
            return self._cond.solution(v, p, lam, np.array([cost]), offset_states)
        return self._cond.solution(
            v, p, lam, np.array([cost]), offset_states, lam_rows=rows.full_lam(), rows=rows.full_values(v)
        )

    def _rows(
        self, args: dict[str, np.ndarray], p: np.ndarray, lb: np.ndarray, ub: np.ndarray, offset: np.ndarray
    ) -> _Rows | None:
        """The rows after the dynamics under ``p`` that the box ``lb <= V <= ub`` does not
        imply (None when the problem has none; agents/packed_rows.py); ``offset``: the
        states at zero inputs."""
        cond = self._cond
        if not cond.n_rows:
            return None
        n = cond.n_dyn
        a, a0 = cond.rows(p, offset)
        lower, upper = np.ravel(args["lbg"])[n:], np.ravel(args["ubg"])[n:]
        packing = self._daqp.packing_for(a, a0, lower, upper, lb, ub)
        lam = packing.take(np.ravel(args["lam_g0"])[n:]).copy()
        return _Rows(a, a0, lower, upper, lam, packing)

    def stats(self) -> dict:
        return self._stats

    def _evaluate(self, v: np.ndarray, fixed: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The residuals (m,) at inputs ``v`` and their Jacobian's nonzeros (by
        :meth:`_jacobian`, formed only when a QP needs it); ``fixed``: the states read at
        zero inputs."""
        out = self._residuals(x=self._positions_map @ v + fixed, p=p)
        return out["r"], out["j"]

    def _jacobian(self, nonzeros: np.ndarray) -> np.ndarray:
        """The residuals' Jacobian in the inputs (m, 2N) from its nonzeros in the states read."""
        return self._jac.filled(nonzeros) @ self._positions_map

    def _qp(
        self,
        h: GaussNewtonHessian,
        g: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        lam: np.ndarray,
        rows: _Rows | None = None,
        at: np.ndarray | None = None,
        reach: Reach | None = None,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The QP's step and bound multipliers (CasADi's sign: negative at a lower bound) by
        DAQP, warm-started from the active set of ``lam`` (and of the ``rows``' multipliers,
        which it updates, the rows' values at the start ``at``), handed only the constraints
        within the step's expected ``reach`` when given; None when what it answers is not
        the QP's optimum (checked here, cheaper than its statistics, unless the answer's
        solve checked it: agents/daqp_ldp.py's hot start)."""
        if rows is None:
            sol = self._daqp(
                self._daqp.whole, reach, h=h, g=g, lbx=lower, ubx=upper, x0=np.zeros_like(g), lam_x0=lam
            )
            d, lam = sol["x"], sol["lam_x"]
            if not (sol["kkt_checked"] or box_qp_optimal(h.dense, g, d, lam)):
                return None
            return d, lam
        sol = self._daqp(
            rows.packing,
            reach,
            h=h,
            g=g,
            lbx=lower,
            ubx=upper,
            x0=np.zeros_like(g),
            lam_x0=lam,
            a=rows.a,
            lba=rows.lower - at,
            uba=rows.upper - at,
            lam_a0=rows.lam,
        )
        d, lam, lam_a = sol["x"], sol["lam_x"], sol["lam_a"]
        if not (sol["kkt_checked"] or box_qp_optimal(h.dense, g + rows.a.T @ lam_a, d, lam)):
            return None
        rows.lam = lam_a
        return d, lam

    def _line_search(
        self,
        v: np.ndarray,
        d: np.ndarray,
        decrease: float,
        merit: float,
        linear: tuple[np.ndarray, float],
        fixed: np.ndarray,
        p: np.ndarray,
        rows: _Rows | None = None,
        at: np.ndarray | None = None,
        moved: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float] | None:
        """The first of 1, 1/2, 1/4 ... along ``d`` that decreases the cost (with ``rows``,
        the merit) from ``merit`` at ``v`` enough (the QP's bounds keep every step inside
        the box): the new inputs, their residuals, Jacobian nonzeros and cost, and the step;
        None when none does.  ``at``: the rows' values at ``v``, ``moved``: what ``d`` adds
        to them."""
        c, offset = linear
        step = 1.0
        while step >= MIN_STEP:
            trial = v + step * d
            r, raw = self._evaluate(trial, fixed, p)
            trial_cost = _cost(self.hessian_quadratic, c, offset, trial, r)
            trial_merit = trial_cost + (rows.merit(at + step * moved) if rows is not None else 0.0)
            if trial_merit <= merit - ARMIJO * step * decrease:
                return trial, r, raw, trial_cost, step
            step *= 0.5
        return None


class _Rows:
    """The general rows of one solve that the box does not imply, ``lower <= A V + a0 <=
    upper`` (``packing`` tells which of the problem's they are, whose full ``A`` and ``a0``
    are ``full``), their multipliers and the weight of their violation in the line
    search's merit."""

    def __init__(
        self,
        a: np.ndarray,
        a0: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        lam: np.ndarray,
        packing: Packing,
    ) -> None:
        self.full = (a, a0)
        self.packing = packing
        if not packing.whole:
            take = packing.take
            a, a0, lower, upper = take(a), take(a0), take(lower), take(upper)
        self.a, self.a0, self.lower, self.upper, self.lam = a, a0, lower, upper, lam
        self.weight = MERIT_MIN

    def full_lam(self) -> np.ndarray:
        """The multipliers of every row of the problem (0 for those the box implies)."""
        return self.packing.unpack(self.lam)

    def full_values(self, v: np.ndarray) -> np.ndarray:
        """``A V + a0`` of every row of the problem at inputs ``v``."""
        a, a0 = self.full
        return a @ v + a0

    def weigh(self) -> None:
        """Keep the violation's weight above the rows' multipliers (the L1 merit is exact so)."""
        self.weight = max(self.weight, 2.0 * float(np.max(np.abs(self.lam), initial=0.0)))

    def values(self, v: np.ndarray) -> np.ndarray:
        """``A V + a0`` of the rows at inputs ``v``."""
        return self.a @ v + self.a0

    def merit(self, values: np.ndarray) -> float:
        """The weighted violation of the rows at their ``values``, beyond ROW_TOL."""
        return self.weight * self.violation(values)

    def violation(self, values: np.ndarray) -> float:
        """The rows' total violation at their ``values`` beyond ROW_TOL (their units)."""
        over = np.maximum(self.lower - values - ROW_TOL, 0.0) + np.maximum(values - self.upper - ROW_TOL, 0.0)
        return float(np.sum(over))


def box_qp_optimal(h: np.ndarray, g: np.ndarray, d: np.ndarray, lam: np.ndarray) -> bool:
    """Whether ``d`` with bound multipliers ``lam`` is stationary for the box QP, to a
    tolerance relative to its gradient (what a failed active-set solve is not)."""
    worst = float(np.max(np.abs(h @ d + g + lam)))
    return worst <= KKT_TOL * (1.0 + float(np.max(np.abs(g))))  # False for NaN too


def _cost(hq: np.ndarray, c: np.ndarray, offset: float, v: np.ndarray, r: np.ndarray) -> float:
    """The true cost at inputs ``v`` with residuals ``r``."""
    return float(0.5 * v @ hq @ v + c @ v + offset + r @ r)
