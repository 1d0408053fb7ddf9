"""The agents' OCPs condensed to their inputs alone, for dense QP solvers.

The dynamics are linear equalities, ``Ax X + Av V + b(p) = 0`` with ``Ax`` invertible (the
identity on the initial state, then one step after another), so the states are an affine
function of the scaled inputs V and the parameters: ``X = Mv V + Mp p + m0``
(:class:`Condensing`).  Put into the cost, that leaves a problem in the 2N inputs (and
any slacks) with box bounds, whose Hessian is far better conditioned than the sparse problem's
(bench/ocp.py --record prints both condition numbers).

:class:`CondensedQP` solves the leader's QP so with DAQP, a dual active-set solver, in
about a tenth of Ipopt's time.  It is called like the sparse problem's Ipopt (``x0, p,
lbx, ubx, ...`` of the full decision vector) and answers with the full solution, so the
OCP and its warm start do not know the difference.  agents/gauss_newton.py does the same
for the followers' nonconvex problems.

Constraint rows after the dynamics must be linear in the decision variables (their
coefficients may depend on the parameters: the separating half-planes of
agents/separation.py, the soft roll bound): condensed, they are ``lba <= A(p) V <= uba``,
general rows of the same QP.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.packed_rows import PackedDaqp
from agents.solver_call import SolverCall
from agents.sparse_pattern import SparsePattern


class Condensing:
    """The states of a problem whose first ``n_dyn`` constraints are its linear dynamics
    rows (``n_dyn`` state variables first in its decision vector) as an affine function of
    the rest (the scaled inputs, any slacks) and the parameters; the rows after them
    (linear in the decision variables) as ``A(p) V + a0(p)`` (:meth:`rows`)."""

    def __init__(self, problem: dict, n_dyn: int, sparse_rows_above: int | None = None) -> None:
        x, p, g_all = problem["x"], problem["p"], problem["g"]
        g, extra = g_all[:n_dyn], g_all[n_dyn:]
        if ca.depends_on(ca.jacobian(extra, x), x):
            raise ValueError("a condensed problem takes constraints linear in its decision variables only")
        self.states, self.inputs, self.p = x[:n_dyn], x[n_dyn:], p
        ax = constant(ca.jacobian(g, self.states), x, p)
        av = constant(ca.jacobian(g, self.inputs), x, p)
        bp = constant(ca.jacobian(g, p), x, p)
        b0 = constant(g, x, p).ravel()
        inv = np.linalg.inv(ax)
        self.mv = -inv @ av
        """d(states) / d(inputs), constant, (n_dyn, 2N)."""
        mp = -inv @ bp
        # the states depend on a few of the parameters (the agent's OCP: the initial state
        # and the disturbance, not the reference or the neighbours' plans): only their
        # columns are read in the loop, a third of the matrix
        self._p_read = np.flatnonzero(np.any(mp != 0.0, axis=0))
        self._mp, self._m0 = np.ascontiguousarray(mp[:, self._p_read]), -inv @ b0
        self._affine = ca.DM(self.mv) @ self.inputs + ca.DM(mp) @ p + ca.DM(self._m0)
        self.n_dyn = n_dyn
        self.n_g = g_all.numel()
        self.n_rows = extra.numel()
        """Constraint rows after the dynamics."""
        above = SPARSE_ROWS_ABOVE if sparse_rows_above is None else sparse_rows_above
        self._row_map = _row_map(self, extra, x, p, above) if self.n_rows else None

    def substitute(self, expr: ca.SX) -> ca.SX:
        """``expr`` of the full decision vector as an expression of the inputs and parameters."""
        return ca.substitute(expr, self.states, self._affine)

    def rows(self, p: np.ndarray, offset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The rows after the dynamics as ``(A, a0)`` with ``g = A V + a0`` under parameters
        ``p``: (n_rows, n_inputs) and (n_rows,); ``offset``: :meth:`affine_offset` of ``p``,
        when already at hand."""
        if self._row_map is None:
            return np.zeros((0, self.inputs.numel())), np.zeros(0)
        return self._row_map(p, self.affine_offset(p) if offset is None else offset)

    def affine_offset(self, p: np.ndarray) -> np.ndarray:
        """The states at zero inputs under parameters ``p``, (n_dyn,)."""
        return self._mp @ p[self._p_read] + self._m0

    def solution(
        self,
        inputs: np.ndarray,
        p: np.ndarray,
        lam_inputs: np.ndarray,
        f: np.ndarray,
        offset: np.ndarray | None = None,
        lam_rows: np.ndarray | None = None,
        rows: np.ndarray | None = None,
    ) -> dict:
        """The full problem's solution (as nlpsol answers) from the condensed one's
        (``offset``: :meth:`affine_offset` of ``p``, when already at hand; ``rows`` the
        values and ``lam_rows`` the multipliers of the rows after the dynamics)."""
        n = self.n_dyn
        states = self.mv @ inputs + (self.affine_offset(p) if offset is None else offset)
        g, lam_g = np.zeros(self.n_g), np.zeros(self.n_g)
        if self.n_rows:
            g[n:] = rows if rows is not None else 0.0
            lam_g[n:] = lam_rows if lam_rows is not None else 0.0
        return {
            "x": np.concatenate([states, inputs]),
            "f": np.atleast_1d(f),
            "g": g,
            "lam_x": np.concatenate([np.zeros(n), lam_inputs]),
            "lam_g": lam_g,
        }


SPARSE_ROWS_ABOVE = 20_000
"""The rows are condensed by their pattern (:class:`_RowMap`) when the dense expressions'
work, the nonzeros of their Jacobian in the states times the inputs, is above this; below
it CasADi's dense expressions (:class:`_DenseRows`) cost no more, and less when the
caches are cold (an agent among many processes on the cores).  ``python -m bench.rows``:
the plane's leader (work 8448) 0.92 of the dense solve time warm, 1.10 cold, its f1 0.97
and 1.00; the helix's (38016) leader 0.82 and 1.01, f1 0.95 and 0.97."""


def _row_map(cond: Condensing, extra: ca.SX, x: ca.SX, p: ca.SX, above: int) -> _RowMap | _DenseRows:
    """How ``cond`` condenses its rows after the dynamics: by their pattern when the dense
    work is ``above`` (SPARSE_ROWS_ABOVE)."""
    on_states = ca.jacobian(extra, cond.states).nnz()
    if on_states * cond.inputs.numel() > above:
        return _RowMap(extra, x, p, cond.n_dyn, cond.mv)
    return _DenseRows(cond.substitute(extra), cond.inputs, p)


class _DenseRows:
    """The rows after the dynamics as CasADi's dense expressions of the parameters, the
    states put in (``condensed``, of the inputs ``v`` and ``p``)."""

    def __init__(self, condensed: ca.SX, v: ca.SX, p: ca.SX) -> None:
        zero = ca.DM.zeros(v.numel())
        self._n_rows = condensed.numel()
        self._rows = SolverCall(
            ca.Function(
                "condensed_rows",
                [p],
                [ca.densify(ca.jacobian(condensed, v)), ca.substitute(condensed, v, zero)],
                ["p"],
                ["a", "a0"],
            )
        )

    def __call__(self, p: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A, a0)`` under parameters ``p`` (``offset`` is in the expressions already)."""
        out = self._rows(p=p)
        # CasADi's nonzeros of a dense matrix are column-major
        return np.reshape(out["a"], (self._n_rows, -1), order="F"), np.ravel(out["a0"])


class _RowMap:
    """The rows after the dynamics, ``g(X, V, p) = Gx(p) X + Gv(p) V + g0(p)`` (linear in the
    decision variables), with the states condensed: ``A = Gx Mv + Gv`` and ``a0 = Gx X0 + g0``
    (``X0`` the states at zero inputs).  CasADi evaluates the nonzeros of ``Gx`` and ``Gv``
    and ``g0`` of ``p``; ``Gx``, sparse, is multiplied into the rows of ``Mv`` it reads
    (agents/sparse_pattern.py).  CasADi forming the dense ``A`` from the condensed
    expressions took a sixth of a follower's Gauss-Newton solve in space."""

    def __init__(self, extra: ca.SX, x: ca.SX, p: ca.SX, n_dyn: int, mv: np.ndarray) -> None:
        jac = ca.jacobian(extra, x)
        g0 = ca.substitute(extra, x, ca.DM.zeros(x.numel()))
        # a sparse output's buffer holds its nonzeros, in the order of its triplets
        self._coeffs = SolverCall(ca.Function("row_coefficients", [p], [jac, g0], ["p"], ["nz", "g0"]))
        row, col = (np.asarray(i, dtype=int) for i in jac.sparsity().get_triplet())
        on_state = col < n_dyn
        self._v_nz, self._v_row, self._v_col = (
            np.flatnonzero(~on_state),
            row[~on_state],
            col[~on_state] - n_dyn,
        )
        self._x_nz = np.flatnonzero(on_state)
        used, read = np.unique(col[on_state], return_inverse=True)
        self._gx = SparsePattern(row[on_state], read, (extra.numel(), used.size))
        self._used = used
        self._mv_used = np.ascontiguousarray(mv[used])

    def __call__(self, p: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A, a0)`` under parameters ``p`` (``offset``: the states at zero inputs)."""
        out = self._coeffs(p=p)
        nz = out["nz"]
        gx = self._gx.filled(nz[self._x_nz])
        a = gx @ self._mv_used
        a[self._v_row, self._v_col] += nz[self._v_nz]
        return a, gx @ offset[self._used] + out["g0"]


class CondensedQP:
    """A QP in the inputs of a problem whose first ``n_dyn`` constraints are its linear
    dynamics rows (``n_dyn`` state variables first in its decision vector): box bounds, and
    the rows after the dynamics as general rows."""

    def __init__(self, problem: dict, n_dyn: int, sparse_rows_above: int | None = None) -> None:
        self._cond = Condensing(problem, n_dyn, sparse_rows_above)
        inputs, p = self._cond.inputs, self._cond.p
        f = self._cond.substitute(problem["f"])
        self.hessian = constant(ca.hessian(f, inputs)[0], problem["x"], p)
        """The condensed QP's Hessian (constant), (2N, 2N)."""
        # the linear term and the cost at zero inputs, of the parameters: the QP solver is
        # handed numbers, and its constant Hessian only once (qpsol would evaluate both
        # from the expression every call: a fifth of the solve)
        zero = ca.DM.zeros(inputs.numel())
        linear = ca.substitute(ca.gradient(f, inputs), inputs, zero)
        offset = ca.substitute(f, inputs, zero)
        self._linear = SolverCall(ca.Function("qp_linear", [p], [linear, offset], ["p"], ["g", "f0"]))
        n = inputs.numel()
        # many rows: only those the box does not imply (agents/packed_rows.py)
        self._daqp = PackedDaqp("ocp_condensed", n, self._cond.n_rows)
        self._daqp.bind_hessian(self.hessian)

    def __call__(self, **args: np.ndarray) -> dict[str, np.ndarray]:
        """Solve from the full problem's arguments; the full solution (states from the inputs)."""
        cond = self._cond
        n = cond.n_dyn
        p = np.ravel(args["p"])
        linear = self._linear(p=p)
        qp = {
            "g": linear["g"],
            "x0": np.ravel(args["x0"])[n:],
            "lbx": np.ravel(args["lbx"])[n:],
            "ubx": np.ravel(args["ubx"])[n:],
            "lam_x0": np.ravel(args["lam_x0"])[n:],  # the active set of the shifted plan
        }
        if not cond.n_rows:
            sol = self._daqp(self._daqp.whole, **qp)
            return cond.solution(sol["x"], p, sol["lam_x"], sol["cost"] + linear["f0"])
        offset = cond.affine_offset(p)
        a, a0 = cond.rows(p, offset)
        lower, upper = np.ravel(args["lbg"])[n:] - a0, np.ravel(args["ubg"])[n:] - a0
        lam_a0 = np.ravel(args["lam_g0"])[n:]
        zero = np.zeros_like(lower)  # the rows as A V with their offset in the bounds
        pk = self._daqp.packing_for(a, zero, lower, upper, qp["lbx"], qp["ubx"])
        sol = self._daqp(
            pk, **qp, a=pk.take(a), lba=pk.take(lower), uba=pk.take(upper), lam_a0=pk.take(lam_a0)
        )
        lam_rows = pk.unpack(sol["lam_a"])
        v = np.ravel(sol["x"])
        return cond.solution(
            v, p, sol["lam_x"], sol["cost"] + linear["f0"], offset, lam_rows=lam_rows, rows=a @ v + a0
        )

    def stats(self) -> dict:
        return self._daqp.stats()


def constant(expr: ca.SX, *symbols: ca.SX) -> np.ndarray:
    """An expression that does not depend on ``symbols``, as numbers (evaluated at zero)."""
    fn = ca.Function("constant", list(symbols), [expr])
    return np.array(ca.DM(fn(*[ca.DM.zeros(s.numel()) for s in symbols])))
