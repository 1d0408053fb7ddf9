"""Faults an agent can be told to commit, for the tests of what the others make of them.

:class:`PlanLie`: a compromised agent that flies its own slot honestly but broadcasts plans
moved by an offset eased in over a while (dynamically plausible, with its own legitimate
certificate and keys): what the others' relative sensors must catch (agents/separation.py).
``python -m agents.run --lie-plans DZ:FROM_S:EASE_S`` flies it on the bus; ``formation
sim``'s closed loop takes the same value (``run_closed_loop(broadcast=lie.told)``).

:class:`LeadClaim`: a compromised agent that claims the lead (``leader/<itself>/<term>``,
and its own vacancy vote for the term before) while it flies honestly on; what the
leadership rule must ignore (runtime/succession.py).  ``--claim-lead WHEN:TERM``.

``--crash-at S``: the agent dies at flight time S as a power loss or a segfault would,
SIGKILL with no goodbye, its vehicle flown on by the plant's failsafe: what separation
from a wreck and the leader's succession are measured against (bench/safety.py).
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


@dataclass(frozen=True)
class LeadClaim:
    """Claim the lead for ``term``, with a vacancy vote for ``term - 1``, at ``at_s`` (s of
    flight time) or, with ``at_s`` None, the moment the session opens (before the agents
    that start after it settle).  Only the tokens: the agent's own view follows the rule."""

    term: int
    at_s: float | None

    def due(self, step: int, dt_s: float) -> bool:
        """Whether the claim is due at ``step`` (a flight-time claim)."""
        return self.at_s is not None and step * dt_s >= self.at_s


@dataclass(frozen=True)
class Faults:
    """What an agent is told to get wrong (fault injection); nothing by default."""

    fail_steps: frozenset[int] = frozenset()
    """Steps whose solve is treated as failed."""
    lie: tuple[float, float, float] | None = None
    """:class:`PlanLie`'s (dz m, from s, ease s)."""
    claim: LeadClaim | None = None
    crash_at_s: float | None = None
    """Flight time (s) at which the process kills itself (SIGKILL), before that step's solve."""

    def crashes_at(self, step: int, dt_s: float) -> bool:
        """Whether the crash is due at ``step`` (``dt_s`` the control interval, s)."""
        return self.crash_at_s is not None and step * dt_s >= self.crash_at_s - 1e-9


NO_FAULTS = Faults()


def parse_claim(text: str) -> LeadClaim:
    """``"start:1"`` or ``"2:999999999"`` -> LeadClaim (when: ``start`` or s of flight time)."""
    when, _, term = text.partition(":")
    try:
        at_s = None if when == "start" else float(when)
        value = int(term)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not WHEN:TERM like start:1 or 2.0:7: {text!r}") from None
    if value < 1 or (at_s is not None and at_s < 0):
        raise argparse.ArgumentTypeError(f"TERM must be >= 1 and WHEN >= 0: {text!r}")
    return LeadClaim(value, at_s)


def parse_crash(text: str) -> float:
    """``"3"`` -> 3.0 (s of flight time, >= 0)."""
    try:
        at_s = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a flight time in s like 3.0: {text!r}") from None
    if not at_s >= 0:
        raise argparse.ArgumentTypeError(f"the flight time must be >= 0 s: {text!r}")
    return at_s


def parse_lie(text: str) -> tuple[float, float, float]:
    """``"-0.6:2:2"`` -> (dz m, from s, ease s)."""
    try:
        dz, start, ease = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not DZ_M:FROM_S:EASE_S like -0.6:2:2: {text!r}") from None
    if start < 0 or ease < 0:
        raise argparse.ArgumentTypeError(f"FROM_S and EASE_S must be >= 0: {text!r}")
    return dz, start, ease
