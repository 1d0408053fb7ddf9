"""What an insider's flood costs the mission: missions flown clean and with the attacker
program (lab/attacker.py) holding a copy of f2's certificate and flooding ``plan/f2`` as
fast as it can for the whole flight, alternated, over mutual TLS.

Prints one JSON document: per variant the step medians of each run, their median, the
ratio to the clean median, and each run's fail-safe ticks per agent.  Run:
``.venv/bin/python -m bench.flood [--runs 3] [--topology peer|router] [--duration 40]
[--realtime] [--fast] [--variants clean,ask-scenario,...]``.  The attack variants are
``random-id`` (the copy under a session id of its own: access control drops every put)
and ``bound-id`` (under f2's own bound id: no link while f2 is in the mesh),
both connecting 4 s after the mission's processes start;
``ask-scenario`` and ``ask-plans`` are query floods, 1,000 a second through the flight: a
viewer (the observer's certificate) asking the plant's ``scenario``, and a compromised agent
(``f3``: in the deployment, not flying, its own certificate and bound id) asking
``plans/leader``, both limited per source in Zenoh (runtime/query_limits.py);
``busy-core`` is a clean flight beside a busy loop that takes a core, as the flooder does:
what a real-time flight under the flood is to be compared with (``--realtime``: the plant
ticks on the wall clock, so a late control is a fail-safe tick; ``--fast``: the leader's
daqp and the followers' gn, which leave the mission the margin of the other core).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

from common import scenario as scn
from mission.launcher import ProcessSpec, run_mission
from runtime.blas import single_threaded_blas
from runtime.bus import endpoint
from runtime.pki import make_pki, session_id

VARIANTS = ("clean", "busy-core", "random-id", "bound-id", "ask-scenario", "ask-plans")
ASKER = "f3"
"""The compromised agent of ``ask-plans``: in the deployment (its certificate and id), not flying."""
BUSY_LOOP = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass"


def attacker(pki: Path, variant: str, run: str, seconds: float, report: Path):
    """The ``alongside`` of run_mission for one attack variant (None: clean)."""
    if variant == "clean":
        return None
    if variant == "busy-core":
        loop = (sys.executable, "-c", BUSY_LOOP.format(s=seconds))
        return lambda port: [ProcessSpec("busy-core", loop, background=True)]
    who = {"ask-scenario": "observer", "ask-plans": ASKER}.get(variant, "f2")
    own = pki / who  # the stolen directory: its certificate and key
    creds = ["--ca", str(own / "ca.pem"), "--cert", str(own / f"{who}.pem"), "--key", str(own / f"{who}.key")]
    if variant == "ask-scenario":
        attack = ("--ask", "scenario", "--rate", "1000")
    elif variant == "ask-plans":
        attack = ("--zid", session_id(own / f"{who}.pem"), "--ask", "plans/leader?step=1", "--rate", "1000")
    else:
        zid = session_id(own / "f2.pem") if variant == "bound-id" else "a77ac4e5"
        # once f2 is in the mesh: a copy under f2's id that came first would be f2 (and f2
        # locked out), which is the certificate's theft, not a flood beside it
        attack = ("--zid", zid, "--flood", "f2", "--after", "4")

    def specs(port: int) -> list[ProcessSpec]:
        argv = (sys.executable, "-m", "lab.attacker", endpoint("127.0.0.1", port), run, str(seconds))
        return [ProcessSpec("attacker", (*argv, str(report), *creds, *attack), background=True)]

    return specs


def _variants(text: str) -> tuple[str, ...]:
    chosen = tuple(v.strip() for v in text.split(",") if v.strip())
    unknown = [v for v in chosen if v not in VARIANTS]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"unknown variant(s) {unknown}: choose from {', '.join(VARIANTS)}")
    return chosen


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=3, help="missions per variant (alternated)")
    parser.add_argument("--topology", choices=("peer", "router"), default="peer")
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds a mission flies")
    parser.add_argument("--realtime", action="store_true", help="the plant ticks on the wall clock")
    parser.add_argument("--fast", action="store_true", help="the leader's daqp and the followers' gn")
    parser.add_argument(
        "--variants", type=_variants, default=VARIANTS, help=f"comma-separated, from {','.join(VARIANTS)}"
    )
    args = parser.parse_args()
    variants = args.variants
    flags = ("--scenario", str(scn.DEFAULT_SCENARIO), "--duration", str(args.duration))
    flags += ("--leader-method", "daqp", "--follower-method", "gn") if args.fast else ()
    failsafe: dict[str, list[dict]] = {v: [] for v in variants}
    scenario = scn.load()
    medians: dict[str, list[float]] = {v: [] for v in variants}
    attacks: dict[str, list[dict]] = {v: [] for v in variants if v != "clean"}
    with tempfile.TemporaryDirectory() as tmp:
        pki = Path(tmp) / "pki"
        make_pki(pki, (*scenario.agents.ids, ASKER))
        for i in range(args.runs):
            for variant in variants:
                run = f"flood-{variant}-{i}"
                report = Path(tmp) / f"{run}.json"
                codes, doc, _ = run_mission(
                    scenario.agents.ids,
                    flags,
                    Path(tmp),
                    run,
                    topology=args.topology,
                    realtime=args.realtime,
                    pki=str(pki),
                    alongside=attacker(pki, variant, run, 600.0, report),
                )
                if any(code != 0 for name, code in codes.items() if name not in ("attacker", "busy-core")):
                    raise SystemExit(f"{run}: a process failed: {codes}")
                medians[variant].append(doc["step_ms"]["median"])
                failsafe[variant].append(doc["failsafe_steps"])
                print(
                    f"{run}: step median {doc['step_ms']['median']:.1f} ms, "
                    f"fail-safe ticks {doc['failsafe_steps']}",
                    file=sys.stderr,
                )
                if report.exists():
                    attacks[variant].append(json.loads(report.read_text()))
    clean = statistics.median(medians["clean"]) if medians.get("clean") else float("nan")
    out = {
        "bench": "flood",
        "topology": args.topology,
        "duration_s": args.duration,
        "realtime": args.realtime,
        "fast": args.fast,
        "failsafe_steps": failsafe,
        "step_median_ms": {v: {"runs": m, "median": statistics.median(m)} for v, m in medians.items()},
        "ratio_to_clean": {v: statistics.median(medians[v]) / clean for v in variants if v != "clean"},
        "attacker": attacks,
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
