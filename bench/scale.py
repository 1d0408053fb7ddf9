"""How the scheme scales with the number of agents: distributed over Zenoh (one OS process
per agent, lockstep) against the centralised baseline (one joint OCP, one process).

For N = 3, 5, 10, 20, 30, 50 in a wedge: time per step (median, p95), real-time factor,
per-agent solve time, bus overhead, CPU per step of each process (from their own logs: the
followers' median and max, the leader's, the plant's, the logger's), the steps scored and
the least separation, leader and formation RMSE (the joint baseline up to
``--centralised-up-to``, 30); plus "sequential" rows, the same agents' solves one after another in one
process, which show each agent's own solve time without N processes sharing the cores
(their sum over the core count is the distributed scheme's floor on this machine, and
their per-step maximum a deployment's critical solve, one computer per vehicle: the
"deployment" block prints that plus the bus's share of a step against the centralised
joint solve, and the N from which the distributed scheme wins).  ``--leader-method`` /
``--follower-method`` choose the solvers of the distributed processes and of the
sequential rows alike (the centralised baseline keeps its joint Ipopt).  The deployment
block adds to the slowest own solve the plan exchange over the bus, measured between two
processes that each have a core (bench/exchange.py, at the mission's dt); beside it,
labelled, the bus overhead of the smallest distributed mission, where every process
shares this machine's two cores.
Prints one JSON document and draws ``docs/scale.png``.
Run: ``.venv/bin/python -m bench.scale [--duration 10] [--sizes 3 5 10 20 50] [--exchange-rounds 400]
[--leader-method daqp --follower-method gn]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.exchange import measure
from common import scenario as scn
from common.plugins import FOLLOWER_METHODS, LEADER_METHODS
from common.scenario_cli import agent_ids
from mission.closed_loop import closed_loop_metrics, run_centralised, run_closed_loop
from mission.launcher import run_mission
from runtime.blas import single_threaded_blas
from runtime.lifecycle import CpuMeter

CORES = os.cpu_count() or 1


def _scenario(n: int, duration: float, methods: dict[str, str] | None = None) -> scn.Scenario:
    """The wedge of ``n`` (the triangle for 3); ``methods``: solver overrides
    (``solver.leader_method`` ...), Ipopt without."""
    return scn.load(
        overrides={
            "agents.ids": agent_ids(n),
            "formation.kind": "wedge" if n > 3 else "triangle",
            "noise.kind": "none",
            "time.duration_s": duration,
            **(methods or {}),
        }
    )


def distributed(
    n: int, duration: float, tmp: Path, methods: dict[str, str] | None = None, topology: str = "peer"
) -> dict:
    """One distributed mission of ``n`` agents, every process flying ``methods``, over the
    peer mesh or through a router (``topology``); a mission that writes no metrics is a row
    saying so, with each process's exit code."""
    methods = methods or {"solver.leader_method": "ipopt", "solver.follower_method": "ipopt"}
    sc = _scenario(n, duration, methods)
    flags = ("--scenario", str(scn.DEFAULT_SCENARIO), "--noise", "none", "--agents", str(n))
    flags += ("--formation", sc.formation.kind, "--duration", str(duration))
    flags += ("--leader-method", methods["solver.leader_method"])
    flags += ("--follower-method", methods["solver.follower_method"])
    codes, doc, total = run_mission(sc.agents.ids, flags, tmp, f"n{n}", topology=topology)
    if "solve_ms" not in doc:
        failed = {name: code for name, code in codes.items() if code != 0}
        return {"n": n, "mode": "distributed", "topology": topology, "exit_ok": False, "exit_codes": failed}
    solve_medians = [v["median"] for v in doc["solve_ms"].values() if v]
    cpu = CpuMeter.per_process(tmp / f"n{n}" / "logs")
    agents_cpu = [cpu[a] for a in sc.agents.ids if cpu.get(a) is not None]
    return {
        "n": n,
        "mode": "distributed",
        "topology": topology,
        "methods": methods,
        "exit_ok": all(c == 0 for c in codes.values()),
        "step_ms": doc["step_ms"],
        "real_time_factor": duration / doc["wall_s"],
        "solve_ms_median_per_agent": float(np.median(solve_medians)),
        "bus_overhead_ms": doc["bus_overhead_ms"],
        "tracking_rmse_m": doc["tracking_rmse_m"],
        "formation_rmse_max_m": max(doc["formation_rmse_m"].values()),
        "steps_scored": doc.get("steps_completed"),
        "steps": sc.time.steps,
        "min_separation_m": doc.get("min_separation_m"),
        "startup_s": total - doc["wall_s"],
        "cpu_ms_per_step": {
            "agent_mean": float(np.mean(agents_cpu)) if agents_cpu else None,
            "follower_median": _median_of([cpu.get(f) for f in sc.followers]),
            "follower_max": max((v for f in sc.followers if (v := cpu.get(f)) is not None), default=None),
            "leader": cpu.get(sc.leader),
            "plant": cpu.get("plant"),
            "logger": cpu.get("logger"),
            "all_processes": float(sum(v for v in cpu.values() if v is not None)),
        },
    }


def _median_of(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


def repeated(
    n: int,
    duration: float,
    tmp: Path,
    times: int,
    methods: dict[str, str] | None = None,
    topology: str = "peer",
) -> dict:
    """The distributed run ``times`` times: the row of the median real-time factor, with
    every run's factor and CPU per step beside it (the machine drifts between runs)."""
    runs = []
    for i in range(times):
        sub = tmp / f"r{i}"
        sub.mkdir(parents=True, exist_ok=True)
        runs.append(distributed(n, duration, sub, methods, topology))
    if not all(r["exit_ok"] for r in runs):
        return next(r for r in runs if not r["exit_ok"])
    runs.sort(key=lambda r: r["real_time_factor"])
    row = dict(runs[len(runs) // 2])
    row["real_time_factor_runs"] = [r["real_time_factor"] for r in runs]
    row["cpu_ms_per_step_runs"] = [r["cpu_ms_per_step"]["all_processes"] for r in runs]
    return row


def sequential(n: int, duration: float, methods: dict[str, str] | None = None) -> dict:
    """The distributed scheme's solves one after the other in one process (``formation
    sim``): each agent's own solve time without N processes time-sharing the cores, by
    ``methods`` (the scenario's solver overrides; Ipopt without)."""
    sc = _scenario(n, duration, methods)
    t0 = time.perf_counter()
    result = run_closed_loop(sc)
    wall = time.perf_counter() - t0
    doc = closed_loop_metrics(sc, result, run=f"seq-n{n}")
    solves = np.array([result.solve_s[a] for a in sc.agents.ids]) * 1e3  # (N, steps) ms
    per_step = solves.sum(axis=0)
    slowest = solves.max(axis=0)  # a deployment's critical solve: each agent on its own core
    follower_medians = [doc["solve_ms"][f]["median"] for f in sc.followers]
    return {
        "n": n,
        "mode": "sequential",
        "methods": methods or {"solver.leader_method": "ipopt", "solver.follower_method": "ipopt"},
        "exit_ok": not any(result.failures.values()),
        "step_ms": {"median": float(np.median(per_step)), "p95": float(np.percentile(per_step, 95))},
        "slowest_solve_ms": {"median": float(np.median(slowest)), "p95": float(np.percentile(slowest, 95))},
        "real_time_factor": duration / wall,
        "solve_ms_median_per_agent": float(np.median(follower_medians)),
        "solve_ms_median_leader": doc["solve_ms"][sc.leader]["median"],
        "max_neighbours": max(len(sc.formation_geometry().neighbours(f)) for f in sc.followers),
        "tracking_rmse_m": doc["tracking_rmse_m"],
        "formation_rmse_max_m": max(doc["formation_rmse_m"].values()),
    }


def centralised(n: int, duration: float) -> dict:
    sc = _scenario(n, duration)
    t0 = time.perf_counter()
    result = run_centralised(sc)
    wall = time.perf_counter() - t0
    doc = closed_loop_metrics(sc, result, run=f"central-n{n}")
    solve = doc["solve_ms"][sc.leader]
    return {
        "n": n,
        "mode": "centralised",
        "exit_ok": not any(result.failures.values()),
        "step_ms": solve,
        "real_time_factor": duration / wall,
        "solve_ms_median_per_agent": solve["median"],
        "tracking_rmse_m": doc["tracking_rmse_m"],
        "formation_rmse_max_m": max(doc["formation_rmse_m"].values()),
    }


def critical_path(rows: list[dict], exchange: dict | None = None) -> dict:
    """The per-step critical path a deployment has, one computer per vehicle: the slowest
    agent's own solve (the sequential rows: each solve timed alone) plus the plan exchange
    over the bus, one way, measured between two processes with a core each
    (bench/exchange.py, ``exchange``); against the centralised joint solve on one core.  A
    ratio below 1: the distributed scheme is faster per step.  Beside it, labelled, the
    same with the bus overhead of the smallest distributed mission instead (measurements
    out to the last control in, less the slowest solve, every process on this machine's
    cores): an upper bound that counts the cores' sharing as bus."""
    distributed_rows = sorted((r for r in rows if r["mode"] == "distributed"), key=lambda r: r["n"])
    shared_ms = distributed_rows[0]["bus_overhead_ms"]["median"] if distributed_rows else None
    exchange_ms = exchange["one_way_ms"]["median"] if exchange else None
    by_n = {}
    for seq in (r for r in rows if r["mode"] == "sequential"):
        central = next(c for c in rows if c["mode"] == "centralised" and c["n"] == seq["n"])
        solve_ms, central_ms = seq["slowest_solve_ms"]["median"], central["step_ms"]["median"]
        row = {"slowest_solve_ms": solve_ms, "centralised_ms": central_ms}
        if exchange_ms is not None:
            row |= {
                "plan_exchange_ms": exchange_ms,
                "critical_path_ms": solve_ms + exchange_ms,
                "distributed_over_centralised": (solve_ms + exchange_ms) / central_ms,
            }
        if shared_ms is not None:
            row |= {
                "shared_cores_bus_ms": shared_ms,
                "shared_cores_over_centralised": (solve_ms + shared_ms) / central_ms,
            }
        by_n[seq["n"]] = row

    def wins(key: str) -> int | None:
        return next((n for n, v in sorted(by_n.items()) if v.get(key, 1.0) < 1.0), None)

    return {
        "note": "plan exchange: bench/exchange.py, two processes with a core each, one way; "
        + (f"shared-cores bus: the N = {distributed_rows[0]['n']} mission" if distributed_rows else ""),
        "exchange": exchange,
        "by_n": by_n,
        "distributed_wins_from_n": wins("distributed_over_centralised"),
        "shared_cores_wins_from_n": wins("shared_cores_over_centralised"),
    }


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for mode, style in (("distributed", "o-"), ("centralised", "s--")):
        rs = [r for r in rows if r["mode"] == mode and r["exit_ok"]]
        ns = [r["n"] for r in rs]
        a1.plot(ns, [r["step_ms"]["median"] for r in rs], style, label=f"{mode}: time per step")
        a2.semilogy(ns, [r["formation_rmse_max_m"] for r in rs], style, label=f"{mode}: worst formation RMSE")
        a2.semilogy(ns, [r["tracking_rmse_m"] for r in rs], style, alpha=0.5, label=f"{mode}: leader RMSE")
    seq = [r for r in rows if r["mode"] == "sequential"]
    if seq:  # the distributed scheme's floor here: every agent's own solve, two cores, no bus
        floor = [r["step_ms"]["median"] / CORES for r in seq]
        a1.plot([r["n"] for r in seq], floor, "^:", color="grey", label=f"sum of solves / {CORES} cores")
    a1.axhline(50, color="k", ls=":", lw=1, label="dt = 50 ms (real time)")
    a1.set_xlabel("agents N")
    a1.set_ylabel("time per step, median [ms]")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    a2.set_xlabel("agents N")
    a2.set_ylabel("RMSE [m]")
    a2.legend(fontsize=7, loc="center right")
    a2.grid(alpha=0.3)
    fig.suptitle("Scaling of the wedge formation, nominal, 2-core machine")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--duration", type=float, default=10.0, help="mission length (s)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 5, 10, 20, 30, 50])
    parser.add_argument(
        "--router-from",
        type=int,
        default=30,
        help="the smallest N flown through a router instead of the peer mesh (at N = 50 the "
        "mesh's link state does not converge within the start timeout here)",
    )
    parser.add_argument(
        "--centralised-up-to",
        type=int,
        default=30,
        help="the largest N the joint baseline (and the deployment block) is solved for: "
        "beyond it one joint Ipopt solve takes seconds a step",
    )
    parser.add_argument("--plot", default="docs/scale.png")
    parser.add_argument(
        "--repeat", type=int, default=1, help="distributed runs per N (the row is the median one)"
    )
    parser.add_argument("--no-sequential", action="store_true", help="skip the one-process solve-time rows")
    parser.add_argument("--leader-method", default="ipopt", choices=LEADER_METHODS.names())
    parser.add_argument("--follower-method", default="ipopt", choices=FOLLOWER_METHODS.names())
    parser.add_argument(
        "--exchange-rounds", type=int, default=400, help="plan exchanges timed (bench/exchange.py); 0: none"
    )
    args = parser.parse_args()
    # the solves a deployment would fly: the processes' and the sequential rows'
    methods = {"solver.leader_method": args.leader_method, "solver.follower_method": args.follower_method}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            topology = "router" if n >= args.router_from else "peer"
            rows.append(repeated(n, args.duration, Path(tmp), args.repeat, methods, topology))
            if n <= args.centralised_up_to:
                rows.append(centralised(n, args.duration))
            if not args.no_sequential:
                rows.append(sequential(n, args.duration, methods))
    central_ns = {r["n"] for r in rows if r["mode"] == "centralised"}
    ratio = {
        r["n"]: next(c["step_ms"]["median"] for c in rows if c["mode"] == "centralised" and c["n"] == r["n"])
        / r["step_ms"]["median"]
        for r in rows
        if r["mode"] == "distributed" and r["n"] in central_ns and r["exit_ok"]
    }
    # at the mission's dt, as a deployment exchanges plans: each one starts from idle
    dt_ms = scn.load().time.dt_s * 1e3
    exchange = measure(args.exchange_rounds, dt_ms) if args.exchange_rounds > 0 else None
    deployment = critical_path([r for r in rows if r["n"] in central_ns and r["exit_ok"]], exchange)
    plot(rows, Path(args.plot))
    doc = {
        "bench": "scale",
        "duration_s": args.duration,
        "cores": CORES,
        "rows": rows,
        "everything_on_this_machine": {
            "note": f"all N + 2 processes sharing {CORES} cores: centralised step / distributed step",
            "centralised_over_distributed_step": ratio,
        },
        "deployment": deployment,
    }
    print(
        json.dumps(
            doc, indent=1, default=lambda o: dataclasses.asdict(o) if dataclasses.is_dataclass(o) else str(o)
        )
    )


if __name__ == "__main__":
    main()
