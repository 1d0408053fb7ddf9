"""Separation over seeds: the least distance between any two agents (truth), with the
separation constraint and without it, for each noise kind.

Each configuration (scenario x noise kind, the constraint off and on) flies ``formation
sim`` for the seeds given and reports, as median [min, max] over the seeds: the least
separation, the leader's tracking RMSE and the worst pair's distance RMSE; and the seeds
whose least separation fell below ``safety.separation_m``.  Without the constraint is
``safety.separation_m = 0`` (no half-planes, no plans of non-neighbours), with it 0.3 m
(or what ``--set safety.separation_m=...`` says).  A scenario with
``formation.changes`` (swap) also reports, per change, how long after it every pair's
distance error, as an RMS over a sliding 1 s window, is back under 0.07 m for good
(``recovery_s``; the flight's end when it never is); one with obstacles (pillar) the least
clearance of any agent from an obstacle's edge.

Prints one JSON document to stdout.
Run: ``.venv/bin/python -m bench.safety [--jobs 2] [--seeds 0-39] [--noise both] [--set KEY=VALUE]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from agents.run import parse_steps
from bench.quality import NOISE, SCENARIOS, band, fly_grid
from common import scenario as scn
from common.model import POSITION
from common.scenario_cli import setting
from mission.closed_loop import closed_loop_metrics, run_closed_loop

SCENARIOS = {
    **SCENARIOS,
    "swap": scn.DEFAULT_SCENARIO.parent / "swap.toml",
    "pillar": scn.DEFAULT_SCENARIO.parent / "pillar.toml",
}
RECOVERED_M = 0.07
"""A pair is back in formation once its distance error's sliding RMS is under this (m)."""
WINDOW_S = 1.0


def recovery_s(scenario: scn.Scenario, states: dict[str, np.ndarray], at_s: float) -> float:
    """How long after ``at_s`` every edge's distance error (the formation in effect after it),
    as a sliding ``WINDOW_S`` RMS, stays under RECOVERED_M to the end (s)."""
    dt = scenario.time.dt_s
    geometry = scenario.formation_geometry(None, at_s)
    pos = {a: s[1:, list(POSITION)] for a, s in states.items()}
    err = np.array([np.linalg.norm(pos[e.a] - pos[e.b], axis=1) - e.distance_m for e in geometry.edges])
    width = max(round(WINDOW_S / dt), 1)
    kernel = np.ones(width) / width
    rms = np.sqrt(np.array([np.convolve(e * e, kernel, mode="full")[: e.size] for e in err])).max(axis=0)
    start = round(at_s / dt)
    bad = np.flatnonzero(rms[start:] >= RECOVERED_M)
    last_bad = start + (bad[-1] + 1 if bad.size else 0)
    return float((last_bad - start) * dt)


def fly(config: dict[str, Any], seed: int) -> dict[str, Any]:
    """One seed of one configuration: its figures."""
    overrides = {**config["set"], "noise.kind": config["noise"], "seed": seed}
    scenario = scn.load(SCENARIOS[config["scenario"]], overrides)
    result = run_closed_loop(scenario)
    doc = closed_loop_metrics(scenario, result, run=f"safety-{seed}")
    return {
        "seed": seed,
        "min_separation_m": doc["min_separation_m"],
        "tracking_rmse_m": doc["tracking_rmse_m"],
        "pair_distance_rmse_m": doc["pair_distance_rmse_m"],
        "solver_failures": int(sum(result.failures.values())),
        "suspects": sum(len(found) for found in doc["suspects"].values()),
        "recovery_s": [recovery_s(scenario, result.states, c.at_s) for c in scenario.formation.changes],
        "obstacle_clearance_m": min(doc.get("obstacle_clearance_m", {}).values(), default=float("nan")),
    }


def configurations(scenarios: list[str], noise: list[str], sets: dict[str, Any]) -> list[dict[str, Any]]:
    """Per scenario and noise kind: the constraint off, then on (``sets`` applied to both)."""
    out = []
    for name in scenarios:
        for kind in noise:
            off = {**sets, "safety.separation_m": 0.0}
            out.append({"scenario": name, "noise": kind, "constraint": False, "set": off})
            on = {"safety.separation_m": 0.3, **sets}
            out.append({"scenario": name, "noise": kind, "constraint": True, "set": on})
    return out


def summarise(config: dict[str, Any], runs: list[dict[str, Any]], separation_m: float) -> dict[str, Any]:
    """One configuration's row: bands over its seeds."""
    recovery = [r["recovery_s"] for r in runs]
    return {
        "scenario": config["scenario"],
        "noise": config["noise"],
        "constraint": config["constraint"],
        "set": config["set"],
        "seeds": len(runs),
        "min_separation_m": band([r["min_separation_m"] for r in runs]),
        "seeds_below_separation": [r["seed"] for r in runs if r["min_separation_m"] < separation_m],
        "tracking_rmse_m": band([r["tracking_rmse_m"] for r in runs]),
        "worst_pair_rmse_m": band([max(r["pair_distance_rmse_m"].values()) for r in runs]),
        "solver_failures": int(sum(r["solver_failures"] for r in runs)),
        "suspects": int(sum(r["suspects"] for r in runs)),
        "recovery_s": [band([rec[i] for rec in recovery]) for i in range(len(recovery[0]))] if runs else [],
        "obstacle_clearance_m": band([r["obstacle_clearance_m"] for r in runs]),
        "per_seed_min_separation_m": [r["min_separation_m"] for r in runs],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=parse_steps, default=frozenset(range(10)), help="e.g. 0-9 or 0-39")
    parser.add_argument("--scenarios", nargs="+", choices=sorted(SCENARIOS), default=["paper"])
    parser.add_argument("--noise", nargs="+", choices=NOISE, default=list(NOISE))
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (the machine has 2 cores)")
    parser.add_argument(
        "--set",
        type=setting,
        action="append",
        metavar="KEY=VALUE",
        help="a scenario override for every run (a TOML value)",
    )
    args = parser.parse_args(argv)
    sets = dict(args.set or [])
    separation_m = float(sets.get("safety.separation_m", 0.3))
    configs = configurations(args.scenarios, args.noise, sets)
    flown = fly_grid("bench.safety", fly, configs, sorted(args.seeds), args.jobs)
    rows = [summarise(c, runs, separation_m) for c, runs in zip(configs, flown, strict=True)]
    print(json.dumps({"bench": "safety", "separation_m": separation_m, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
