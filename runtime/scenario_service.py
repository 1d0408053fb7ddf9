"""The scenario over the bus: the plant serves the effective scenario, the others fetch it."""

from __future__ import annotations

import secrets
import threading
import time

import zenoh

from common import names
from common import scenario as scn
from common.errors import PeerTimeout
from runtime import wire
from runtime.bus import Keys

FETCH_TIMEOUT_S = 60.0
LEFT_GRACE_S = 10.0
"""A plant seen alive and gone this long (s) while a process waits for its scenario has
aborted its start (runtime.presence.START_GRACE_S, the same grace once it has answered)."""


def new_run_nonce() -> str:
    """A random identity for one flight of a run: every message of it carries it."""
    return secrets.token_hex(8)


def serve_scenario(session: zenoh.Session, keys: Keys, scenario: scn.Scenario, nonce: str) -> zenoh.Queryable:
    """Answer every query on ``formation/<run>/scenario`` with ``scenario`` and the flight's
    ``nonce``; undeclare when done."""
    reply = {"scenario": scn.to_dict(scenario), "run_nonce": nonce}
    body = wire.encode_document("scenario", reply, run=nonce)
    return session.declare_queryable(keys.scenario, lambda q: q.reply(keys.scenario, body))


def fetch_scenario(
    session: zenoh.Session,
    keys: Keys,
    stop: threading.Event,
    timeout_s: float = FETCH_TIMEOUT_S,
    left_grace_s: float = LEFT_GRACE_S,
) -> tuple[scn.Scenario, str]:
    """Ask the plant's queryable for the scenario and the flight's nonce, retrying until
    ``timeout_s`` (s), or until the plant, once seen alive, has been gone ``left_grace_s``
    (s: a plant that aborted its start before its answer got through a bad link).

    Raises PeerTimeout when no plant answers, ScenarioError when its answer is invalid.
    """
    deadline = time.monotonic() + timeout_s
    plant = _PlantSeen()
    sub = session.liveliness().declare_subscriber(keys.alive(names.PLANT), plant.sample, history=True)
    try:
        while not stop.is_set() and time.monotonic() < deadline:
            for reply in session.get(keys.scenario, timeout=1.0):
                if reply.ok is not None:
                    return _answer(reply.ok.payload.to_bytes())
            gone = plant.gone_for()
            if gone is not None and gone > left_grace_s:
                raise PeerTimeout(f"the plant left {gone:.0f} s ago without answering on {keys.scenario}")
            time.sleep(0.1)
    finally:
        sub.undeclare()
    raise PeerTimeout(f"no plant answered on {keys.scenario} within {timeout_s:.0f} s")


def _answer(payload: bytes) -> tuple[scn.Scenario, str]:
    body = wire.decode_document(payload, "scenario")
    nonce = body.get("run_nonce")
    if not isinstance(nonce, str) or not isinstance(body.get("scenario"), dict):
        raise scn.ScenarioError("scenario reply", "no scenario or run nonce in the plant's answer")
    return scn.from_dict(body["scenario"]), nonce


class _PlantSeen:
    """When the plant's liveliness went, if it was seen at all (Zenoh's thread writes)."""

    def __init__(self) -> None:
        self._gone_at: float | None = None

    def sample(self, sample: zenoh.Sample) -> None:
        self._gone_at = None if sample.kind == zenoh.SampleKind.PUT else time.monotonic()

    def gone_for(self) -> float | None:
        gone = self._gone_at
        return None if gone is None else time.monotonic() - gone
