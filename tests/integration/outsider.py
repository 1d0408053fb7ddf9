"""An attacker program: it speaks the wire format of docs/protocol.md (msgpack by hand, not
the project's codec).  It tries to read everything of a run and to fly it (forged
controls, plans, measurements and truth of other agents, an end event, leader tokens),
then writes what it achieved as JSON.

    python tests/integration/outsider.py ENDPOINT RUN SECONDS REPORT [--ca CA] [--cert PEM --key KEY]

ENDPOINT ``tcp/...`` speaks plain TCP to a TLS listener; ``tls/...`` with ``--ca`` trusts
the deployment's CA but has no client certificate (an outsider); with ``--cert/--key`` of
an agent it is an insider holding that agent's certificate (f2's, in the tests).
"""

from __future__ import annotations

import argparse
import json
import struct
import time

import msgpack
import zenoh


def f64(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def forged(run: str, step: int) -> list[tuple[str, bytes]]:
    """Well-formed messages of every kind an agent or the plant sends, for step ``step``."""
    base = {"v": 2, "step": step}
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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("run")
    parser.add_argument("seconds", type=float)
    parser.add_argument("report")
    parser.add_argument("--ca")
    parser.add_argument("--cert")
    parser.add_argument("--key")
    args = parser.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([args.endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    if args.ca:
        tls = {"root_ca_certificate": args.ca}
        if args.cert:
            tls |= {"connect_certificate": args.cert, "connect_private_key": args.key, "enable_mtls": True}
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    report: dict = {"session": False, "received": 0, "sent": 0, "peers": 0}
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        report["error"] = str(exc)
    else:
        report["session"] = True
        got: list[str] = []
        own = {key for key, _ in forged(args.run, 0)}  # a session hears its own puts: not counted

        def heard(sample: zenoh.Sample) -> None:
            if str(sample.key_expr) not in own:
                got.append(str(sample.key_expr))

        sub = session.declare_subscriber(f"formation/{args.run}/**", heard)
        tokens = [
            session.liveliness().declare_token(f"formation/{args.run}/leader/{a}") for a in ("f1", "f2")
        ]
        deadline = time.monotonic() + args.seconds
        step = 0
        while time.monotonic() < deadline:
            for key, payload in forged(args.run, step % 200):
                session.put(key, payload)
                report["sent"] += 1
            step += 1
            time.sleep(0.001)
        report["received"] = len(got)
        report["peers"] = len(list(session.info.peers_zid()))
        for token in tokens:
            token.undeclare()
        sub.undeclare()
        session.close()
    with open(args.report, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    main()
