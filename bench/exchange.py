"""The plan exchange a deployment has: an agent's plan to a neighbour and the neighbour's
plan back, over the real bus (mutual TLS with a fresh PKI, access control, the wire codec
and the agents' receive path), between two processes that each have a core of their own,
as two vehicles' computers would (this machine has two cores and nothing else runs).

The leader's process puts a real plan (31 rows) on ``plan/leader`` every ``--period-ms``
(the mission's dt by default, so each exchange starts from idle as in flight); f1's
process decodes and validates it as an agent does (``wire.receive`` on Zenoh's thread,
then its main thread wakes), encodes its own plan and puts it on ``plan/f1``; the leader
decodes that and stops the clock.  The round trip is two plan exchanges, one each way;
``one_way_ms`` is half of it.  ``decode_ms`` is one plan's decode and validation alone
(what each further neighbour adds to a receiver's CPU).

Prints one JSON document.  Run: ``.venv/bin/python -m bench.exchange [--rounds 400]
[--period-ms 50]``.  bench/scale.py adds ``one_way_ms`` to the slowest solve for a
deployment's critical path.
"""

from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import tempfile
import threading
import time
import timeit
from pathlib import Path

import numpy as np

from common.timing import timing_summary
from mission.launcher import free_port
from runtime import wire
from runtime.blas import single_threaded_blas
from runtime.bus import BusConfig, Keys, direct, endpoint, open_session
from runtime.pki import Credentials, make_pki

AGENTS = ("leader", "f1", "f2")
ROWS = 31  # the paper's horizon, N + 1 rows
RUN = "exchange"
LOG = logging.getLogger("bench.exchange")
EXPECT = wire.Expect(agents=frozenset(AGENTS), plan_rows=ROWS, run=RUN)


def _plan(agent: str, step: int) -> wire.PlanBroadcast:
    states = np.linspace(0.0, 1.0, ROWS * 6).reshape(ROWS, 6) + step
    return wire.PlanBroadcast(agent, step, states, False)


def _bus(pki: Path, identity: str, *, listen: str = "", connect: str = "") -> BusConfig:
    creds = Credentials.of(identity, pki)
    return BusConfig(
        mode="peer",
        listen=(listen,) if listen else (),
        connect=(connect,) if connect else (),
        run=RUN,
        tls=creds,
    )


def echo(pki: Path, port: int, seconds: float) -> None:
    """f1's side: answer every plan of the leader with a plan of its own, for ``seconds``."""
    keys, rejects = Keys(RUN), wire.RejectCounter(LOG)
    arrived: list[wire.PlanBroadcast] = []
    ready = threading.Condition()

    def on_plan(sample) -> None:
        msg = wire.receive(sample.payload.to_bytes(), wire.PlanBroadcast, EXPECT, rejects, "leader")
        if msg is not None:
            with ready:
                arrived.append(msg)
                ready.notify()

    with open_session(_bus(pki, "f1", connect=endpoint("127.0.0.1", port))) as session:
        pub = session.declare_publisher(keys.of(wire.PlanBroadcast, "f1"))
        session.declare_subscriber(keys.of(wire.PlanBroadcast, "leader"), direct(on_plan))
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            with ready:
                if not ready.wait_for(lambda: arrived, timeout=0.5):
                    continue
                msg = arrived.pop()
            pub.put(wire.encode(_plan("f1", msg.step), RUN))


def ping(pki: Path, port: int, rounds: int, period_s: float, child: subprocess.Popen) -> dict:
    """The leader's side: ``rounds`` exchanges, one every ``period_s``; their round trips."""
    keys, rejects = Keys(RUN), wire.RejectCounter(LOG)
    got: dict[int, float] = {}
    answered = threading.Condition()

    def on_plan(sample) -> None:
        msg = wire.receive(sample.payload.to_bytes(), wire.PlanBroadcast, EXPECT, rejects, "f1")
        if msg is not None:
            with answered:
                got[msg.step] = time.perf_counter()
                answered.notify()

    rtt, lost = [], 0
    with open_session(_bus(pki, "leader", listen=endpoint("127.0.0.1", port))) as session:
        pub = session.declare_publisher(keys.of(wire.PlanBroadcast, "leader"))
        session.declare_subscriber(keys.of(wire.PlanBroadcast, "f1"), direct(on_plan))
        _wait_for_echo(pub, got, answered, child)
        for k in range(1, rounds + 1):
            time.sleep(period_s)
            start = time.perf_counter()
            pub.put(wire.encode(_plan("leader", k), RUN))
            with answered:
                if answered.wait_for(lambda k=k: k in got, timeout=2.0):
                    rtt.append(got[k] - start)
                else:
                    lost += 1
    rtt_s = np.asarray(rtt)
    return {
        "rounds": rounds,
        "lost": lost,
        "round_trip_ms": timing_summary(rtt_s),
        "one_way_ms": timing_summary(rtt_s / 2.0),
        "rejected": rejects.counts(),
    }


def _wait_for_echo(
    pub, got: dict[int, float], answered: threading.Condition, child: subprocess.Popen
) -> None:
    """Put step-0 plans until f1 answers one (its session is up and subscribed)."""
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and child.poll() is None:
        pub.put(wire.encode(_plan("leader", 0), RUN))
        with answered:
            if answered.wait_for(lambda: 0 in got, timeout=0.2):
                return
    raise SystemExit(f"bench.exchange: f1's process never answered (exit code {child.poll()})")


def decode_ms() -> float:
    """One plan's decode and validation, alone (ms)."""
    payload, rejects = wire.encode(_plan("f1", 3), RUN), wire.RejectCounter(LOG)
    n = 2000
    total = timeit.timeit(lambda: wire.receive(payload, wire.PlanBroadcast, EXPECT, rejects, "f1"), number=n)
    return total / n * 1e3


def measure(rounds: int, period_ms: float) -> dict:
    """The exchange with a fresh PKI; f1's process is stopped whatever happens."""
    with tempfile.TemporaryDirectory() as tmp:
        pki = Path(tmp) / "pki"
        make_pki(pki, AGENTS)
        port = free_port()
        seconds = 30.0 + rounds * (period_ms / 1e3 + 0.01) + 10.0
        cmd = [sys.executable, "-m", "bench.exchange", "--echo", str(pki), str(port), str(seconds)]
        child = subprocess.Popen(cmd)
        try:
            doc = ping(pki, port, rounds, period_ms / 1e3, child)
        finally:
            child.kill()
            child.wait()
    return {"bench": "exchange", "period_ms": period_ms, **doc, "decode_ms": decode_ms()}


def main() -> None:
    single_threaded_blas()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=400, help="exchanges to time")
    parser.add_argument("--period-ms", type=float, default=50.0, help="between exchanges (ms)")
    parser.add_argument("--echo", nargs=3, metavar=("PKI", "PORT", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.echo:
        pki, port, seconds = args.echo
        echo(Path(pki), int(port), float(seconds))
        return
    if args.rounds < 1 or args.period_ms < 0:
        parser.error("--rounds must be at least 1 and --period-ms not negative")
    print(json.dumps(measure(args.rounds, args.period_ms), indent=1))


if __name__ == "__main__":
    main()
