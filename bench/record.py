"""Whether the logger records every message flown, at scale and on a busy machine.

Flies the distributed mission (every process its own, mutual TLS, lockstep) ``--runs``
times alone and as many times beside a busy loop taking one core, alternated, and reports
per run what the logger's metrics say of its record: steps completed and scored, missing
truth samples, and the messages each sender put against those recorded, by kind
(``lost_messages``: nothing, on a whole record).

Prints one JSON document.  Run: ``.venv/bin/python -m bench.record [--agents 10]
[--formation wedge] [--runs 3] [--leader-method daqp --follower-method gn]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from common.plugins import FOLLOWER_METHODS, LEADER_METHODS
from common.scenario_cli import agent_ids
from mission.launcher import ProcessSpec, run_mission
from runtime.blas import single_threaded_blas
from runtime.pki import make_pki

BUSY_LOOP = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass"


def _busy(seconds: float):
    loop = (sys.executable, "-c", BUSY_LOOP.format(s=seconds))
    return lambda port: [ProcessSpec("busy-core", loop, background=True)]


def _row(doc: dict, busy: bool, run: int) -> dict:
    lost = doc.get("lost_messages", {})
    return {
        "run": run,
        "busy_core": busy,
        "steps_completed": doc.get("steps_completed"),
        "steps_scored": doc.get("steps_scored"),
        "missing_truth": sum((doc.get("missing_truth") or {}).values()),
        "lost_messages": lost,
        "lost_total": sum(n for by in lost.values() for n in by.values()),
        "recorded_total": sum(m["recorded"] for by in doc.get("messages", {}).values() for m in by.values()),
        "failsafe_steps": sum((doc.get("failsafe_steps") or {}).values()),
        "step_ms_median": (doc.get("step_ms") or {}).get("median"),
    }


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--agents", type=int, default=10, help="how many agents fly")
    parser.add_argument("--formation", default="wedge", help="formation kind (common/formation.py)")
    parser.add_argument("--runs", type=int, default=3, help="missions alone and beside a busy core, each")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds a mission flies")
    parser.add_argument("--leader-method", choices=LEADER_METHODS.names(), default="ipopt")
    parser.add_argument("--follower-method", choices=FOLLOWER_METHODS.names(), default="ipopt")
    parser.add_argument("--busy-s", type=float, default=900.0, help="how long a busy loop may run (s)")
    args = parser.parse_args()
    agents = tuple(agent_ids(args.agents))
    flags = ("--agents", str(args.agents), "--formation", args.formation, "--duration", str(args.duration))
    flags += ("--leader-method", args.leader_method, "--follower-method", args.follower_method)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        pki = Path(tmp) / "pki"
        make_pki(pki, agents)
        for i in range(args.runs):
            for busy in (False, True):
                run = f"record-{i}-{'busy' if busy else 'alone'}"
                codes, doc, wall = run_mission(
                    agents,
                    flags,
                    Path(tmp),
                    run,
                    pki=str(pki),
                    timeout_s=1800.0,
                    alongside=_busy(args.busy_s) if busy else None,
                )
                ok = all(c == 0 for n, c in codes.items() if n != "busy-core")
                row = _row(doc, busy, i) | {"codes_ok": ok}
                row["wall_s"] = round(wall, 1)
                print(json.dumps(row), file=sys.stderr)
                rows.append(row)
    out = {"bench": "record", "agents": args.agents, "formation": args.formation, "flags": flags}
    out["runs"] = rows
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
