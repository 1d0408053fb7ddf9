"""The terms of an agent's cost J_i (paper, eq. J_i), built once here for every solver that
needs them: each agent's own OCP (agents/ocp.py) and the centralised baseline
(agents/centralised.py), so the baseline can never silently stop being the same problem.

Every function takes CasADi expressions and returns a scalar expression.  Running terms
are integrated with dt (the paper's integral) over the rows given; positions are
in m (dim, K), inputs (nu, K) in (N, N m).  The choices behind each term are in docs/architecture.md.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.problem import CostTerm, TermValue, Trajectory
from common.scenario import CostTermSpec

DIST_EPS_M2 = 1e-12
"""Keeps the distance's gradient finite when two planned positions coincide (m^2)."""


def control(u: ca.SX, hover: np.ndarray, r_diag: tuple[float, ...], dt_s: float) -> ca.SX:
    """dt sum_k (u_k - u_h)' R (u_k - u_h), about the hover input u_h = (m g, 0)."""
    du = u - ca.DM(hover)
    return dt_s * ca.sum2(ca.sum1(du * (ca.DM(np.diag(r_diag)) @ du)))


def tracking(pos: ca.SX, ref_pos: ca.SX, q_diag: tuple[float, ...], dt_s: float) -> ca.SX:
    """The leader's dt sum_k (Gamma_k - Gamma_r,k)' Q (Gamma_k - Gamma_r,k)."""
    err = pos - ref_pos
    return dt_s * ca.sum2(ca.sum1(err * (ca.DM(np.diag(q_diag)) @ err)))


def slot(pos: ca.SX, slot_pos: ca.SX, weight: float, dt_s: float) -> ca.SX:
    """A follower's dt s sum_k ||Gamma_k - slot_k||^2 (s = 0 leaves the slot to P)."""
    return dt_s * weight * ca.sumsqr(pos - slot_pos)


def distance(pos: ca.SX, other: ca.SX, d_m: float | ca.SX, weight: float | ca.SX, dt_s: float) -> ca.SX:
    """A follower's dt w sum_k (d - ||Gamma_k - Gamma_j,k||)^2 to one neighbour j (w = beta,
    times 0 for a neighbour whose plan is unknown)."""
    return dt_s * weight * ca.sumsqr(_distance_error(pos, other, d_m))


def distance_residuals(
    pos: ca.SX, other: ca.SX, d_m: float | ca.SX, weight: float | ca.SX, dt_s: float
) -> ca.SX:
    """The residuals (K,) whose sum of squares is :func:`distance` (``weight`` >= 0): what a
    Gauss-Newton method linearises (agents/gauss_newton.py)."""
    return ca.sqrt(dt_s * weight) * _distance_error(pos, other, d_m).T


def _distance_error(pos: ca.SX, other: ca.SX, d_m: float | ca.SX) -> ca.SX:
    """d - ||Gamma_k - Gamma_j,k|| per step, (1, K) in m."""
    rel = pos - other
    return d_m - ca.sqrt(ca.sum1(rel * rel) + DIST_EPS_M2)


def attitude(roll: ca.SX, attitude_diag: tuple[float, ...], dt_s: float) -> ca.SX:
    """dt sum_k (w_phi phi_k^2 + w_dphi phi'_k^2) on ``roll`` (2, K) = (phi, phi') rows (in
    space the angles' and body rates' six, each about zero or about the reference's,
    ``cost.attitude_about``): not in Table II; it damps the lateral loop
    (docs/architecture.md).  Zero weights add nothing."""
    if not any(attitude_diag):
        return ca.SX(0)
    return dt_s * ca.sum2(ca.sum1(roll * (ca.DM(np.diag(attitude_diag)) @ roll)))


def slack(s: ca.SX, weight: float, dt_s: float) -> ca.SX:
    """dt w sum_k (s_k + s_k^2): the exact (linear) and smooth (quadratic) penalty on the
    slack of a softened bound, s >= 0 in the bound's unit (rad)."""
    return dt_s * weight * (ca.sum1(s) + ca.sumsqr(s))


def terminal(x_n: ca.SX, target: ca.SX, p: np.ndarray) -> ca.SX:
    """(x_N - x_target)' P (x_N - x_target), ``p`` (nx, nx) symmetric (agents/terminal.py)."""
    e = x_n - target
    return ca.dot(e, ca.DM(p) @ e)


def velocity_term(spec: CostTermSpec) -> CostTerm:
    """The built-in ``cost.terms`` kind ``velocity``: ``weight dt sum_k ||v_k - v_ref,k||^2``
    over k = 1 .. N, v the velocity (in the plane (vy, vz)) in m/s against the reference's
    (the leader's reference, a follower's slot): it damps the swarm's speed errors (weight
    in s/m^2)."""
    weight = spec.weight

    def term(trajectory: Trajectory, reference: ca.SX, dt_s: float) -> TermValue:
        velocity = list(trajectory.params.layout.velocity)
        err = trajectory.x[velocity, 1:] - reference[velocity, 1:]
        return TermValue(dt_s * weight * ca.sumsqr(err), ca.sqrt(dt_s * weight) * ca.vec(err))

    return term
