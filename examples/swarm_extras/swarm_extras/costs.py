"""Cost terms of our own: each agent's speed held near a cruise speed, and its inputs' rate.

``[[cost.terms]]`` with ``kind = "cruise_speed"``, ``weight`` w (s/m^2) and
``values = [v_c]`` (m/s)::

    w dt sum_k (||(vy_k, vz_k)|| - v_c)^2

It is not quadratic in the states (a speed, not a velocity), so it is given in its
least-squares form, the residuals ``sqrt(w dt) (||v_k|| - v_c)`` of the states alone:
Ipopt, ``sqp`` and the followers' Gauss-Newton (``gn``) take it; the leader's QP methods
(``daqp``, ``piqp``) say they cannot, in one line, when the OCP is built.
"""

from __future__ import annotations

import casadi as ca

from quad_formation import VY, VZ, CostTerm, CostTermSpec, ScenarioError, TermValue, Trajectory

SPEED_EPS = 1e-9
"""Keeps the speed's gradient finite at rest (m^2/s^2)."""


def cruise_speed(spec: CostTermSpec) -> CostTerm:
    """The term of one ``[[cost.terms]]`` table: its weight and ``values = [speed m/s]``."""
    if len(spec.values) != 1 or not spec.values[0] >= 0:
        raise ScenarioError(
            "cost.terms", f"cruise_speed needs values = [speed m/s >= 0], got {list(spec.values)}"
        )
    speed, weight = spec.values[0], spec.weight

    def term(trajectory: Trajectory, reference: ca.SX, dt_s: float) -> TermValue:
        v = trajectory.x[[VY, VZ], 1:]
        residuals = ca.sqrt(dt_s * weight) * (ca.sqrt(ca.sum1(v * v) + SPEED_EPS) - speed).T
        return TermValue(ca.sumsqr(residuals), residuals)

    return term


def input_rate(spec: CostTermSpec) -> CostTerm:
    """Each input's change from one interval to the next, the first from the input applied
    over the step before (``Trajectory.last_input``), as a fraction of its bound::

        w dt sum_k ||(u_k - u_k-1) / u_max||^2

    ``weight`` w (1/s).  Quadratic in the decision variables, so every method takes it."""
    weight = spec.weight

    def term(trajectory: Trajectory, reference: ca.SX, dt_s: float) -> TermValue:
        per_bound = ca.diag(1.0 / ca.DM(trajectory.params.input_bounds))
        inputs = ca.horzcat(trajectory.last_input, trajectory.u)
        change = per_bound @ (inputs[:, 1:] - inputs[:, :-1])
        return TermValue(weight * dt_s * ca.sumsqr(change))

    return term
