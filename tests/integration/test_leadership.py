"""The leadership in band (agents/leadership.py ``heard``), over real Zenoh sessions on
127.0.0.1: a leader whose successor's claim token never reached it steps down once a
quorum of the live agents' plans say they follow that claim, and no lone voice moves it."""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator

import zenoh

from agents.leadership import Leadership
from mission.launcher import free_port
from runtime.bus import BusConfig, Keys, endpoint, open_session
from runtime.presence import Presence

SUCCESSION = ("leader", "f1", "f2")


@contextlib.contextmanager
def _leader_with_followers() -> Iterator[tuple[Leadership, zenoh.Session, Keys]]:
    """The leader's Leadership on one session, f1's and f2's liveliness on another."""
    port = free_port()
    keys = Keys("inband")
    with (
        open_session(BusConfig(listen=(endpoint("127.0.0.1", port, False),))) as mine,
        open_session(BusConfig(connect=(endpoint("127.0.0.1", port, False),))) as theirs,
    ):
        tokens = [theirs.liveliness().declare_token(keys.alive(a)) for a in ("f1", "f2")]
        presence = Presence(mine, keys)
        assert presence.wait_for({"f1", "f2"}, timeout_s=10)
        lead = Leadership(mine, keys, "leader", SUCCESSION, presence, logging.getLogger("test"))
        lead.settle()
        try:
            yield lead, theirs, keys
        finally:
            lead.close()
            presence.undeclare()
            for t in tokens:
                t.undeclare()


def _claims_become(session: zenoh.Session, keys: Keys, expected: set[str], timeout_s: float = 5.0) -> bool:
    """Whether the claims alive, as another session sees them, become ``expected``."""
    deadline = time.monotonic() + timeout_s
    while True:
        alive = {str(r.ok.key_expr) for r in session.liveliness().get(keys.leaders, timeout=1.0) if r.ok}
        if alive == expected or time.monotonic() > deadline:
            return alive == expected
        time.sleep(0.05)


def test_a_quorum_following_a_later_claim_in_band_makes_the_leader_step_down() -> None:
    with _leader_with_followers() as (lead, theirs, keys):
        assert lead.current() == "leader"
        assert _claims_become(theirs, keys, {f"{keys.prefix}/leader/leader/0"})
        lead.heard("f1", (1, "f1"))  # the claimant alone: one of three is no quorum
        assert lead.current() == "leader"
        lead.heard("f2", (1, "f1"))  # f1 and f2: two of three
        assert (lead.claim().term, lead.current()) == (1, "f1")
        assert _claims_become(theirs, keys, set())  # its own claim withdrawn


def test_no_lone_voice_nor_an_older_claim_nor_a_stranger_moves_it() -> None:
    with _leader_with_followers() as (lead, _theirs, _keys):
        lead.heard("f2", (9, "f2"))  # a compromised f2 claiming for itself, alone
        lead.heard("f1", (0, "f1"))  # no better than the leader's own term 0
        lead.heard("f1", (0, "f2"))
        lead.heard("f3", (9, "f2"))  # not an agent of the deployment
        lead.heard("f1", None)
        assert (lead.claim().term, lead.current()) == (0, "leader")
        lead.heard("f1", (2, "f2"))
        lead.heard("f2", (3, "f1"))  # each says the other leads: neither claimant says so itself
        assert (lead.claim().term, lead.current()) == (0, "leader")
        lead.heard("f1", (9, "f2"))
        lead.heard("f2", (9, "f2"))  # f1 and f2, the claimant, follow f2 for term 9: a quorum
        assert (lead.claim().term, lead.current()) == (9, "f2")
