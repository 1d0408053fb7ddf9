"""Leader and formation RMSE of the distributed mission against the link loss p.

Each sender (plant: measurements; agents: controls and plans) loses a fraction p of its
messages (seeded) and delays the rest by ``--delay-ms``; the plant's step deadline is
short so a lost message costs one failsafe step, not seconds.  Prints one JSON document.
Run: ``.venv/bin/python -m bench.faults [--noise none] [--delay-ms 2] [--deadline 0.15]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from common import scenario as scn
from mission.launcher import run_mission
from runtime.blas import single_threaded_blas

LOSSES = (0.0, 0.05, 0.1, 0.2, 0.4)


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--noise", default="none")
    parser.add_argument("--delay-ms", type=float, default=2.0)
    parser.add_argument("--deadline", type=float, default=0.15, help="plant step deadline (s)")
    args = parser.parse_args()
    agents = scn.load().agents.ids
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for p in LOSSES:
            flags = ("--scenario", str(scn.DEFAULT_SCENARIO), "--noise", args.noise)
            flags += (
                "--drop",
                str(p),
                "--delay-ms",
                str(args.delay_ms),
                "--step-deadline",
                str(args.deadline),
            )
            codes, doc, total = run_mission(agents, flags, Path(tmp), f"p{p}")
            rows.append(
                {
                    "drop_probability": p,
                    "exit_codes": codes,
                    "steps_completed": doc.get("steps_completed"),
                    "tracking_rmse_m": doc.get("tracking_rmse_m"),
                    "formation_rmse_m": doc.get("formation_rmse_m"),
                    "deadline_misses": doc.get("deadline_misses"),
                    "wall_s": total,
                }
            )
    print(
        json.dumps(
            {"bench": "faults", "noise": args.noise, "delay_ms": args.delay_ms, "rows": rows}, indent=1
        )
    )


if __name__ == "__main__":
    main()
