"""Ipopt options for the agents' OCPs, built in one place so none vanish silently."""

from __future__ import annotations

from typing import Any


def ipopt_options(
    *,
    max_iter: int,
    tol: float,
    max_wall_time_s: float,
    linear_solver: str,
    quadratic: bool,
    warm_start: bool,
    linear_constraints: bool = True,
) -> dict[str, Any]:
    """The ``nlpsol`` options dict for Ipopt.

    Parameters
    ----------
    quadratic : bool
        The problem is a QP (the leader's): its Hessian is constant, so Ipopt evaluates it
        once.
    linear_constraints : bool
        Every constraint row is linear (the dynamics on the linear planning model): Ipopt
        evaluates their Jacobian once.  False for the nonlinear planning model.
    warm_start : bool
        Start from the given primal and dual point instead of Ipopt's own initialisation.
    """
    ipopt: dict[str, Any] = {
        "print_level": 0,
        "sb": "yes",
        "max_iter": int(max_iter),
        "tol": float(tol),
        "acceptable_tol": float(tol) * 100,
        "max_wall_time": float(max_wall_time_s),
        "linear_solver": linear_solver,
        "jac_c_constant": "yes" if linear_constraints else "no",
        "jac_d_constant": "yes" if linear_constraints else "no",
        "hessian_constant": "yes" if quadratic else "no",
        "mu_strategy": "adaptive",
        # MUMPS's own row/column scaling (defaults 7 and 77) costs ~15-20 % of a warm solve
        # of these small, well-scaled KKT systems (inputs are already scaled by their bounds)
        # and changes no solution: closed-loop states agree to 5e-14 m with and without it
        # (tests/unit/test_ocp.py; figures in docs/results.md).
        "mumps_permuting_scaling": 0,
        "mumps_scaling": 0,
    }
    if warm_start:
        ipopt.update(
            {
                "warm_start_init_point": "yes",
                "warm_start_bound_push": 1e-9,
                "warm_start_bound_frac": 1e-9,
                "warm_start_slack_bound_frac": 1e-9,
                "warm_start_slack_bound_push": 1e-9,
                "warm_start_mult_bound_push": 1e-9,
                "mu_init": 1e-6,
            }
        )
    return {"ipopt": ipopt, "print_time": False, "error_on_fail": False}
