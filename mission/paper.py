"""``formation paper``: the paper's open-loop FHOCP over the whole mission, its Table III.

Each agent solves one OCP over T = 10 s (200 intervals): the leader first, then each
follower against the leader's optimal trajectory and the other followers' latest plans,
iterated between followers until no plan moves by more than ``tol_m``.

Three cases:

- ``nominal``: no noise; the plan flown on the nominal plant.
- ``process_noise``: w (sigma = 0.2, the scenario seed) is part of each agent's model
  f(x, u, w), as the paper's problem statement writes it, so each plan anticipates its own
  noise realisation; the plant then flies the same w.  This is the reading that can give a
  figure of the paper's size (0.0836 m for the leader).
- ``process_noise_replayed``: the nominal plan replayed open loop on the noisy plant, no
  feedback: what a plan computed once does under noise it did not know.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from agents.ocp import AgentOCP, OcpShape, SolveResult
from common.model import POSITION, continuous_model, discretise, rollout
from common.scenario import Scenario
from plant.noise import noise_streams, process_sequence
from recorder.metrics import score_scenario

PAPER_TABLE_III = {
    "nominal": {"leader": 1.18e-7, "f1": 1.34e-12, "f2": 2.6e-9},
    "process_noise": {"leader": 0.0836, "f1": 1.4e-9, "f2": 1.3e-9},
}
"""The paper's RMSE values (m), Table III."""
OPEN_LOOP_WALL_TIME_S = 60.0
"""Ipopt's time cap on one open-loop solve (s).  The experiment is offline: there is no
tick to make, and the flight's cap (``solver.max_wall_time_s``, 0.5 s) cut a whole-mission
solve short on a loaded machine and changed Table III (the hover fail-safe flown)."""


@dataclasses.dataclass
class OpenLoopPlans:
    """Each agent's optimal plan over the mission and the solves that produced it."""

    states: dict[str, np.ndarray]
    inputs: dict[str, np.ndarray]
    solves: dict[str, list[SolveResult]]
    follower_sweeps: int


def solve_open_loop(
    scenario: Scenario,
    disturbances: dict[str, np.ndarray] | None = None,
    max_sweeps: int = 20,
    tol_m: float = 1e-4,
    log: Callable[[str], None] | None = None,
) -> OpenLoopPlans:
    """The paper's FHOCP for every agent over the mission duration (one horizon, t = 0..T)."""
    params = scenario.vehicle.params()
    model = discretise(
        continuous_model(params, np.diag(scenario.noise.process_gain_diag)), scenario.time.dt_s
    )
    steps = scenario.time.steps
    x0 = scenario.initial_states()
    geometry = scenario.formation_geometry()
    w = disturbances or {}
    # the paper's problem: Table II's P = I6 and no terminal box, whatever the receding
    # horizon's terminal ingredient (agents/terminal.py)
    cost = dataclasses.replace(scenario.cost, terminal="diagonal", terminal_set="none")
    solver = dataclasses.replace(scenario.solver, max_wall_time_s=OPEN_LOOP_WALL_TIME_S)
    solves: dict[str, list[SolveResult]] = {a: [] for a in scenario.agents.ids}
    # Cold starts: each solve is a different problem, the warm start would only mislead Ipopt.
    leader_ocp = AgentOCP(model, params, cost, OcpShape(steps, 0, True), solver, warm_start=False)
    t = np.arange(steps + 1) * scenario.time.dt_s
    lead = leader_ocp.solve(
        x0[scenario.leader], scenario.reference.trajectory().state(t), disturbance=w.get(scenario.leader)
    )
    solves[scenario.leader].append(lead)
    plans = {scenario.leader: lead.states}
    inputs = {scenario.leader: lead.inputs}
    for f in scenario.followers:
        # First guess of each follower: its slot along the leader's optimal trajectory.
        plans[f] = lead.states.copy()
        plans[f][:, list(POSITION)] += geometry.offset(f)
    ocps = {
        f: AgentOCP(
            model,
            params,
            cost,
            OcpShape(steps, len(geometry.neighbours(f)), False),
            solver,
            tuple(geometry.neighbours(f).values()),
            warm_start=False,
        )
        for f in scenario.followers
    }
    sweeps = 0
    for sweeps in range(1, max_sweeps + 1):
        moved = 0.0
        for f in scenario.followers:
            reference = lead.states.copy()
            reference[:, list(POSITION)] += geometry.offset(f)
            nbr = np.stack([plans[n][:, list(POSITION)] for n in geometry.neighbours(f)])
            res = ocps[f].solve(x0[f], reference, nbr, disturbance=w.get(f))
            solves[f].append(res)
            moved = max(moved, float(np.max(np.abs(res.states - plans[f])[:, list(POSITION)])))
            plans[f], inputs[f] = res.states, res.inputs
        if log:
            log(f"follower sweep {sweeps}: largest position change {moved:.3e} m")
        if moved < tol_m:
            break
    return OpenLoopPlans(plans, inputs, solves, sweeps)


def replay(
    scenario: Scenario, inputs: dict[str, np.ndarray], disturbances: dict[str, np.ndarray] | None
) -> dict[str, np.ndarray]:
    """Fly the planned inputs open loop on the plant (with ``disturbances`` if given)."""
    params = scenario.vehicle.params()
    model = discretise(
        continuous_model(params, np.diag(scenario.noise.process_gain_diag)), scenario.time.dt_s
    )
    return {
        a: rollout(model, x0, inputs[a], None if disturbances is None else disturbances[a])
        for a, x0 in scenario.initial_states().items()
    }


def _metrics(
    scenario: Scenario, case: str, truth: dict[str, np.ndarray], plans: OpenLoopPlans
) -> dict[str, Any]:
    return score_scenario(
        scenario,
        run=f"paper-{case}",
        states=truth,
        solve_s={a: [r.solve_s for r in rs] for a, rs in plans.solves.items()},
        extra={
            "case": case,
            "seed": scenario.seed,
            "follower_sweeps": plans.follower_sweeps,
            "ipopt_status": {a: rs[-1].status for a, rs in plans.solves.items()},
            "ipopt_iterations": {a: [r.iterations for r in rs] for a, rs in plans.solves.items()},
        },
    )


def paper_experiment(scenario: Scenario, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """All three cases and the paper's table: ``{"nominal", "process_noise",
    "process_noise_replayed", "paper"}``."""
    nominal = dataclasses.replace(scenario, noise=dataclasses.replace(scenario.noise, kind="none"))
    streams = noise_streams(scenario.seed, scenario.agents.ids)
    w = {
        a: process_sequence(streams[a].process, scenario.noise, scenario.time.steps)
        for a in scenario.agents.ids
    }
    if log:
        log("nominal: solving")
    nominal_plans = solve_open_loop(nominal, log=log)
    nominal_truth = replay(nominal, nominal_plans.inputs, None)
    if log:
        log("process noise known to the plan: solving")
    noisy_plans = solve_open_loop(scenario, disturbances=w, log=log)
    noisy_truth = replay(scenario, noisy_plans.inputs, w)
    replayed_truth = replay(scenario, nominal_plans.inputs, w)
    return {
        "nominal": _metrics(nominal, "nominal", nominal_truth, nominal_plans),
        "process_noise": _metrics(scenario, "process_noise", noisy_truth, noisy_plans),
        "process_noise_replayed": _metrics(scenario, "process_noise_replayed", replayed_truth, nominal_plans),
        "paper": PAPER_TABLE_III,
    }
