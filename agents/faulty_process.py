"""An agent process told to get things wrong: the fault injector around AgentProcess.

Only ``python -m agents.run`` with a fault flag builds one (agents/faults.py says what
each fault is); the production process, agents/process.py, carries none of this.  Each
fault is one of the glue's hooks overridden: a crash before a step, a solve treated as
failed, plans told moved, a claim to lead with no vacancy.
"""

from __future__ import annotations

import logging
import os
import signal

from agents.controller import AgentController, Decision
from agents.faults import Faults, LeadClaim, PlanLie
from agents.process import AgentProcess
from common.plan import Plan
from runtime import wire
from runtime.process import ProcessContext
from runtime.succession import Claim, Vote


class FaultyAgentProcess(AgentProcess):
    """:class:`~agents.process.AgentProcess` committing ``faults``."""

    def __init__(
        self,
        ctx: ProcessContext,
        agent: str,
        faults: Faults,
        controller: AgentController | None = None,
    ) -> None:
        super().__init__(ctx, agent, controller)
        self.faults = faults
        dt = ctx.scenario.time.dt_s
        self.lie = None if faults.lie is None else PlanLie(*faults.lie, dt_s=dt, agent=agent)
        """The plans we broadcast are moved (a compromised agent)."""
        self.false_claim = faults.claim
        """A claim to lead we have no vacancy for (a compromised agent)."""
        if self.lie is not None:
            self.log.warning(
                "fault injection: broadcasting plans moved %.2f m in z from t = %.1f s",
                self.lie.dz_m,
                self.lie.from_s,
            )
        if self.false_claim is not None and self.false_claim.at_s is None:
            self._claim_falsely(self.false_claim)

    def _before_step(self, step: int) -> None:
        if self.faults.crashes_at(step, self.ctx.scenario.time.dt_s):
            self._crash(step)
        if self.false_claim is not None and self.false_claim.due(step, self.ctx.scenario.time.dt_s):
            self._claim_falsely(self.false_claim)

    def _decide(self, m: wire.Measurement, plans: dict[str, Plan], solve_by: float) -> Decision:
        if m.step in self.faults.fail_steps:
            return self.ctl.failed_step(m.step, "injected solver failure")
        return super()._decide(m, plans, solve_by)

    def _told(self, step: int, plan: Plan) -> Plan:
        return plan if self.lie is None else self.lie.told(step, plan)

    def _crash(self, step: int) -> None:
        """Die as a power loss would, tokens and links dropped by the OS."""
        self.log.warning("fault injection: crashing at step %d (SIGKILL)", step)
        for handler in logging.getLogger().handlers:
            handler.flush()
        os.kill(os.getpid(), signal.SIGKILL)

    def _claim_falsely(self, claim: LeadClaim) -> None:
        self.false_claim = None
        self.log.warning("fault injection: claiming the lead for term %d with no vacancy", claim.term)
        self.ctx.token(self.ctx.keys.leader(Claim(claim.term, self.agent)))
        self.ctx.token(self.ctx.keys.vote(Vote(claim.term - 1, self.agent)))
