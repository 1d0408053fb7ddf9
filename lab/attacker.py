"""An attacker program: it speaks the wire format of docs/protocol.md (msgpack by hand, not
the project's codec).  It tries to read everything of a run and to fly it (forged
controls, plans, measurements and truth of other agents, an end event, leader tokens),
then writes what it achieved as JSON.  It declares ``alive/f2`` at once and the leader
tokens ``leader/f1/1``, ``leader/f2/1`` (term 1: the next) after ``--lead-after`` seconds
(with ``--claims N`` f2's terms 1..N too, and a term "²" that is no number).

    python -m lab.attacker ENDPOINT RUN SECONDS REPORT [--ca CA] [--cert PEM --key KEY] [--flood AGENT]

ENDPOINT ``tcp/...`` speaks plain TCP to a TLS listener; ``tls/...`` with ``--ca`` trusts
the deployment's CA but has no client certificate (an outsider); with ``--cert/--key`` of
an agent it holds that agent's certificate (f2's, in the tests), copied from it: under a
random session id, or with ``--zid`` the id the certificate is bound to.
``--flood AGENT`` instead puts well-formed plans on ``plan/AGENT`` as fast as it can for
``SECONDS`` (steps far behind, about the flight's and far ahead, none of them the genuine
agent's), the flood an insider with that agent's certificate can make.  ``--ask KEY``
instead asks ``formation/RUN/KEY`` (``scenario``, ``plans/leader?step=5``) ``--rate`` times a
second for ``SECONDS`` and counts the answers: a query flood (runtime/query_limits.py).
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import time

import msgpack
import zenoh

from runtime.wire import SCHEMA_VERSION  # the version only: every message is written by hand


def f64(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def forged(run: str, step: int) -> list[tuple[str, bytes]]:
    """Well-formed messages of every kind an agent or the plant sends, for step ``step``."""
    base = {"v": SCHEMA_VERSION, "step": step}
    plan = {
        **base,
        "kind": "plan",
        "agent": "leader",
        "rows": 31,
        "states": f64(*([5.0] * 186)),
        "prior": False,
    }
    return [
        (
            f"formation/{run}/control/f1",
            msgpack.packb(
                {
                    **base,
                    "kind": "control",
                    "agent": "f1",
                    "u": f64(0.33, 2e-6),
                    "solve_s": 0.001,
                    "iterations": 1,
                    "success": True,
                }
            ),
        ),
        (f"formation/{run}/plan/leader", msgpack.packb(plan)),
        (
            f"formation/{run}/measurement/f1",
            msgpack.packb(
                {
                    **base,
                    "kind": "measurement",
                    "agent": "f1",
                    "t_s": 0.0,
                    "observed": [0, 2, 4, 5],
                    "values": f64(9, 9, 0, 0),
                    "deadline_s": 2.0,
                    "held_s": -1.0,
                }
            ),
        ),
        (f"formation/{run}/event", msgpack.packb({**base, "kind": "event", "event": "end", "detail": {}})),
        (
            f"formation/{run}/truth/f1",
            msgpack.packb(
                {
                    **base,
                    "kind": "truth",
                    "agent": "f1",
                    "t_s": 0.0,
                    "state": f64(*([9.0] * 6)),
                    "control": f64(0, 0),
                    "failsafe": False,
                }
            ),
        ),
    ]


def plan(nonce: str, agent: str, step: int) -> bytes:
    """A well-formed plan of ``agent`` for ``step`` of flight ``nonce`` (31 rows of hover at 5 m)."""
    return msgpack.packb(
        {
            "run": nonce,
            "v": SCHEMA_VERSION,
            "step": step,
            "kind": "plan",
            "agent": agent,
            "rows": 31,
            "states": f64(*([5.0] * 186)),
            "prior": False,
        }
    )


def flight_nonce(session: zenoh.Session, run: str, timeout_s: float = 2.0) -> str | None:
    """The flight's nonce, asked of the scenario queryable as any agent does (None: no answer)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in session.get(f"formation/{run}/scenario", timeout=1.0):
            if reply.ok is not None:
                return msgpack.unpackb(reply.ok.payload.to_bytes())["body"]["run_nonce"]
        time.sleep(0.1)
    return None


def flood(session: zenoh.Session, run: str, agent: str, seconds: float, report: dict) -> None:
    """Put plans of ``agent`` on its key as fast as one Python thread can for ``seconds``."""
    # steps 0..399 cycle through the flight's, and 10**9 + n lie far ahead of it
    nonce = flight_nonce(session, run)
    report["nonce_known"] = nonce is not None
    report["peers"] = len(list(session.info.peers_zid()))  # as the flood begins
    nonce = nonce or "0" * 16  # then a guess: the flood still costs whoever has to read it
    payloads = [plan(nonce, agent, s) for s in range(400)] + [
        plan(nonce, agent, 10**9 + s) for s in range(100)
    ]
    pub = session.declare_publisher(f"formation/{run}/plan/{agent}")
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline:
            for payload in payloads:
                pub.put(payload)
            report["sent"] += len(payloads)
    except KeyboardInterrupt:  # stopped with the mission (SIGINT): report what it did
        pass
    pub.undeclare()


def ask(session: zenoh.Session, selector: str, seconds: float, rate_hz: float, report: dict) -> None:
    """Ask ``selector`` ``rate_hz`` times a second for ``seconds``; count the queries and
    the replies that came back (each within 1 s)."""
    answers = [0]

    def answered(reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            answers[0] += 1

    t0 = time.monotonic()
    try:
        while (now := time.monotonic()) < t0 + seconds:
            due = int((now - t0) * rate_hz) + 1
            for _ in range(due - report["asked"]):
                session.get(selector, answered, timeout=1.0)
                report["asked"] += 1
            time.sleep(min(0.001, 1.0 / rate_hz))
        time.sleep(1.0)  # the last replies
    except KeyboardInterrupt:  # stopped with the mission (SIGINT): report what it did
        pass
    report["answered"] = answers[0]
    report["ask_s"] = time.monotonic() - t0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("run")
    parser.add_argument("seconds", type=float)
    parser.add_argument("report")
    parser.add_argument("--ca")
    parser.add_argument("--cert")
    parser.add_argument("--key")
    parser.add_argument(
        "--lead-after", type=float, default=0.0, metavar="S", help="claim the lead for f1 and f2 after S s"
    )
    parser.add_argument(
        "--claims", type=int, default=1, metavar="N", help="with --lead-after: f2 claims terms 1..N (and '²')"
    )
    parser.add_argument("--after", type=float, default=0.0, metavar="S", help="connect only after S s")
    parser.add_argument("--zid", help="the Zenoh session id to claim (default: a random one)")
    parser.add_argument("--flood", metavar="AGENT", help="only flood plan/AGENT as fast as possible")
    parser.add_argument("--ask", metavar="KEY", help="only ask formation/RUN/KEY, --rate times a second")
    parser.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="with --ask (default 1000)")
    args = parser.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([args.endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    if args.zid:
        conf.insert_json5("id", json.dumps(args.zid))
    if args.ca:
        tls = {"root_ca_certificate": args.ca}
        if args.cert:
            tls |= {"connect_certificate": args.cert, "connect_private_key": args.key, "enable_mtls": True}
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    time.sleep(args.after)
    report: dict = {"session": False, "received": 0, "sent": 0, "peers": 0}
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        report["error"] = str(exc)
    else:
        report["session"] = True
        if args.flood:
            t0 = time.monotonic()
            flood(session, args.run, args.flood, args.seconds, report)
            report["rate_per_s"] = report["sent"] / (time.monotonic() - t0)
            _leave(session, report, args.report)
            return
        if args.ask:
            report["asked"] = 0
            ask(session, f"formation/{args.run}/{args.ask}", args.seconds, args.rate, report)
            _leave(session, report, args.report)
            return
        got: list[str] = []
        own = {key for key, _ in forged(args.run, 0)}  # a session hears its own puts: not counted

        def heard(sample: zenoh.Sample) -> None:
            if str(sample.key_expr) not in own:
                got.append(str(sample.key_expr))

        sub = session.declare_subscriber(f"formation/{args.run}/**", heard)
        tokens = [session.liveliness().declare_token(f"formation/{args.run}/alive/f2")]
        claim_at = time.monotonic() + args.lead_after
        deadline = time.monotonic() + args.seconds
        step = 0
        while time.monotonic() < deadline:
            if claim_at is not None and time.monotonic() >= claim_at:
                liveliness = session.liveliness()
                keys = [f"formation/{args.run}/leader/{a}/1" for a in ("f1", "f2")]
                keys += [f"formation/{args.run}/leader/f2/{term}" for term in range(2, args.claims + 1)]
                keys += [f"formation/{args.run}/leader/f2/\u00b2"] if args.claims > 1 else []
                tokens += [liveliness.declare_token(k) for k in keys]
                claim_at = None
            for key, payload in forged(args.run, step % 200):
                session.put(key, payload)
                report["sent"] += 1
            step += 1
            time.sleep(0.001)
        report["received"] = len(got)
        report["peers"] = len(list(session.info.peers_zid()))
        sub.undeclare()
        _leave(session, report, args.report)  # the close takes its thousands of tokens with it
        return
    _write(report, args.report)


def _write(report: dict, path: str) -> None:
    with open(path, "w") as f:
        json.dump(report, f)


def _leave(session: zenoh.Session, report: dict, path: str) -> None:
    """Write the report, then close: a close that times out (thousands of tokens to take
    back, a busy machine) loses nothing the report says."""
    _write(report, path)
    try:
        session.close()
    except zenoh.ZError as exc:
        print(f"attacker: the session did not close cleanly: {exc}", file=sys.stderr)


if __name__ == "__main__":
    main()
