"""``formation sim``: the receding-horizon scheme of the distributed runtime, in one process.

Step k: the plant measures every agent; each agent solves its OCP from its own measurement
and its neighbours' plans of step k-1 (at k = 0, their prior plans: their measured state
propagated under hover); the plant applies every control.  This is the numerical ground
truth the distributed lockstep run must reproduce bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.controller import AgentController, Decision
from common.plan import Plan
from common.scenario import Scenario
from plant.metrics import score_scenario
from plant.sim import Plant


@dataclass
class ClosedLoopResult:
    """True trajectories and what each agent did."""

    times_s: np.ndarray
    """(K+1,) sample times (s), t_0 .. t_K."""
    states: dict[str, np.ndarray]
    """True states per agent, (K+1, 6)."""
    controls: dict[str, np.ndarray]
    """Applied controls per agent, (K, 2)."""
    solve_s: dict[str, list[float]] = field(default_factory=dict)
    failures: dict[str, int] = field(default_factory=dict)
    iterations: dict[str, list[int]] = field(default_factory=dict)


def run_closed_loop(
    scenario: Scenario,
    warm_start: bool = True,
    on_step: Callable[[int, int, dict[str, Decision]], None] | None = None,
) -> ClosedLoopResult:
    """Fly ``scenario`` for its duration with every agent in this process.

    ``on_step(k, steps, decisions)`` is called after each step with what every agent decided.
    """
    plant = Plant(scenario)
    ids = scenario.agents.ids
    controllers = {a: AgentController(scenario, a, warm_start=warm_start) for a in ids}
    for c in controllers.values():
        c.warm_up()  # as the agent processes do: the first Ipopt call is the slow one
    steps = scenario.time.steps
    states = {a: np.empty((steps + 1, 6)) for a in ids}
    controls = {a: np.empty((steps, 2)) for a in ids}
    for a in ids:
        states[a][0] = plant.states[a]
    solve_s: dict[str, list[float]] = {a: [] for a in ids}
    iterations: dict[str, list[int]] = {a: [] for a in ids}
    failures = dict.fromkeys(ids, 0)
    plans: dict[str, Plan] = {}
    for k in range(steps):
        measured = plant.measure()
        if k == 0:
            plans = {a: controllers[a].prior_plan(0, measured[a]) for a in ids}
        decisions = {
            a: c.step(k, measured[a], {s: plans[s] for s in c.plan_sources}) for a, c in controllers.items()
        }
        plans = {a: d.plan for a, d in decisions.items()}
        truth = plant.step({a: d.control for a, d in decisions.items()})
        for a, d in decisions.items():
            states[a][k + 1] = truth[a]
            controls[a][k] = plant.applied[a]
            solve_s[a].append(d.result.solve_s)
            iterations[a].append(d.result.iterations)
            failures[a] += not d.result.success
        if on_step is not None:
            on_step(k, steps, decisions)
    times = np.arange(steps + 1) * scenario.time.dt_s
    return ClosedLoopResult(times, states, controls, solve_s, failures, iterations)


def closed_loop_metrics(scenario: Scenario, result: ClosedLoopResult, run: str) -> dict[str, Any]:
    """The metrics document of a closed-loop run, scored on t_1 .. t_K."""
    return score_scenario(
        scenario,
        run=run,
        states=result.states,
        solve_s=result.solve_s,
        extra={"noise": scenario.noise.kind, "seed": scenario.seed, "solver_failures": result.failures},
    )


def run_centralised(scenario: Scenario, warm_start: bool = True, on_step=None) -> ClosedLoopResult:
    """The same mission with one joint OCP for all agents per step (the baseline).

    ``solve_s`` holds the joint solve time under every agent's name (one solve serves all).
    """
    from agents.centralised import CentralisedOCP

    plant = Plant(scenario)
    ids = scenario.agents.ids
    joint = CentralisedOCP(scenario, warm_start=warm_start)
    steps = scenario.time.steps
    states = {a: np.empty((steps + 1, 6)) for a in ids}
    controls = {a: np.empty((steps, 2)) for a in ids}
    for a in ids:
        states[a][0] = plant.states[a]
    solve_s: dict[str, list[float]] = {a: [] for a in ids}
    iterations: dict[str, list[int]] = {a: [] for a in ids}
    failures = dict.fromkeys(ids, 0)
    for k in range(steps):
        res = joint.solve(k, plant.measure())
        truth = plant.step(res.controls)
        for a in ids:
            states[a][k + 1] = truth[a]
            controls[a][k] = plant.applied[a]
            solve_s[a].append(res.solve_s)
            iterations[a].append(res.iterations)
            failures[a] += not res.success
        if on_step is not None:
            on_step(k, steps, None)
    times = np.arange(steps + 1) * scenario.time.dt_s
    return ClosedLoopResult(times, states, controls, solve_s, failures, iterations)
