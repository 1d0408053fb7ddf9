"""A lying rammer, for what the others' separation must survive: a compromised agent with
its own legitimate keys that flies into a target while it broadcasts the plan of a vehicle
holding its slot.

It estimates its state as an honest agent does (an :class:`AgentController` of its own,
which never plans), and plans each step as a leader whose reference is the target's
broadcast plan: tracking cost on the target's positions, its own separation off, its
inputs within the vehicle's bounds.  What it tells the others is its slot's trajectory,
the leader's plan moved by the slot offset: the relative sensors see it elsewhere, so it
is found suspect and then avoided along its sensed track (agents/separation.py).
``run_closed_loop(controllers={..., agent: Rammer(...)}, broadcast=rammer.told)``
flies it (bench/rammer.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from agents.controller import AgentController, Decision
from agents.ocp import AgentOCP, OcpShape
from common.model import POSITION
from common.plan import Plan, aged
from common.scenario import Scenario


class Rammer:
    """Agent ``agent`` flying into ``target`` while it broadcasts its slot."""

    def __init__(
        self, scenario: Scenario, agent: str, target: str, from_s: float = 0.0, authority: float = 1.0
    ) -> None:
        """Honest until ``from_s`` (s of flight time), then ramming with ``authority`` (0, 1]
        of the vehicle's thrust margin above hover and of its torque bound."""
        if not 0.0 < authority <= 1.0:
            raise ValueError(f"authority: must be in (0, 1], got {authority!r}")
        if target == agent or target not in scenario.agents.ids:
            raise ValueError(f"target: {target!r} must be another of {list(scenario.agents.ids)}")
        self.agent, self.target, self.from_s = agent, target, from_s
        self.inner = AgentController(scenario, agent)
        """Its estimator and its slot (never asked to plan)."""
        c = self.inner
        p = c.params
        weaker = dataclasses.replace(
            p,
            thrust_max_n=p.hover_thrust_n + authority * (p.thrust_max_n - p.hover_thrust_n),
            torque_max_n_m=authority * p.torque_max_n_m,
        )
        self._ocp = AgentOCP(
            c.model, weaker, scenario.cost, OcpShape(c.horizon_steps, 0, True), scenario.solver
        )
        self._slot: dict[int, np.ndarray] = {}

    def __getattr__(self, name: str):  # the rest of the controller's surface is the inner one's
        return getattr(self.inner, name)

    @property
    def plan_sources(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys((*self.inner.plan_sources, self.target, self.inner.leader)))

    def step(self, step: int, plans: dict[str, Plan], solve_by: float | None = None) -> Decision:
        """Plan onto the target's broadcast plan from our estimate (hover where we have none);
        before ``from_s`` as an honest agent."""
        c = self.inner
        if step * c.dt_s < self.from_s - 1e-9:
            return c.step(step, plans, solve_by)
        target = plans.get(self.target)
        x = c.state
        reference = (
            aged(target, step, c.model) if target is not None else np.tile(x, (c.horizon_steps + 1, 1))
        )
        result = self._ocp.solve(x, reference, solve_by=solve_by)
        leader = plans.get(c.leader)
        if leader is not None:
            slot = aged(leader, step, c.model).copy()
            slot[:, list(POSITION)] += c.role.offset
            self._slot[step] = slot
        return c.fly(step, result)

    def told(self, step: int, plan: Plan) -> Plan:
        """What the others are told of ``plan``: ours is the slot's trajectory (the leader's
        plan moved by our offset) once we have one; the others' as they are."""
        if plan.agent != self.agent or step not in self._slot:
            return plan
        return Plan(plan.agent, plan.step, self._slot.pop(step), plan.position_sigma_m)
