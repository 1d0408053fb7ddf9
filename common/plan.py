"""A predicted trajectory that an agent broadcasts, and how a neighbour ages it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.layout import of_states
from common.model import DiscreteModel, hover_rollout


@dataclass(frozen=True)
class Plan:
    """Predicted states of ``agent``; row 0 is the state at step ``step`` (t = step dt)."""

    agent: str
    step: int
    states: np.ndarray
    """(N+1, nx) in SI units, the vehicle's layout (common/layout.py: 6 states in the
    plane, 12 in space)."""
    position_sigma_m: float = 0.0
    """The sender's position uncertainty at row 0, one standard deviation (m): its filter's
    (agents/separation.py tightens the separation by it)."""

    def positions(self) -> np.ndarray:
        """Predicted Gamma, (N+1, dim) in m: (y, z) in the plane, (x, y, z) in space."""
        return self.states[:, list(of_states(self.states.shape[1]).position)]


def prior_plan(
    agent: str,
    step: int,
    x: np.ndarray,
    model: DiscreteModel,
    horizon_steps: int,
    position_sigma_m: float = 0.0,
) -> Plan:
    """The plan an agent announces before its first solve: its state propagated under hover."""
    states = hover_rollout(model, np.asarray(x, float), horizon_steps)
    return Plan(agent=agent, step=step, states=states, position_sigma_m=position_sigma_m)


def aged(plan: Plan, step: int, model: DiscreteModel) -> np.ndarray:
    """``plan``'s states re-indexed so row 0 is step ``step``: drop the elapsed rows and extend
    the tail under hover (the Jacobi shift of distributed MPC).  Shape unchanged, (N+1, nx).
    """
    lag = step - plan.step
    if lag < 0:
        raise ValueError(f"plan of {plan.agent} is for step {plan.step}, after step {step}")
    if lag == 0:
        return plan.states
    n = plan.states.shape[0] - 1
    extended = np.vstack([plan.states, hover_rollout(model, plan.states[-1], lag)[1:]])
    return extended[lag : lag + n + 1]
