"""Per-solve wall time of the agents' MPC problems over a closed-loop paper mission.

Rows: warm or cold start x noise kind, and warm starts on the compiled code path
(``solver.compiled``; the compile itself, once per problem shape, is not timed).
Prints one JSON document to stdout:
``{"rows": [{"start", "noise", "agent", "median_ms", "p95_ms", "max_ms", "iterations_median", ...}]}``.
Run: ``.venv/bin/python -m bench.ocp [--seed N]``.

``--record``: record every agent's problems (the solver's arguments: parameters, initial
guess, multipliers) from a closed loop per noise kind flown by Ipopt, then solve each
recorded problem with every method, interleaved, from the same warm start: Ipopt as the
scenario sets it, the role's fast methods (leader: piqp and daqp, followers: sqp and gn), and a reference
(Ipopt at tol 1e-12 with ``bound_relax_factor`` 0).  Per agent and method: median / p95
solve time, failures, and the worst first-input difference from the reference as a
fraction of the input's bound, so that "equal" is measured, not assumed.
``.venv/bin/python -m bench.ocp --record [--duration 20] [--noises none,process,localisation]``;
with ``--set solver.plan_model='"nonlinear"'`` the fast method is the real-time iteration
(``rti``), against Ipopt's nonlinear MPC.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import casadi as ca
import numpy as np

from agents.condensed import CondensedQP
from agents.controller import AgentController
from agents.gauss_newton import GaussNewtonQP
from agents.methods import fast_solver
from agents.ocp import AgentOCP
from agents.solver_call import SolverCall
from common import scenario as scn
from common.scenario_cli import add_set_argument
from mission.closed_loop import run_closed_loop
from runtime.blas import single_threaded_blas

ROWS = [
    {"start": "warm", "noise": "none"},
    {"start": "cold", "noise": "none"},
    {"start": "warm", "noise": "process"},
    {"start": "cold", "noise": "process"},
    {"start": "warm", "noise": "localisation"},
    {"start": "warm", "noise": "none", "compiled": True},
    {"start": "warm", "noise": "process", "compiled": True},
]


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--scenario", default=str(scn.DEFAULT_SCENARIO), help="a scenario TOML file")
    parser.add_argument("--record", action="store_true", help="time every method on recorded problems")
    parser.add_argument("--duration", type=float, default=20.0, help="--record: simulated s per loop")
    parser.add_argument("--noises", default="none,process,localisation", help="--record: noise kinds")
    add_set_argument(
        parser, "a scenario override for every loop (a TOML value), e.g. --set safety.separation_m=0.3"
    )
    args = parser.parse_args()
    if args.record:
        rows = [row for kind in args.noises.split(",") for row in record_and_compare(kind, args)]
        doc = {"bench": "ocp-record", "seed": args.seed, "set": dict(args.settings), "rows": rows}
        print(json.dumps(doc, indent=1))
        return
    out = []
    for row in ROWS:
        overrides = {
            "noise.kind": row["noise"],
            "seed": args.seed,
            "solver.compiled": row.get("compiled", False),
            **dict(args.settings),
        }
        scenario = scn.load(args.scenario, overrides)
        t0 = time.perf_counter()
        result = run_closed_loop(scenario, warm_start=row["start"] == "warm")
        wall = time.perf_counter() - t0
        for agent, samples in result.solve_s.items():
            ms = np.asarray(samples) * 1e3
            out.append(
                {
                    **row,
                    "agent": agent,
                    "role": "leader" if agent == scenario.leader else "follower",
                    "solves": len(samples),
                    "median_ms": float(np.median(ms)),
                    "p95_ms": float(np.percentile(ms, 95)),
                    "max_ms": float(ms.max()),
                    "iterations_median": float(np.median(result.iterations[agent])),
                    "iterations_max": int(np.max(result.iterations[agent])),
                    "failures": result.failures[agent],
                    "loop_wall_s": wall,
                }
            )
    print(
        json.dumps({"bench": "ocp", "machine": platform.machine(), "seed": args.seed, "rows": out}, indent=1)
    )


def record_and_compare(noise: str, args: argparse.Namespace) -> list[dict]:
    """One closed loop of ``noise`` flown by Ipopt, every agent's problems recorded; then
    each method on each recorded problem, interleaved."""
    overrides = {
        "noise.kind": noise,
        "seed": args.seed,
        "time.duration_s": args.duration,
        **dict(args.settings),
    }
    scenario = scn.load(args.scenario, overrides)
    controllers = {a: AgentController(scenario, a) for a in scenario.agents.ids}
    for c in controllers.values():
        c.ocp.record = []
    run_closed_loop(scenario, controllers=controllers)
    rows = []
    for agent, c in controllers.items():
        problems = c.ocp.record or []
        methods = _methods(c.ocp, scenario.solver)
        times = {m: [] for m in methods}
        first = {m: [] for m in methods}
        failed = dict.fromkeys(methods, 0)
        for problem in problems:
            for name, call in methods.items():  # interleaved: the same problem, one after another
                start = time.perf_counter()
                sol = call(**problem)
                times[name].append(time.perf_counter() - start)
                ok = bool(call.stats().get("success", False)) and np.all(np.isfinite(sol["x"]))
                failed[name] += not ok
                missing = np.full(scenario.layout.nu, np.nan)
                first[name].append(c.ocp.first_input_scaled(sol["x"]) if ok else missing)
        conditioning = _conditioning(c.ocp) if c.is_leader and c.ocp.plan.is_linear else {}
        reference = np.asarray(first.pop("reference"))
        ipopt_median = float(np.median(times["ipopt"]))
        for name in first:
            diff = np.abs(np.asarray(first[name]) - reference)
            ms = np.asarray(times[name]) * 1e3
            rows.append(
                {
                    "noise": noise,
                    "agent": agent,
                    "role": "leader" if c.is_leader else "follower",
                    "method": name,
                    "problems": len(problems),
                    "median_ms": float(np.median(ms)),
                    "p95_ms": float(np.percentile(ms, 95)),
                    "speedup_vs_ipopt": ipopt_median / float(np.median(times[name])),
                    "failures": failed[name],
                    "worst_first_input_of_bound": float(np.nanmax(diff)) if np.isfinite(diff).any() else None,
                    "first_input_of_bound_p99": float(np.nanpercentile(diff, 99))
                    if np.isfinite(diff).any()
                    else None,
                    "reference_failures": failed["reference"],
                    **conditioning,
                }
            )
            print(json.dumps(rows[-1]), file=sys.stderr)
    return rows


def _methods(ocp: AgentOCP, spec: scn.SolverSpec) -> dict[str, SolverCall | CondensedQP | GaussNewtonQP]:
    """Ipopt as configured, the role's fast method, and the tight reference, each its own
    solver of the OCP's problem (so that none warm-starts another)."""
    # sqp cannot keep the separation rows (common/scenario.py refuses it with them); on the
    # nonlinear model only the real-time iteration is fast
    if not ocp.plan.is_linear:
        fast: tuple[str, ...] = ("rti",)
    elif ocp.shape.leader:
        fast = ("piqp", "daqp")
    else:
        fast = ("gn",) if ocp.shape.n_others else ("sqp", "gn")
    n_dyn = ocp.params.layout.nx * (ocp.shape.horizon_steps + 1)
    return {
        "ipopt": SolverCall(ca.nlpsol("ipopt", "ipopt", ocp.problem_dict, ocp.ipopt_options)),
        **{
            m: fast_solver(m, ocp.problem_dict, spec, n_dyn, ocp.least_squares, leader=ocp.shape.leader)
            for m in fast
        },
        "reference": ocp.tight_reference(),
    }


def _conditioning(ocp: AgentOCP) -> dict[str, float]:
    """Condition numbers of the leader's Hessian: the sparse problem's (over its nonzero
    eigenvalues: states without a weight have none) and the condensed QP's."""
    problem = ocp.problem_dict
    hessian = ca.Function("h", [problem["x"], problem["p"]], [ca.hessian(problem["f"], problem["x"])[0]])
    sparse = np.linalg.eigvalsh(np.array(hessian(0, 0)))
    nonzero = np.abs(sparse[np.abs(sparse) > 1e-300])
    n_dyn = ocp.params.layout.nx * (ocp.shape.horizon_steps + 1)
    condensed = np.linalg.eigvalsh(CondensedQP(problem, n_dyn).hessian)
    return {
        "hessian_condition_sparse": float(nonzero.max() / nonzero.min()),
        "hessian_condition_condensed": float(condensed.max() / condensed.min()),
    }


if __name__ == "__main__":
    main()
