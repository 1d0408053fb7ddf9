"""One quadrotor as its own OS process: ``python -m agents.run --id leader``.

The entry point: its flags, the start and end lines, and :func:`fly`, which builds the
process glue (agents/process.py; agents/faulty_process.py when told to get something
wrong) and flies it until the plant announces the end or a signal arrives.
"""

from __future__ import annotations

import argparse
import sys

from agents.controller import AgentController
from agents.faults import NO_FAULTS, Faults, parse_claim, parse_crash, parse_lie
from agents.faulty_process import FaultyAgentProcess
from agents.process import AgentProcess
from common import names
from common import scenario as scn
from common.configuration import flown_configuration, one_line
from common.errors import MissionAborted
from common.scenario_cli import HelpFormatter, add_scenario_arguments
from runtime.bus import add_bus_arguments
from runtime.history import steps_arg
from runtime.presence import LINGER_S
from runtime.process import ProcessContext, process_main


def fly(
    ctx: ProcessContext,
    agent: str,
    faults: Faults = NO_FAULTS,
    controller: AgentController | None = None,
) -> int:
    """The agent's process body: fly until the plant announces the end or a signal;
    ``controller`` the numerics to fly (an AgentController with its own estimator, say)."""
    if faults == NO_FAULTS:
        proc = AgentProcess(ctx, agent, controller)
    else:
        proc = FaultyAgentProcess(ctx, agent, faults, controller)
    proc.start()
    role = "leader" if proc.ctl.is_leader else "follower"
    ctx.log.info(
        "ready as %s of %r (run %s, plan sources %s)",
        role,
        ctx.scenario.name,
        ctx.bus.run,
        proc.ctl.plan_sources,
    )
    ctx.log.info("flying %s", one_line(flown_configuration(ctx.scenario)))
    proc.run()
    if proc.aborted is not None:
        raise MissionAborted(proc.aborted)
    ctx.log.info("done: %s", proc.stats())
    # the logger goes last (LINGER_S): whatever stops a mission at its first exit spares it
    if not proc.presence.wait_gone(names.LOGGER, LINGER_S, ctx.stop) and not ctx.stop.is_set():
        ctx.log.info("the logger is still here after %.0f s; leaving", LINGER_S)
    return 0


def check_agent(agent: str, scenario: scn.Scenario) -> None:
    """An id the scenario flies, else a ScenarioError naming the known ones."""
    if agent not in scenario.agents.ids:
        raise scn.ScenarioError(
            "agents.ids", f"unknown agent id {agent!r}; the scenario has {list(scenario.agents.ids)}"
        )


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.run --id X``: fly agent X until the plant announces the end or a
    signal arrives."""
    return process_main(
        "agents.run",
        build_parser(),
        lambda a: a.agent,
        lambda ctx, a: fly(ctx, a.agent, Faults(a.fail_solves, a.lie_plans, a.claim_lead, a.crash_at)),
        argv,
        check=lambda a, scenario: check_agent(a.agent, scenario),
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m agents.run",
        description="One quadrotor agent: solves its own OCP every step from the bus.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument(
        "--id", required=True, dest="agent", help="agent id from the scenario (e.g. leader, f1)"
    )
    add_scenario_arguments(parser, file_default=False)
    add_bus_arguments(parser)
    parser.add_argument(
        "--fail-solves",
        type=steps_arg,
        default=frozenset(),
        metavar="STEPS",
        help="fault injection: treat the solves of these steps as failed, e.g. 50-52,80",
    )
    parser.add_argument(
        "--lie-plans",
        type=parse_lie,
        default=None,
        metavar="DZ_M:FROM_S:EASE_S",
        help="fault injection: a compromised agent that flies honestly but broadcasts its plans "
        "moved DZ_M in z, eased in from FROM_S over EASE_S, e.g. --lie-plans=-0.6:2:2",
    )
    parser.add_argument(
        "--claim-lead",
        type=parse_claim,
        default=None,
        metavar="WHEN:TERM",
        help="fault injection: a compromised agent that flies honestly but claims the lead for TERM "
        "(and votes the term before it vacant) at WHEN (s of flight time, or 'start': as soon as its "
        "session opens), e.g. --claim-lead 2:1",
    )
    parser.add_argument(
        "--crash-at",
        type=parse_crash,
        default=None,
        metavar="S",
        help="fault injection: die (SIGKILL, no goodbye) when the step at flight time S comes, "
        "before its solve; the plant flies the vehicle on its failsafe, e.g. --crash-at 3",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return parser


if __name__ == "__main__":
    sys.exit(main())
