"""Faults an agent can be told to commit, for the tests of what the others make of them.

:class:`PlanLie`: a compromised agent that flies its own slot honestly but broadcasts plans
moved by an offset eased in over a while (dynamically plausible, with its own legitimate
certificate and keys): what the others' relative sensors must catch (agents/separation.py).
``python -m agents.run --lie-plans DZ:FROM_S:EASE_S`` flies it on the bus; ``formation
sim``'s closed loop takes the same value (``run_closed_loop(broadcast=lie.told)``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from common.model import POSITION
from common.plan import Plan


@dataclass(frozen=True)
class PlanLie:
    """Broadcast plans moved by ``dz_m`` in z (m), eased in from ``from_s`` over ``ease_s`` (s)."""

    dz_m: float
    from_s: float
    ease_s: float
    dt_s: float
    agent: str

    def size_m(self, step: int) -> float:
        """How far the plan of ``step`` is moved (m): a smoothstep, so the claim never jumps."""
        t = float(np.clip((step * self.dt_s - self.from_s) / max(self.ease_s, 1e-9), 0.0, 1.0))
        return self.dz_m * (3 * t * t - 2 * t * t * t)

    def told(self, step: int, plan: Plan) -> Plan:
        """What the others are told of ``plan`` (``agent``'s own plans moved, others' as they are)."""
        if plan.agent != self.agent:
            return plan
        states = plan.states.copy()
        states[:, POSITION[1]] += self.size_m(step)
        return Plan(plan.agent, plan.step, states, plan.position_sigma_m)


def parse_lie(text: str) -> tuple[float, float, float]:
    """``"-0.6:2:2"`` -> (dz m, from s, ease s)."""
    try:
        dz, start, ease = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not DZ_M:FROM_S:EASE_S like -0.6:2:2: {text!r}") from None
    if start < 0 or ease < 0:
        raise argparse.ArgumentTypeError(f"FROM_S and EASE_S must be >= 0: {text!r}")
    return dz, start, ease
