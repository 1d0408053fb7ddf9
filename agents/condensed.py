"""The leader's OCP condensed to a box-constrained QP in its inputs alone, for a dense QP solver.

The dynamics are linear equalities, ``Ax X + Av V + b(p) = 0`` with ``Ax`` invertible (the
identity on the initial state, then one step after another), so the states are an affine
function of the scaled inputs V and the parameters: ``X = Mv V + Mp p + m0``.  Put into the
cost, that leaves a QP in the 2N inputs with box bounds only, whose Hessian is constant
and far better conditioned than the sparse problem's (bench/ocp.py --record prints both
condition numbers).  DAQP, a dual active-set solver, solves it warm in about a tenth
of Ipopt's time.

:class:`CondensedQP` is called like the sparse problem's Ipopt (``x0, p, lbx, ubx, ...`` of
the full decision vector) and answers with the full solution, so the OCP and its warm
start do not know the difference.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.solver_call import SolverCall


class CondensedQP:
    """A box QP in the inputs of a problem whose only constraints are its ``n_dyn`` linear
    dynamics rows; ``n_dyn`` state variables come first in its decision vector."""

    def __init__(self, problem: dict, n_dyn: int, plugin: str = "daqp") -> None:
        x, p, f, g = problem["x"], problem["p"], problem["f"], problem["g"]
        if g.numel() != n_dyn:
            raise ValueError("a condensed QP takes dynamics only (no soft roll bound): use piqp")
        states, inputs = x[:n_dyn], x[n_dyn:]
        ax = _constant(ca.jacobian(g, states), x, p)
        av = _constant(ca.jacobian(g, inputs), x, p)
        bp = _constant(ca.jacobian(g, p), x, p)
        b0 = _constant(g, x, p).ravel()
        inv = np.linalg.inv(ax)
        self._mv, self._mp, self._m0 = -inv @ av, -inv @ bp, -inv @ b0
        affine = ca.DM(self._mv) @ inputs + ca.DM(self._mp) @ p + ca.DM(self._m0)
        condensed = {"x": inputs, "p": p, "f": ca.substitute(f, states, affine)}
        self.hessian = _constant(ca.hessian(condensed["f"], inputs)[0], x, p)
        """The condensed QP's Hessian (constant), (2N, 2N)."""
        self._call = SolverCall(ca.qpsol("ocp_condensed", plugin, condensed, {"error_on_fail": False}))
        self._n_dyn = n_dyn
        self._n_g = g.numel()

    def __call__(self, **args: np.ndarray) -> dict[str, np.ndarray]:
        """Solve from the full problem's arguments; the full solution (states from the inputs)."""
        n = self._n_dyn
        p = np.ravel(args["p"])
        sol = self._call(
            x0=np.ravel(args["x0"])[n:],
            p=p,
            lbx=np.ravel(args["lbx"])[n:],
            ubx=np.ravel(args["ubx"])[n:],
            lam_x0=np.ravel(args["lam_x0"])[n:],  # the active set of the shifted plan
        )
        inputs = sol["x"]
        states = self._mv @ inputs + self._mp @ p + self._m0
        lam_x = np.concatenate([np.zeros(n), sol["lam_x"]])
        return {
            "x": np.concatenate([states, inputs]),
            "f": sol["f"],
            "g": np.zeros(self._n_g),
            "lam_x": lam_x,
            "lam_g": np.zeros(self._n_g),
        }

    def stats(self) -> dict:
        return self._call.stats()


def _constant(expr: ca.SX, *symbols: ca.SX) -> np.ndarray:
    """An expression that does not depend on ``symbols``, as numbers (evaluated at zero)."""
    fn = ca.Function("constant", list(symbols), [expr])
    return np.array(ca.DM(fn(*[ca.DM.zeros(s.numel()) for s in symbols])))
