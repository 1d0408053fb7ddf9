"""The liveliness mirror over two real Zenoh sessions on 127.0.0.1: the subscriber's deltas,
and the ask that repairs the ones it lost (runtime/liveliness.py)."""

from __future__ import annotations

import threading
import time

from mission.launcher import free_port
from runtime.bus import BusConfig, endpoint, open_session
from runtime.liveliness import MISSES_TO_DROP, LiveSet, _Answer
from tests.integration.conftest import session_pair

PREFIX = "formation/mirror-test/alive"


class _Changes:
    def __init__(self) -> None:
        self.seen: list[tuple[str, bool]] = []
        self.cond = threading.Condition()

    def __call__(self, key: str, alive: bool) -> None:
        with self.cond:
            self.seen.append((key, alive))
            self.cond.notify_all()

    def wait_for(self, change: tuple[str, bool], times: int = 1, timeout_s: float = 10.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: self.seen.count(change) >= times, timeout=timeout_s)


def test_the_subscriber_delivers_each_change_once_and_in_order() -> None:
    with session_pair() as (a, b):
        changes = _Changes()
        mirror = LiveSet(a, f"{PREFIX}/*", changes, period_s=0)
        try:
            token = b.liveliness().declare_token(f"{PREFIX}/f1")
            assert changes.wait_for((f"{PREFIX}/f1", True))
            assert mirror.resync()  # nothing lost: the ask changes nothing
            token.undeclare()
            assert changes.wait_for((f"{PREFIX}/f1", False))
            assert changes.seen == [(f"{PREFIX}/f1", True), (f"{PREFIX}/f1", False)]
            assert mirror.repaired == 0
        finally:
            mirror.close()


def test_the_ask_finds_a_token_whose_arrival_was_lost() -> None:
    with session_pair() as (a, b):
        changes = _Changes()
        mirror = LiveSet(a, f"{PREFIX}/*", changes, period_s=0)
        token = b.liveliness().declare_token(f"{PREFIX}/f1")
        try:
            assert changes.wait_for((f"{PREFIX}/f1", True))
            mirror._apply(f"{PREFIX}/f1", False)  # as if its arrival had never come
            assert mirror.resync()
            assert changes.seen[-1] == (f"{PREFIX}/f1", True) and mirror.repaired == 1
        finally:
            token.undeclare()
            mirror.close()


def test_a_token_whose_going_was_lost_is_dropped_after_two_complete_asks_not_one() -> None:
    with session_pair() as (a, _b):
        changes = _Changes()
        mirror = LiveSet(a, f"{PREFIX}/*", changes, period_s=0)
        try:
            ghost = f"{PREFIX}/ghost"
            mirror._apply(ghost, True)  # as if its going had never come
            for _ in range(MISSES_TO_DROP - 1):
                assert mirror.resync()
                assert changes.seen[-1] == (ghost, True)
            assert mirror.resync()
            assert changes.seen[-1] == (ghost, False) and mirror.repaired == 1
        finally:
            mirror.close()


def test_the_background_ask_repairs_within_its_period_and_stops_on_close() -> None:
    with session_pair() as (a, b):
        changes = _Changes()
        mirror = LiveSet(a, f"{PREFIX}/*", changes, period_s=0.2)
        token = b.liveliness().declare_token(f"{PREFIX}/f2")
        try:
            assert changes.wait_for((f"{PREFIX}/f2", True))
            mirror._apply(f"{PREFIX}/f2", False)
            assert changes.wait_for((f"{PREFIX}/f2", True), times=2)
            assert mirror.repaired == 1
        finally:
            mirror.close()
        token.undeclare()
        time.sleep(0.5)  # no callback after close: the token's going is not delivered
        assert changes.seen[-1] == (f"{PREFIX}/f2", True)


def test_a_transport_opening_makes_the_mirror_ask_long_before_its_period() -> None:
    port = free_port()
    hub = BusConfig(listen=(endpoint("127.0.0.1", port, False),))
    peer = BusConfig(connect=(endpoint("127.0.0.1", port, False),))
    with open_session(hub) as a, open_session(peer) as b:
        changes = _Changes()
        mirror = LiveSet(a, f"{PREFIX}/*", changes, period_s=600.0)
        token = b.liveliness().declare_token(f"{PREFIX}/f2")
        try:
            assert changes.wait_for((f"{PREFIX}/f2", True))
            mirror._apply(f"{PREFIX}/f2", False)  # a change lost
            assert mirror.repaired == 0
            with open_session(peer):  # a third session: a transport opens at a
                assert changes.wait_for((f"{PREFIX}/f2", True), times=2, timeout_s=5.0)
            assert mirror.repaired == 1
        finally:
            mirror.close()
            token.undeclare()


def test_an_answer_older_than_a_change_heard_does_not_undo_it() -> None:
    """The race seen in the lab: an answer asked for before the leader's token went, applied
    after its going was heard, must not bring it back (nor count it as missed)."""
    with session_pair() as (a, b):
        changes = _Changes()
        mirror = LiveSet(a, f"{PREFIX}/*", changes, period_s=0)
        try:
            key = f"{PREFIX}/leader"
            token = b.liveliness().declare_token(key)
            assert changes.wait_for((key, True))
            asked_at = time.monotonic()  # the question, then the going
            token.undeclare()
            assert changes.wait_for((key, False))
            done = threading.Event()
            mirror._events.put((_Answer(f"{PREFIX}/*", frozenset({key}), True, asked_at), done))
            assert done.wait(5)
            assert changes.seen == [(key, True), (key, False)] and mirror.repaired == 0
        finally:
            mirror.close()


def test_an_ask_within_a_scope_takes_nothing_away_outside_it() -> None:
    with session_pair() as (a, _b):
        changes = _Changes()
        mirror = LiveSet(a, f"{PREFIX}/**", changes, period_s=0)
        try:
            inside, outside = f"{PREFIX}/leader/f1/3", f"{PREFIX}/leader/f2/9"
            mirror._apply(inside, True)
            mirror._apply(outside, True)  # both as if their going had never come
            for _ in range(MISSES_TO_DROP):
                assert mirror.resync(f"{PREFIX}/leader/*/3")
            assert changes.seen[-1] == (inside, False)
            assert (outside, False) not in changes.seen
        finally:
            mirror.close()
