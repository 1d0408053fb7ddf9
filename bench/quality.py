"""Closed-loop quality as bands over seeds: a noisy loop that saturates is judged by the
median and range over seeds, never by one seed.

Each configuration (scenario x noise kind x estimator x plant model) flies ``formation
sim`` for seeds 0-9 (``--seeds``) and reports, as median [min, max] over the seeds: the
leader's tracking RMSE, each pair's distance RMSE, the estimation error (RMS of the
agents' estimated position against the truth), the least separation of any two agents
(truth), and per configuration the largest |roll| (in space: roll or pitch),
the runaways (a seed whose tracking or any pair RMSE is over 0.5 m), the seeds where an
agent found another suspect (none is lying here: each is a false suspect), solver failures,
solve-time median / p95 and Ipopt iterations.  Estimator ``none`` flies the paper's raw
full-state reading (``sensors.set = "full_state"``): the only set it can fly.

Prints one JSON document to stdout and draws ``docs/quality.png`` (``--png``).
Run: ``.venv/bin/python -m bench.quality [--jobs 2] [--seeds 0-9] [--png docs/quality.png]``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from common import scenario as scn
from common.scenario_cli import add_set_argument
from mission.closed_loop import ClosedLoopResult, closed_loop_metrics, run_closed_loops
from runtime.blas import single_threaded_blas
from runtime.history import steps_arg

SCENARIOS = {
    "paper": scn.DEFAULT_SCENARIO,
    "attitude-bound": scn.DEFAULT_SCENARIO.parent / "attitude-bound.toml",
    "helix": scn.DEFAULT_SCENARIO.parent / "helix.toml",
}
DEFAULT_SCENARIOS = ("attitude-bound", "paper")
"""Flown when ``--scenarios`` is not given (the plane's: docs/results.md's table)."""
NOISE = ("none", "process", "localisation", "both")
ESTIMATORS = ("kalman", "ekf", "none")
DEFAULT_ESTIMATORS = ("kalman", "none")
PLANTS = ("linear", "nonlinear")
RUNAWAY_M = 0.5


def overrides(config: dict[str, Any], seed: int) -> dict[str, Any]:
    """The scenario overrides of one configuration and seed."""
    out: dict[str, Any] = {
        **config.get("set", {}),
        "noise.kind": config["noise"],
        "seed": seed,
        "estimator.kind": config["estimator"],
        "plant.model": config["plant"],
    }
    if config["estimator"] == "none":
        out["sensors.set"] = "full_state"
    return out


def fly_seeds(config: dict[str, Any], seeds: list[int]) -> list[dict[str, Any]]:
    """Seeds of one configuration, flown one after another by controllers built once
    (mission.closed_loop.run_closed_loops): each seed's figures."""
    scenarios = [scn.load(SCENARIOS[config["scenario"]], overrides(config, seed)) for seed in seeds]
    flown = run_closed_loops(scenarios)
    return [figures(s, seed, r) for s, seed, r in zip(scenarios, seeds, flown, strict=True)]


def figures(scenario: scn.Scenario, seed: int, result: ClosedLoopResult) -> dict[str, Any]:
    """One seed's flight: its figures."""
    doc = closed_loop_metrics(scenario, result, run=f"quality-{seed}")
    position, tilt = list(scenario.layout.position), list(scenario.layout.tilt)
    est_err = [
        result.estimates[a][:, position] - result.states[a][:-1, position] for a in scenario.agents.ids
    ]
    pos_err = np.concatenate(est_err)
    return {
        "seed": seed,
        "tracking_rmse_m": doc["tracking_rmse_m"],
        "pair_distance_rmse_m": doc["pair_distance_rmse_m"],
        "min_separation_m": doc["min_separation_m"],
        "estimation_rmse_m": float(np.sqrt(np.mean(np.sum(pos_err**2, axis=1)))),
        "max_abs_roll_rad": float(max(np.abs(s[:, tilt]).max() for s in result.states.values())),
        "solver_failures": int(sum(result.failures.values())),
        "suspects": {a: sorted(found) for a, found in result.suspects.items() if found},
        "solve_ms": [float(v * 1e3) for s in result.solve_s.values() for v in s],
        "iterations": [int(i) for s in result.iterations.values() for i in s],
    }


def fly_grid(
    bench: str,
    fly_seeds: Callable[[dict[str, Any], list[int]], list[dict[str, Any]]],
    configs: list,
    seeds: list[int],
    jobs: int,
) -> list[list[dict[str, Any]]]:
    """Every configuration for every seed on ``jobs`` worker processes, with progress on
    stderr; per configuration, its seeds' results in order.  Each worker is handed a run of
    one configuration's seeds (``jobs`` runs a configuration), which ``fly_seeds(config,
    seeds)`` flies in order: a single-process loop builds its controllers once a run."""
    runs = [(c, [int(s) for s in part]) for c in configs for part in np.array_split(seeds, jobs) if len(part)]
    total = len(configs) * len(seeds)
    print(f"{bench}: {len(configs)} configurations x {len(seeds)} seeds", file=sys.stderr)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        results: list[dict[str, Any]] = []
        for flown in pool.map(fly_seeds, *zip(*runs, strict=True)):
            results.extend(flown)
            print(f"  {len(results)}/{total} runs", file=sys.stderr, flush=True)
    return [results[i * len(seeds) : (i + 1) * len(seeds)] for i in range(len(configs))]


def band(values: list[float]) -> dict[str, float]:
    """median [min, max] of one figure over the seeds."""
    a = np.asarray(values, dtype=float)
    return {"median": float(np.median(a)), "min": float(a.min()), "max": float(a.max())}


def summarise(config: dict[str, str], runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One configuration's row: bands over its seeds."""
    pairs = sorted(runs[0]["pair_distance_rmse_m"])
    worst_pair = [max(r["pair_distance_rmse_m"].values()) for r in runs]
    runaway = [
        r["seed"]
        for r, w in zip(runs, worst_pair, strict=True)
        if r["tracking_rmse_m"] > RUNAWAY_M or w > RUNAWAY_M
    ]
    solve = np.concatenate([r["solve_ms"] for r in runs])
    return {
        **config,
        "seeds": [r["seed"] for r in runs],
        "tracking_rmse_m": band([r["tracking_rmse_m"] for r in runs]),
        "pair_distance_rmse_m": {p: band([r["pair_distance_rmse_m"][p] for r in runs]) for p in pairs},
        "estimation_rmse_m": band([r["estimation_rmse_m"] for r in runs]),
        "min_separation_m": band([r["min_separation_m"] for r in runs]),
        "max_abs_roll_rad": float(max(r["max_abs_roll_rad"] for r in runs)),
        "runaway_seeds": runaway,
        "suspect_seeds": [r["seed"] for r in runs if r["suspects"]],
        "solver_failures": int(sum(r["solver_failures"] for r in runs)),
        "solve_ms": {"median": float(np.median(solve)), "p95": float(np.percentile(solve, 95))},
        "iterations_median": float(np.median(np.concatenate([r["iterations"] for r in runs]))),
        "per_seed_tracking_rmse_m": [r["tracking_rmse_m"] for r in runs],
        "per_seed_min_separation_m": [r["min_separation_m"] for r in runs],
    }


def configurations(args: argparse.Namespace) -> list[dict[str, Any]]:
    keys = ("scenario", "noise", "estimator", "plant")
    grid = itertools.product(args.scenarios, args.noise, args.estimators, args.plants)
    extra = {"set": dict(args.settings)} if args.settings else {}
    return [{**dict(zip(keys, values, strict=True)), **extra} for values in grid]


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as the table of docs/results.md: median [min, max] over the seeds (m)."""

    def f(v: float) -> str:
        return f"{v:.4f}" if v >= 1e-3 else f"{v:.1e}"

    def b(x: dict[str, float]) -> str:
        return f"{f(x['median'])} [{f(x['min'])}, {f(x['max'])}]"

    head = (
        "| scenario | noise | estimator | plant | leader tracking | pairs (median) | estimate error |"
        " max abs roll [rad] | runaways | failures | solve median / p95 [ms] | iterations |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        pairs = ", ".join(f"{k} {f(v['median'])}" for k, v in r["pair_distance_rmse_m"].items())
        config = f"{r['scenario']} | {r['noise']} | {r['estimator']} | {r['plant']}"
        runaways = ", ".join(map(str, r["runaway_seeds"])) or "none"
        lines.append(
            f"| {config} | {b(r['tracking_rmse_m'])} | {pairs} | {f(r['estimation_rmse_m']['median'])} |"
            f" {r['max_abs_roll_rad']:.2f} | {runaways} | "
            f"{r['solver_failures']} | {r['solve_ms']['median']:.2f} / {r['solve_ms']['p95']:.2f} | "
            f"{r['iterations_median']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def draw(rows: list[dict[str, Any]], path: Path) -> None:
    """A box per configuration of the per-seed tracking RMSE (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(8, 0.45 * len(rows)), 5))
    data = [np.maximum(r["per_seed_tracking_rmse_m"], 1e-6) for r in rows]
    labels = [f"{r['scenario'][:5]} {r['noise'][:5]} {r['estimator'][:4]} {r['plant'][:3]}" for r in rows]
    ax.boxplot(data, whis=(0, 100))
    ax.set_xticks(range(1, len(rows) + 1), labels, rotation=75, fontsize=7)
    ax.set_yscale("log")
    ax.axhline(0.0836, color="tab:red", lw=0.8, ls="--", label="paper, noisy leader (0.0836 m)")
    ax.set_ylabel("leader tracking RMSE [m]")
    ax.set_title(
        "Closed-loop quality over seeds (python -m bench.quality): a box per configuration, whiskers min-max"
    )
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def save_figure(fig: Any, path: Path) -> None:
    """Lay out, write at the benches' resolution and close a matplotlib figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=steps_arg, default=frozenset(range(10)), help="e.g. 0-9 or 20-39")
    parser.add_argument("--scenarios", nargs="+", choices=sorted(SCENARIOS), default=list(DEFAULT_SCENARIOS))
    parser.add_argument("--noise", nargs="+", choices=NOISE, default=list(NOISE))
    parser.add_argument("--estimators", nargs="+", choices=ESTIMATORS, default=list(DEFAULT_ESTIMATORS))
    parser.add_argument("--plants", nargs="+", choices=PLANTS, default=list(PLANTS))
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (the machine has 2 cores)")
    add_set_argument(parser, "a scenario override for every run (a TOML value)")
    parser.add_argument("--table", type=Path, help="write the markdown table of docs/results.md here")
    parser.add_argument("--png", type=Path, help="draw the boxes to this file (docs/quality.png)")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")
    configs = configurations(args)
    flown = fly_grid("bench.quality", fly_seeds, configs, sorted(args.seeds), args.jobs)
    rows = [summarise(c, runs) for c, runs in zip(configs, flown, strict=True)]
    if args.png:
        draw(rows, args.png)
    if args.table:
        args.table.write_text(markdown(rows), encoding="utf-8")
    print(json.dumps({"bench": "quality", "runaway_m": RUNAWAY_M, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
