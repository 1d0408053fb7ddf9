"""Per-solve wall time of the agents' MPC problems over a closed-loop paper mission.

Rows: warm or cold start x noise kind, and warm starts on the compiled code path
(``solver.compiled``; the compile itself, once per problem shape, is not timed).
Prints one JSON document to stdout:
``{"rows": [{"start", "noise", "agent", "median_ms", "p95_ms", "max_ms", "iterations_median", ...}]}``.
Run: ``.venv/bin/python -m bench.ocp [--seed N]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from common import scenario as scn
from mission.closed_loop import run_closed_loop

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
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seed", type=int, default=2024)
    args = parser.parse_args()
    out = []
    for row in ROWS:
        overrides = {
            "noise.kind": row["noise"],
            "seed": args.seed,
            "solver.compiled": row.get("compiled", False),
        }
        scenario = scn.load(overrides=overrides)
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


if __name__ == "__main__":
    main()
