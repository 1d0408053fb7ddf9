"""The paper mission in lockstep across real processes: wall time, real-time factor,
per-step time split into solve and bus overhead, start-up time.

Prints one JSON document.  Run: ``.venv/bin/python -m bench.mission [--topology peer|router]
[--noise none|process|localisation|both] [--realtime] [--insecure] [--viewer]
[--leader-method daqp] [--follower-method gn]``.

``cpu_ms_per_step``: each process's CPU (all its threads) over the steps it flew, from its
log; the logger's in flight only, not its writing of the files after the end.  On this
2-core machine the step is about their sum over two (docs/results.md, "Where a mission's
CPU goes").

``--viewer``: the logger serves the live view (``--live``) and a Foxglove WebSocket client
(``python -m recorder.viewer``) watches the whole mission: its wall time against a run
without is what the view costs.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from common import scenario as scn
from common.plugins import FOLLOWER_METHODS, LEADER_METHODS
from mission.launcher import run_mission
from runtime.blas import single_threaded_blas
from runtime.lifecycle import CpuMeter
from runtime.pki import make_pki


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--topology", choices=("peer", "router"), default="peer")
    parser.add_argument("--noise", default="none")
    parser.add_argument("--realtime", action="store_true")
    parser.add_argument(
        "--insecure", action="store_true", help="plain TCP (default: mutual TLS, a fresh PKI)"
    )
    parser.add_argument("--viewer", action="store_true", help="with the live view and a viewer watching")
    parser.add_argument("--leader-method", choices=LEADER_METHODS.names(), default="ipopt")
    parser.add_argument("--follower-method", choices=FOLLOWER_METHODS.names(), default="ipopt")
    args = parser.parse_args()
    scenario = scn.load(overrides={"noise.kind": args.noise})
    methods = ("--leader-method", args.leader_method, "--follower-method", args.follower_method)
    with tempfile.TemporaryDirectory() as tmp:
        pki = None
        if not args.insecure:
            pki = Path(tmp) / "pki"
            make_pki(pki, scenario.agents.ids)
        codes, doc, total = run_mission(
            scenario.agents.ids,
            ("--scenario", str(scn.DEFAULT_SCENARIO), "--noise", args.noise, *methods),
            Path(tmp),
            "bench",
            topology=args.topology,
            realtime=args.realtime,
            pki=None if pki is None else str(pki),
            live=args.viewer,
        )
        cpu = CpuMeter.per_process(Path(tmp) / "bench" / "logs")
    wall = doc["wall_s"]
    print(
        json.dumps(
            {
                "bench": "mission",
                "topology": args.topology,
                "noise": args.noise,
                "realtime": args.realtime,
                "transport": "tcp (insecure)" if args.insecure else "mutual TLS",
                "viewer": args.viewer,
                "methods": {"leader": args.leader_method, "follower": args.follower_method},
                "exit_codes": codes,
                "steps": doc["steps"],
                "mission_wall_s": wall,
                "real_time_factor": scenario.time.duration_s / wall,
                "startup_s": total - wall,
                "step_ms": doc["step_ms"],
                "bus_overhead_ms": doc["bus_overhead_ms"],
                "solve_ms": doc["solve_ms"],
                "cpu_ms_per_step": cpu,
                "cpu_ms_per_step_all": sum(v for v in cpu.values() if v is not None),
                "deadline_misses": doc["deadline_misses"],
                "tracking_rmse_m": doc["tracking_rmse_m"],
                "formation_rmse_m": doc["formation_rmse_m"],
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
