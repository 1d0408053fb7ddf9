"""The model an agent plans on: its vehicle's hover linearisation (exact ZOH), or the
nonlinear quadrotor it came from (``solver.plan_model``), in the plane or in space.

Both give one step ``x_k+1 = F(x_k, u_k, w_k)`` as CasADi expressions for the OCP's
multiple-shooting rows, and as numbers for the warm start's shift and the fail-safe's
prediction.  The nonlinear step is RK4 over ``solver.plan_substeps`` on the plant's own
equations (the vehicle's ``rates``: common/model.py, common/spatial_model.py), the
disturbance preview ``w`` (m/s^2, rad/s^2 on the rate rows) added to the rates as the
plant adds its noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from common.model import DiscreteModel, discretise, nonlinear_step, rk4, step
from common.scenario import PLAN_MODELS, Scenario
from common.vehicle import Vehicle


@dataclass(frozen=True)
class PlanModel:
    """One step of the planning model over ``linear.dt_s``."""

    linear: DiscreteModel
    """The hover linearisation (what ``kind = "linear"`` plans on)."""
    params: Vehicle
    kind: str = "linear"
    substeps: int = 1
    """RK4 steps per interval of the nonlinear model."""

    def __post_init__(self) -> None:
        if self.kind not in PLAN_MODELS:
            raise ValueError(f"kind: must be one of {PLAN_MODELS}, got {self.kind!r}")
        if self.substeps < 1:
            raise ValueError(f"substeps: must be >= 1, got {self.substeps}")

    @property
    def dt_s(self) -> float:
        return self.linear.dt_s

    @property
    def nx(self) -> int:
        """States of the vehicle planned for."""
        return self.params.layout.nx

    @property
    def is_linear(self) -> bool:
        return self.kind == "linear"

    def step_expr(self, x: ca.SX, u: ca.SX, w: ca.SX | None = None) -> ca.SX:
        """The next state (nx,) as an expression of ``x`` (nx,), ``u`` (nu,) in (N, N m) and
        the disturbance preview ``w`` (nx,)."""
        if self.is_linear:
            m = self.linear
            out = ca.DM(m.Ad) @ x + ca.DM(m.Bd) @ u + ca.DM(m.cd)
            return out if w is None else out + ca.DM(m.Ed) @ w
        kw = ca.DM.zeros(self.nx) if w is None else w
        return rk4(
            lambda s: ca.vertcat(*self.params.rates(s, u, ca.sin, ca.cos, ca.tan)) + kw,
            x,
            self.dt_s,
            self.substeps,
        )

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The next state (nx,) with no disturbance, as numbers."""
        if self.is_linear:
            return step(self.linear, x, u)
        return nonlinear_step(
            np.asarray(x, dtype=float), u, np.zeros(self.nx), self.params, self.dt_s, self.substeps
        )

    def rollout(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """States from ``x0`` under ``inputs`` (K, nu): (K + 1, nx)."""
        out = np.empty((inputs.shape[0] + 1, self.nx))
        out[0] = x0
        for k, u in enumerate(inputs):
            out[k + 1] = self.step(out[k], u)
        return out


def plan_model(scenario: Scenario) -> PlanModel:
    """The model the scenario's agents plan on (``solver.plan_model``, ``solver.plan_substeps``)."""
    params = scenario.vehicle.params()
    linear = discretise(params.hover_model(), scenario.time.dt_s)
    return PlanModel(linear, params, scenario.solver.plan_model, scenario.solver.plan_substeps)
