"""How the agents' condensed rows are best formed: by their pattern or as CasADi's dense
expressions (agents/condensed.py, ``SPARSE_ROWS_ABOVE``).

One closed loop flown by the fast paths records every agent's problems (as ``bench.ocp
--record`` does Ipopt's); then the leader's daqp and f1's gn solve each recorded problem
twice, once with the rows by their pattern and once dense, in alternating order, both warm
(one solve after another) and cold (each after an Ipopt solve of the same problem, as an
agent among many processes finds its caches). Per role and regime: the median solve time
of each way (thread time, warm; wall time, cold: the caches' misses are the point) and
their ratio, with the dense work that decides it (the nonzeros of the rows' Jacobian in
the states times the inputs).
Prints one JSON document.  Run: ``.venv/bin/python -m bench.rows [--scenario
scenarios/helix.toml] [--noise localisation] [--duration 10]``.
"""

from __future__ import annotations

import argparse
import json
import time

import casadi as ca
import numpy as np

from agents.condensed import SPARSE_ROWS_ABOVE, CondensedQP
from agents.controller import AgentController
from agents.gauss_newton import GaussNewtonQP
from agents.methods import GN_TOL, SQP_MAX_ITER
from agents.ocp import AgentOCP
from agents.solver_call import SolverCall
from common import scenario as scn
from mission.closed_loop import run_closed_loop
from runtime.blas import single_threaded_blas

BY_PATTERN, DENSE = 0, 10**12
"""``sparse_rows_above`` for each way, whatever the problem's size."""


def _solver(ocp: AgentOCP, leader: bool, sparse_rows_above: int) -> CondensedQP | GaussNewtonQP:
    n_dyn = ocp.params.layout.nx * (ocp.shape.horizon_steps + 1)
    if leader:
        return CondensedQP(ocp.problem_dict, n_dyn, sparse_rows_above)
    return GaussNewtonQP(ocp.problem_dict, ocp.least_squares, n_dyn, SQP_MAX_ITER, GN_TOL, sparse_rows_above)


def _compare(ocp: AgentOCP, leader: bool, rounds: int) -> dict:
    """Both ways on every recorded problem of ``ocp``, warm and cold."""
    ways = {"pattern": _solver(ocp, leader, BY_PATTERN), "dense": _solver(ocp, leader, DENSE)}
    ipopt = SolverCall(ca.nlpsol("ipopt", "ipopt", ocp.problem_dict, ocp.ipopt_options))
    problems = ocp.record or []
    out: dict = {"problems": len(problems)}
    for regime, clock in (("warm", time.thread_time), ("cold", time.perf_counter)):
        times: dict[str, list[float]] = {w: [] for w in ways}
        for r in range(rounds):
            order = list(ways) if r % 2 == 0 else list(reversed(ways))
            for problem in problems:
                for way in order:
                    if regime == "cold":
                        ipopt(**problem)
                    start = clock()
                    ways[way](**problem)
                    times[way].append(clock() - start)
        med = {w: float(np.median(t)) for w, t in times.items()}
        out[regime] = {
            "pattern_us": round(med["pattern"] * 1e6, 1),
            "dense_us": round(med["dense"] * 1e6, 1),
            "pattern_over_dense": round(med["pattern"] / med["dense"], 3),
        }
    return out


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scenario", default=str(scn.DEFAULT_SCENARIO), help="a scenario TOML file")
    parser.add_argument("--noise", default="localisation", help="the recorded loop's noise kind")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s of the recorded loop")
    parser.add_argument("--rounds", type=int, default=2, help="passes over the problems per regime")
    parser.add_argument("--seed", type=int, default=2024)
    args = parser.parse_args()
    scenario = scn.load(
        args.scenario,
        {
            "noise.kind": args.noise,
            "seed": args.seed,
            "time.duration_s": args.duration,
            "solver.leader_method": "daqp",
            "solver.follower_method": "gn",
        },
    )
    controllers = {a: AgentController(scenario, a) for a in scenario.agents.ids}
    for c in controllers.values():
        c.ocp.record = []
    run_closed_loop(scenario, controllers=controllers)  # the fast paths, as flown
    rows = []
    for agent in (scenario.agents.ids[0], scenario.agents.ids[1]):
        ocp = controllers[agent].ocp
        t = ocp.transcription
        extra, states = t.problem["g"][t.n_dyn :], t.problem["x"][: t.n_dyn]
        work = ca.jacobian(extra, states).nnz() * (t.problem["x"].numel() - t.n_dyn)
        rows.append(
            {
                "agent": agent,
                "method": "daqp" if ocp.shape.leader else "gn",
                "dense_work": work,
                "by_pattern_today": work > SPARSE_ROWS_ABOVE,
                **_compare(ocp, ocp.shape.leader, args.rounds),
            }
        )
    doc = {"bench": "rows", "scenario": args.scenario, "noise": args.noise, "rows": rows}
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
