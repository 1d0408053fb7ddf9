"""Where a mission's CPU goes, process by process and thread by thread: each process's
CPU a step split into its Python main thread, its other Python threads, Zenoh's reading
threads (``rx-*``: TLS, the link, and the subscriber callbacks that run on them; pulled
messages are read by the main thread), its
writing threads (``tx-*``) and Zenoh's others (``net-*``, ``acc-*``, ``app-*``).

It flies one lockstep mission over mutual TLS (a fresh PKI; ``--insecure``: plain TCP)
and reads every thread's CPU time from ``/proc`` twice in flight, ``--warmup`` s after
the start and ``--window`` s later; the steps flown in between come from the mission's
step rate (its steps over its wall time: lockstep keeps it steady).  The mission must
outlast both: at several times real time a long ``--duration`` is needed (the default
200 s of flight takes about 25 s here with the fast paths).

Prints one JSON document.  Run: ``.venv/bin/python -m bench.threads [--agents 3]
[--duration 200] [--leader-method daqp --follower-method gn] [--insecure]``; in space,
``--scenario scenarios/helix.toml --formation cone --noise localisation`` (an agent there
builds for about a second of CPU, twelve of them longer than the default ``--warmup``:
give ``--warmup 30 --window 20`` or the window reads their construction).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from common import scenario as scn
from common.plugins import FOLLOWER_METHODS, LEADER_METHODS
from common.scenario_cli import agent_ids
from mission.launcher import run_mission
from runtime.blas import single_threaded_blas
from runtime.pki import make_pki

TICKS_S = os.sysconf("SC_CLK_TCK")
KINDS = ("python main", "python other", "zenoh rx", "zenoh tx", "zenoh other")


@dataclass(frozen=True)
class ThreadTime:
    """One thread's CPU so far (s) and what kind of thread it is."""

    kind: str
    cpu_s: float


def kind_of(pid: int, tid: int, comm: str) -> str:
    """A thread's kind from its name: Zenoh names its runtime's threads (rx-0, tx-0 ...)."""
    if comm.startswith("rx-"):
        return "zenoh rx"
    if comm.startswith("tx-"):
        return "zenoh tx"
    if re.fullmatch(r"(net|acc|app|stats)-\d+", comm):
        return "zenoh other"
    return "python main" if tid == pid else "python other"


def threads_of(pid: int) -> dict[int, ThreadTime]:
    """Every thread of process ``pid`` now (an empty dict once it is gone)."""
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in map(int, tids):
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        utime, stime = int(fields[11]), int(fields[12])  # fields 14 and 15 of proc(5)
        out[tid] = ThreadTime(kind_of(pid, tid, comm), (utime + stime) / TICKS_S)
    return out


def mission_processes(run: str) -> dict[str, int]:
    """The pid of each process of the mission ``run`` (by its command line)."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        args = [a.decode(errors="replace") for a in argv if a]
        if "--run" not in args or args[args.index("--run") + 1 : args.index("--run") + 2] != [run]:
            continue
        if "agents.run" in args:
            found[args[args.index("--id") + 1]] = int(entry)
        elif "plant.run" in args:
            found["plant"] = int(entry)
        elif "recorder.logger" in args:
            found["logger"] = int(entry)
    return found


def by_kind(before: dict[int, ThreadTime], after: dict[int, ThreadTime]) -> dict[str, float]:
    """CPU (s) each kind of thread spent between two readings (threads born between count
    from zero; threads gone by the second reading are not counted)."""
    spent = dict.fromkeys(KINDS, 0.0)
    for tid, now in after.items():
        spent[now.kind] += now.cpu_s - (before[tid].cpu_s if tid in before else 0.0)
    return spent


def measure(
    n: int,
    duration: float,
    warmup_s: float,
    window_s: float,
    methods: tuple[str, ...],
    secure: bool = True,
    scenario: Path = scn.DEFAULT_SCENARIO,
    formation: str | None = None,
    noise: str = "none",
) -> dict:
    """Fly ``n`` agents of ``scenario`` in ``formation`` (default: a triangle for three,
    else a wedge) under ``noise`` and return the CPU a step of each process and kind of
    thread (ms)."""
    kind = formation or ("triangle" if n == 3 else "wedge")
    sc = scn.load(scenario, overrides={"agents.ids": agent_ids(n), "formation.kind": kind})
    flags = ("--scenario", str(scenario), "--noise", noise, "--agents", str(n))
    flags += ("--formation", sc.formation.kind, "--duration", str(duration), *methods)
    run = f"threads-{os.getpid()}"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        pki = str(out / "pki") if secure else None
        if pki is not None:
            make_pki(out / "pki", sc.agents.ids)
        result: dict = {}

        def fly() -> None:
            result["codes"], result["doc"], _ = run_mission(sc.agents.ids, flags, out, run, pki=pki)

        flight = threading.Thread(target=fly)
        flight.start()
        time.sleep(warmup_s)
        pids = mission_processes(run)
        first = {name: threads_of(pid) for name, pid in pids.items()}
        time.sleep(window_s)
        second = {name: threads_of(pid) for name, pid in pids.items()}
        flight.join()
        if "doc" not in result or not result["doc"].get("wall_s"):
            raise SystemExit("bench.threads: the mission did not fly to its end (see the error above)")
        ended = result["doc"]["wall_s"]
        rate = result["doc"]["steps"] / ended
    if not pids or any(not t for t in second.values()):
        raise SystemExit("bench.threads: the mission ended inside the window; give a longer --duration")
    steps = rate * window_s
    per_process = {
        name: {k: 1e3 * v / steps for k, v in by_kind(first[name], second[name]).items()} for name in pids
    }
    totals = {k: sum(p[k] for p in per_process.values()) for k in KINDS}
    return {
        "bench": "threads",
        "agents": n,
        "scenario": sc.name,
        "formation": kind,
        "noise": noise,
        "methods": list(methods),
        "transport": "mutual TLS" if secure else "plain TCP",
        "exit_codes": result["codes"],
        "steps_in_window": steps,
        "mission_wall_s": ended,
        "cpu_ms_per_step": per_process,
        "cpu_ms_per_step_by_kind": totals,
        "cpu_ms_per_step_all": sum(totals.values()),
    }


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--agents", type=int, default=3, help="leader, f1 .. f(N-1): a triangle, or a wedge")
    parser.add_argument("--duration", type=float, default=200.0, help="simulated flight (s)")
    parser.add_argument("--warmup", type=float, default=6.0, help="wall s before the first reading")
    parser.add_argument("--window", type=float, default=8.0, help="wall s between the readings")
    parser.add_argument(
        "--leader-method", default="ipopt", choices=LEADER_METHODS.names(), help="the leader's solver"
    )
    parser.add_argument(
        "--follower-method", default="ipopt", choices=FOLLOWER_METHODS.names(), help="the followers' solver"
    )
    parser.add_argument(
        "--insecure", action="store_true", help="plain TCP (default: mutual TLS, a fresh PKI)"
    )
    parser.add_argument("--scenario", type=Path, default=scn.DEFAULT_SCENARIO, help="scenario file (TOML)")
    parser.add_argument(
        "--formation", default=None, help="formation kind (default: a triangle for three, else a wedge)"
    )
    parser.add_argument("--noise", default="none", help="noise kind (default: none)")
    args = parser.parse_args()
    if args.agents < 2 or args.warmup <= 0 or args.window <= 0:
        parser.error("--agents must be at least 2, --warmup and --window positive")
    methods = ("--leader-method", args.leader_method, "--follower-method", args.follower_method)
    doc = measure(
        args.agents,
        args.duration,
        args.warmup,
        args.window,
        methods,
        secure=not args.insecure,
        scenario=args.scenario,
        formation=args.formation,
        noise=args.noise,
    )
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
