"""The fast solve methods of an agent's OCP, and the protocol a method plug-in keeps.

Each is registered by name (common/plugins.py; this product's own entries are in its
pyproject.toml): piqp, daqp and rti for the leader, sqp, gn and rti for a follower.  The
OCP (agents/ocp.py) hands a method its problem and takes over with Ipopt when it fails.
"""

from __future__ import annotations

from typing import Protocol

import casadi as ca
import numpy as np

from agents.condensed import CondensedQP
from agents.gauss_newton import GaussNewtonQP
from agents.rti import RealTimeIteration
from agents.solver_call import SolverCall
from common.plugins import FOLLOWER_METHODS, LEADER_METHODS
from common.scenario import SolverSpec

SQP_MAX_ITER = 20
"""Iterations the follower's SQP (or Gauss-Newton) may take before Ipopt takes over."""
GN_TOL = 1e-4
"""Gauss-Newton stops once its last step moves no input by more than this fraction of its bound."""


class Solve(Protocol):
    """A solver called like CasADi's nlpsol: ``solve(x0=, p=, lbx=, ubx=, lbg=, ubg=)`` ->
    {"x", "f", "g", "lam_x", "lam_g", ...} flat arrays; ``stats()`` the last call's, with
    ``success`` and ``return_status``.  One with a true ``warm_only`` attribute (the
    real-time iteration) is never handed a solve without a shifted plan: Ipopt takes those.
    One with a ``begin_flight()`` method keeps something of its solves that steers the next
    (gn: how far a step is expected to reach): each new flight of its OCP calls it."""

    def __call__(self, **inputs: np.ndarray) -> dict[str, np.ndarray]: ...

    def stats(self) -> dict: ...


class SolveMethod(Protocol):
    """A solve-method plug-in (groups ``quad_formation.leader_methods`` and
    ``quad_formation.follower_methods``, common/plugins.py): the solver of ``problem``
    (CasADi x/p/f/g, its ``n_dyn`` state variables first), ``least_squares`` its cost split
    into residuals (None where the OCP has no such split).  When it fails, Ipopt takes over."""

    def __call__(
        self, problem: dict, solver: SolverSpec, n_dyn: int, least_squares: dict | None
    ) -> Solve: ...


_PIQP = {"piqp": {"eps_abs": 1e-9, "eps_rel": 1e-9}, "error_on_fail": False, "print_time": False}
"""PIQP's 1e-9 puts the first input within 1e-6 of the bounds of Ipopt at 1e-12 (bench/ocp.py --record)."""


def piqp_method(problem: dict, solver: SolverSpec, n_dyn: int, least_squares: dict | None) -> Solve:
    """The leader's QP by PIQP (CasADi's qpsol)."""
    return SolverCall(ca.qpsol("ocp_qp", "piqp", problem, _PIQP))


def daqp_method(problem: dict, solver: SolverSpec, n_dyn: int, least_squares: dict | None) -> Solve:
    """The leader's QP condensed to its inputs, by DAQP (agents/condensed.py)."""
    return CondensedQP(problem, n_dyn)


def gn_method(problem: dict, solver: SolverSpec, n_dyn: int, least_squares: dict | None) -> Solve:
    """Gauss-Newton on the condensed problem, from the split cost (agents/gauss_newton.py)."""
    if least_squares is None:
        raise ValueError("the gn method needs the cost split into least squares")
    return GaussNewtonQP(problem, least_squares, n_dyn, min(int(solver.max_iter), SQP_MAX_ITER), GN_TOL)


def rti_method(problem: dict, solver: SolverSpec, n_dyn: int, least_squares: dict | None) -> Solve:
    """The real-time iteration: one Gauss-Newton QP on the problem linearised along the
    shifted plan, for either model (agents/rti.py)."""
    if least_squares is None:
        raise ValueError("the rti method needs the cost split into least squares")
    return RealTimeIteration(problem, least_squares, n_dyn)


def sqp_method(problem: dict, solver: SolverSpec, n_dyn: int, least_squares: dict | None) -> Solve:
    """CasADi's sqpmethod, its QPs by PIQP."""
    opts = {
        "qpsol": "piqp",
        "qpsol_options": _PIQP,
        # a few QPs a step (2 on the paper's problems); a failing SQP gives up early
        "max_iter": min(int(solver.max_iter), SQP_MAX_ITER),
        "tol_pr": float(solver.tol),
        "tol_du": float(solver.tol),
        # the distance terms make the exact Hessian indefinite; PIQP needs a convex QP.
        # Clipping its negative eigenvalues works where a uniform regularisation did not
        # (a wedge follower with 4 neighbours: 1 of 11 problems solved in 200 iterations)
        "convexify_strategy": "eigen-clip",
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "print_time": False,
        "error_on_fail": False,
    }
    return SolverCall(ca.nlpsol("ocp_sqp", "sqpmethod", problem, opts))


def fast_solver(
    method: str, problem: dict, solver: SolverSpec, n_dyn: int, least_squares: dict | None, *, leader: bool
) -> Solve:
    """The solver of ``problem`` by ``method``, a fast method registered for the role
    (common/plugins.py: piqp and daqp lead, sqp and gn follow; a plug-in's, by its name)."""
    registry = LEADER_METHODS if leader else FOLLOWER_METHODS
    make: SolveMethod | None = registry.load(method)
    if make is None:
        raise ValueError(f"{method} is not a fast method: the OCP builds it itself")
    return make(problem, solver, n_dyn, least_squares)
