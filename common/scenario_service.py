"""The scenario over the bus: the plant serves the effective scenario, the others fetch it."""

from __future__ import annotations

import secrets
import threading
import time

import zenoh

from common import scenario as scn
from common import wire
from common.bus import Keys
from common.errors import PeerTimeout

FETCH_TIMEOUT_S = 60.0


def new_run_nonce() -> str:
    """A random identity for one flight of a run: every message of it carries it."""
    return secrets.token_hex(8)


def serve_scenario(session: zenoh.Session, keys: Keys, scenario: scn.Scenario, nonce: str) -> zenoh.Queryable:
    """Answer every query on ``formation/<run>/scenario`` with ``scenario`` and the flight's
    ``nonce``; undeclare when done."""
    body = wire.encode_document("scenario", {"scenario": scn.to_dict(scenario), "run_nonce": nonce})
    return session.declare_queryable(keys.scenario, lambda q: q.reply(keys.scenario, body))


def fetch_scenario(
    session: zenoh.Session, keys: Keys, stop: threading.Event, timeout_s: float = FETCH_TIMEOUT_S
) -> tuple[scn.Scenario, str]:
    """Ask the plant's queryable for the scenario and the flight's nonce, retrying until
    ``timeout_s`` (s).

    Raises PeerTimeout when no plant answers, ScenarioError when its answer is invalid.
    """
    deadline = time.monotonic() + timeout_s
    while not stop.is_set() and time.monotonic() < deadline:
        for reply in session.get(keys.scenario, timeout=1.0):
            if reply.ok is not None:
                body = wire.decode_document(reply.ok.payload.to_bytes(), "scenario")
                nonce = body.get("run_nonce")
                if not isinstance(nonce, str) or not isinstance(body.get("scenario"), dict):
                    raise scn.ScenarioError(
                        "scenario reply", "no scenario or run nonce in the plant's answer"
                    )
                return scn.from_dict(body["scenario"]), nonce
        time.sleep(0.1)
    raise PeerTimeout(f"no plant answered on {keys.scenario} within {timeout_s:.0f} s")
