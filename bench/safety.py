"""Separation over seeds: the least distance between any two agents (truth), with the
separation constraint and without it, for each noise kind.

Each configuration flies ``formation sim`` (bench/quality.py's flight) for the seeds
given and reports, as median [min, max] over the seeds: the least separation, the
leader's tracking RMSE and the worst pair's distance RMSE; and the seeds whose least
separation fell below ``safety.separation_m``.  Without the constraint is
``safety.separation_m = 0`` (no half-planes, no plans of non-neighbours).

Prints one JSON document to stdout.
Run: ``.venv/bin/python -m bench.safety [--jobs 2] [--seeds 0-39] [--noise both] [--set KEY=JSON]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from agents.run import parse_steps
from bench.quality import NOISE, band, fly, setting
from common import scenario as scn


def configurations(noise: list[str], sets: dict[str, Any]) -> list[dict[str, Any]]:
    """Per noise kind: the constraint off, then on (with ``sets`` applied to both)."""
    base = {"scenario": "paper", "estimator": "kalman", "plant": "linear"}
    out = []
    for kind in noise:
        out.append({**base, "noise": kind, "constraint": False, "set": {**sets, "safety.separation_m": 0.0}})
        out.append({**base, "noise": kind, "constraint": True, "set": dict(sets)})
    return out


def summarise(config: dict[str, Any], runs: list[dict[str, Any]], separation_m: float) -> dict[str, Any]:
    """One configuration's row: bands over its seeds."""
    return {
        "noise": config["noise"],
        "constraint": config["constraint"],
        "set": config["set"],
        "seeds": len(runs),
        "min_separation_m": band([r["min_separation_m"] for r in runs]),
        "seeds_below_separation": [r["seed"] for r in runs if r["min_separation_m"] < separation_m],
        "tracking_rmse_m": band([r["tracking_rmse_m"] for r in runs]),
        "worst_pair_rmse_m": band([max(r["pair_distance_rmse_m"].values()) for r in runs]),
        "solver_failures": int(sum(r["solver_failures"] for r in runs)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=parse_steps, default=frozenset(range(10)), help="e.g. 0-9 or 0-39")
    parser.add_argument("--noise", nargs="+", choices=NOISE, default=list(NOISE))
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (the machine has 2 cores)")
    parser.add_argument(
        "--set", type=setting, action="append", metavar="KEY=JSON", help="a scenario override for every run"
    )
    args = parser.parse_args(argv)
    sets = dict(args.set or [])
    separation_m = scn.load(overrides=sets).safety.separation_m
    configs = configurations(args.noise, sets)
    seeds = sorted(args.seeds)
    jobs = [(c, s) for c in configs for s in seeds]
    print(f"bench.safety: {len(configs)} configurations x {len(seeds)} seeds", file=sys.stderr)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        results = []
        for i, r in enumerate(pool.map(fly, *zip(*jobs, strict=True)), 1):
            results.append(r)
            if i % len(seeds) == 0:
                print(f"  {i}/{len(jobs)} runs", file=sys.stderr, flush=True)
    rows = [
        summarise(c, results[i * len(seeds) : (i + 1) * len(seeds)], separation_m)
        for i, c in enumerate(configs)
    ]
    print(json.dumps({"bench": "safety", "separation_m": separation_m, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
