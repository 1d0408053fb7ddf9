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
from scipy import sparse

from agents.packed_rows import PackedDaqp
from agents.solver_call import SolverCall
from agents.sparse_pattern import SparsePattern


class Condensing:
    """The states of a problem whose first ``n_dyn`` constraints are its linear dynamics
    rows (``n_dyn`` state variables first in its decision vector) as an affine function of
    the rest (the scaled inputs, any slacks) and the parameters; the rows after them
    (linear in the decision variables) as ``A(p) V + a0(p)`` (:meth:`rows`)."""

    def __init__(self, problem: dict, n_dyn: int) -> None:
        x, p, g_all = problem["x"], problem["p"], problem["g"]
        g, extra = g_all[:n_dyn], g_all[n_dyn:]
        if ca.depends_on(ca.jacobian(extra, x), x):
            raise ValueError("a condensed problem takes constraints linear in its decision variables only")
        self.states, self.inputs, self.p = x[:n_dyn], x[n_dyn:], p
        self._x = x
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
        # block lower triangular and a tenth nonzero (the disturbance of a step moves the
        # states after it only): sparse, its product reads 150 kB, not 1.1 MB (in space)
        self._mp, self._m0 = sparse.csr_matrix(mp[:, self._p_read]), -inv @ b0
        self._affine = ca.DM(self.mv) @ self.inputs + ca.DM(mp) @ p + ca.DM(self._m0)
        self.n_dyn = n_dyn
        self.n_g = g_all.numel()
        self.n_rows = extra.numel()
        """Constraint rows after the dynamics."""
        self._rows = _RowsOfStates(extra, x, p, n_dyn, self.mv)

    def substitute(self, expr: ca.SX) -> ca.SX:
        """``expr`` of the full decision vector as an expression of the inputs and parameters."""
        return ca.substitute(expr, self.states, self._affine)

    def hessian(self, expr: ca.SX) -> np.ndarray:
        """The Hessian in the inputs of ``expr``, a quadratic of the full decision vector
        whose Hessian is constant: ``T' H T`` with ``H`` its Hessian in the full vector and
        ``T = [Mv; I]`` the full vector's derivative in the inputs, (n_inputs, n_inputs).
        CasADi differentiating the condensed expression instead took 40 % of a follower's
        construction in space."""
        full = constant(ca.hessian(expr, self._x)[0], self._x, self.p)
        t = np.vstack([self.mv, np.eye(self.inputs.numel())])
        h = t.T @ full @ t
        return 0.5 * (h + h.T)

    def rows(self, p: np.ndarray, offset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The rows after the dynamics as ``(A, a0)`` with ``g = A V + a0`` under parameters
        ``p``: (n_rows, n_inputs) and (n_rows,) (``offset``: :meth:`affine_offset` of ``p``,
        when already at hand)."""
        return self._rows(p, self.affine_offset(p) if offset is None else offset)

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


class _RowsOfStates:
    """Rows ``E_x(p) X + E_v(p) V + e0(p)`` linear in the decision vector, condensed:
    ``A = E_x Mv + E_v`` and ``a0 = E_x X0 + e0`` (``X0`` the states at zero inputs).

    ``E`` is a few nonzeros a row (a half-plane reads one planned position and a slack), so
    CasADi evaluates those and the product with the constant ``Mv`` is a sparse one: CasADi
    forming the dense ``A`` from the condensed expressions took 3.6x as long (a follower in
    space, 108 rows of 132 inputs)."""

    def __init__(self, extra: ca.SX, x: ca.SX, p: ca.SX, n_dyn: int, mv: np.ndarray) -> None:
        jac = ca.jacobian(extra, x)
        e0 = ca.substitute(extra, x, ca.DM.zeros(x.numel()))
        self._call = SolverCall(ca.Function("condensed_rows", [p], [jac, e0], ["p"], ["e", "e0"]))
        rows, cols = (np.asarray(i, dtype=int) for i in jac.sparsity().get_triplet())
        on_states = cols < n_dyn
        self._states_nz, self._inputs_nz = np.flatnonzero(on_states), np.flatnonzero(~on_states)
        self._input_rows, self._input_cols = rows[~on_states], cols[~on_states] - n_dyn
        self._e_x = SparsePattern(rows[on_states], cols[on_states], (extra.numel(), n_dyn))
        self._mv = np.ascontiguousarray(mv)

    def __call__(self, p: np.ndarray, states_at_zero: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A, a0)`` under parameters ``p``, the states at zero inputs ``states_at_zero``."""
        out = self._call(p=p)
        e = np.ravel(out["e"])
        e_x = self._e_x.filled(e[self._states_nz])
        a = e_x @ self._mv
        a[self._input_rows, self._input_cols] += e[self._inputs_nz]
        return a, e_x @ states_at_zero + np.ravel(out["e0"])


class CondensedQP:
    """A QP in the inputs of a problem whose first ``n_dyn`` constraints are its linear
    dynamics rows (``n_dyn`` state variables first in its decision vector): box bounds, and
    the rows after the dynamics as general rows."""

    def __init__(self, problem: dict, n_dyn: int) -> None:
        self._cond = Condensing(problem, n_dyn)
        inputs, p = self._cond.inputs, self._cond.p
        f = self._cond.substitute(problem["f"])
        self.hessian = self._cond.hessian(problem["f"])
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
        self._daqp = PackedDaqp(n, self._cond.n_rows)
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
        offset = cond.affine_offset(p)  # the rows' and the solution's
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
