"""``formation sim``: the receding-horizon scheme of the distributed runtime, in one process.

Step k: the plant measures every agent; each agent solves its OCP from its own measurement
and its neighbours' plans of step k-1 (at k = 0, their prior plans: their measured state
propagated under hover); the plant applies every control.  This is the numerical ground
truth the distributed lockstep run must reproduce bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.centralised import CentralisedOCP
from agents.controller import AgentController, Decision
from agents.estimator import build_estimator
from common.plan import Plan
from common.scenario import Scenario
from plant.sim import Plant
from recorder.metrics import score_scenario


@dataclass
class ClosedLoopResult:
    """True trajectories and what each agent did."""

    times_s: np.ndarray
    """(K+1,) sample times (s), t_0 .. t_K."""
    states: dict[str, np.ndarray]
    """True states per agent, (K+1, nx)."""
    controls: dict[str, np.ndarray]
    """Applied controls per agent, (K, nu)."""
    solve_s: dict[str, list[float]] = field(default_factory=dict)
    failures: dict[str, int] = field(default_factory=dict)
    iterations: dict[str, list[int]] = field(default_factory=dict)
    estimates: dict[str, np.ndarray] = field(default_factory=dict)
    """Each agent's state estimate per step, (K, nx): row k at t_k, what it planned from."""
    suspects: dict[str, dict[str, int]] = field(default_factory=dict)
    """Per agent, the others it found suspect and the step each became one (agents/separation.py)."""


class _Trace:
    """What a single-process run records per step, shared by both solvers."""

    def __init__(self, scenario: Scenario, plant: Plant) -> None:
        self.ids = scenario.agents.ids
        self.steps = scenario.time.steps
        self.dt_s = scenario.time.dt_s
        nx, nu = scenario.layout.nx, scenario.layout.nu
        self.states = {a: np.empty((self.steps + 1, nx)) for a in self.ids}
        self.controls = {a: np.empty((self.steps, nu)) for a in self.ids}
        for a in self.ids:
            self.states[a][0] = plant.states[a]
        self.solve_s: dict[str, list[float]] = {a: [] for a in self.ids}
        self.iterations: dict[str, list[int]] = {a: [] for a in self.ids}
        self.failures = dict.fromkeys(self.ids, 0)
        self.estimates = {a: np.empty((self.steps, nx)) for a in self.ids}

    def record(
        self,
        k: int,
        plant: Plant,
        truth: dict[str, np.ndarray],
        solves: dict[str, tuple],
        estimates: dict[str, np.ndarray],
    ) -> None:
        """``solves[a]`` = (solve time s, iterations, success) of what agent ``a`` flew, from
        its estimate ``estimates[a]`` (6,) of step ``k``."""
        for a in self.ids:
            self.estimates[a][k] = estimates[a]
            self.states[a][k + 1] = truth[a]
            self.controls[a][k] = plant.applied[a]
            solve_s, iterations, success = solves[a]
            self.solve_s[a].append(solve_s)
            self.iterations[a].append(iterations)
            self.failures[a] += not success

    def result(self) -> ClosedLoopResult:
        times = np.arange(self.steps + 1) * self.dt_s
        return ClosedLoopResult(
            times, self.states, self.controls, self.solve_s, self.failures, self.iterations, self.estimates
        )


def run_closed_loop(
    scenario: Scenario,
    warm_start: bool = True,
    on_step: Callable[[int, int, dict[str, Decision]], None] | None = None,
    controllers: dict[str, AgentController] | None = None,
    broadcast: Callable[[int, Plan], Plan] | None = None,
    initial_states: dict[str, np.ndarray] | None = None,
) -> ClosedLoopResult:
    """Fly ``scenario`` for its duration with every agent in this process.

    ``on_step(k, steps, decisions)`` is called after each step with what every agent decided;
    ``controllers`` (agent -> AgentController of this scenario) are flown instead of new ones
    (a caller that inspects them: bench/ocp.py records their problems); ``broadcast(k, plan)``
    is what the others receive of each agent's plan of step k (fault injection: a neighbour
    that lies about where it will be; None: the plan itself); ``initial_states`` where the
    agents start (None: the scenario's places, see :class:`plant.sim.Plant`).
    """
    plant = Plant(scenario, initial_states)
    ids = scenario.agents.ids
    if controllers is None:  # each estimator starts where its vehicle does
        controllers = {
            a: AgentController(scenario, a, warm_start, build_estimator(scenario, plant.states[a]))
            for a in ids
        }
    for c in controllers.values():
        c.warm_up()  # as the agent processes do: the first Ipopt call is the slow one
    trace = _Trace(scenario, plant)
    plans: dict[str, Plan] = {}
    for k in range(trace.steps):
        readings, relative = plant.measure(), plant.measure_relative()
        for a, c in controllers.items():
            c.observe(k, readings[a], relative[a])
        if k == 0:
            plans = {a: controllers[a].prior_plan(0) for a in ids}
        decisions = {a: c.step(k, {s: plans[s] for s in c.plan_sources}) for a, c in controllers.items()}
        plans = {a: d.plan if broadcast is None else broadcast(k, d.plan) for a, d in decisions.items()}
        truth = plant.step({a: d.control for a, d in decisions.items()})
        r = {a: (d.result.solve_s, d.result.iterations, d.result.success) for a, d in decisions.items()}
        trace.record(k, plant, truth, r, {a: c.state for a, c in controllers.items()})
        if on_step is not None:
            on_step(k, trace.steps, decisions)
    result = trace.result()
    result.suspects = {a: c.watch.suspects for a, c in controllers.items()}
    return result


def run_closed_loops(scenarios: Iterable[Scenario]) -> Iterator[ClosedLoopResult]:
    """Fly each of ``scenarios``, which differ only in their seeds, as :func:`run_closed_loop`
    flies it, the controllers built once for them all (AgentController.for_seed): the same
    flights, without building every agent's OCPs again for each seed."""
    built: dict[str, AgentController] = {}
    for scenario in scenarios:
        built = built or {a: AgentController(scenario, a) for a in scenario.agents.ids}
        yield run_closed_loop(scenario, controllers={a: c.for_seed(scenario) for a, c in built.items()})


def run_centralised(scenario: Scenario, warm_start: bool = True, on_step=None) -> ClosedLoopResult:
    """The same mission with one joint OCP for all agents per step (the baseline), each
    agent's state estimated by the same estimator as the distributed agents'.

    ``solve_s`` holds the joint solve time under every agent's name (one solve serves all).
    """
    plant = Plant(scenario)
    joint = CentralisedOCP(scenario, warm_start=warm_start)
    trace = _Trace(scenario, plant)
    estimators = {a: build_estimator(scenario, x0) for a, x0 in scenario.initial_states().items()}
    applied: dict[str, np.ndarray | None] = dict.fromkeys(trace.ids)
    for k in range(trace.steps):
        readings = plant.measure()
        x = {a: estimators[a].step(readings[a], applied[a]).state for a in trace.ids}
        res = joint.solve(k, x)
        applied = dict(res.controls)
        truth = plant.step(res.controls)
        solves = dict.fromkeys(trace.ids, (res.solve_s, res.iterations, res.success))
        trace.record(k, plant, truth, solves, x)
        if on_step is not None:
            on_step(k, trace.steps, None)
    return trace.result()


def closed_loop_metrics(scenario: Scenario, result: ClosedLoopResult, run: str) -> dict[str, Any]:
    """The metrics document of a closed-loop run, scored on t_1 .. t_K."""
    return score_scenario(
        scenario,
        run=run,
        states=result.states,
        solve_s=result.solve_s,
        extra={
            "noise": scenario.noise.kind,
            "seed": scenario.seed,
            "solver_failures": result.failures,
            "suspects": result.suspects,
        },
    )
