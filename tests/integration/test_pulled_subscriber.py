"""A subscriber read on its owner's thread (runtime/bus.py PulledSubscriber), over two real
Zenoh sessions on 127.0.0.1: every sample, in order, on the reading thread; a ring keeps
the newest."""

from __future__ import annotations

import threading
import time

import zenoh

from runtime.bus import PulledSubscriber
from tests.integration.conftest import session_pair

KEY = "formation/pulled-test/plan/f1"
PROBE = b"probe"


def _sent_only(bodies: list[bytes]) -> list[bytes]:
    """The bodies of the samples a test sent, the probes of its start left out (one may
    still come in after the subscriber was first heard from, on a busy machine)."""
    return [b for b in bodies if b != PROBE]


def _drain_until(pulled: PulledSubscriber, got: list, count: int, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(_sent_only([b for b, _ in got])) < count and time.monotonic() < deadline:
        pulled.drain()
        time.sleep(0.01)


def _publish_until_heard(sender: zenoh.Session, pulled: PulledSubscriber, got: list) -> None:
    """Matching takes a moment after the declaration: probe until the subscriber hears."""
    deadline = time.monotonic() + 10.0
    while not got and time.monotonic() < deadline:
        sender.put(KEY, PROBE)
        time.sleep(0.05)
        pulled.drain()
    assert got, "the subscriber never heard the sender"
    got.clear()


def test_every_sample_is_handed_over_in_order_on_the_draining_thread() -> None:
    got: list[tuple[bytes, str]] = []
    with session_pair() as (sender, receiver):
        pulled = PulledSubscriber.declare(
            receiver, KEY, lambda s: got.append((s.payload.to_bytes(), threading.current_thread().name))
        )
        _publish_until_heard(sender, pulled, got)
        sent = [f"plan {i}".encode() for i in range(200)]
        for body in sent:
            sender.put(KEY, body)
        _drain_until(pulled, got, len(sent))
        pulled.subscriber.undeclare()
    assert _sent_only([body for body, _ in got]) == sent
    assert {thread for _, thread in got} == {threading.current_thread().name}


def test_a_ring_keeps_the_newest_samples_and_never_holds_the_sender() -> None:
    got: list[bytes] = []
    with session_pair() as (sender, receiver):
        pulled = PulledSubscriber.declare(receiver, KEY, lambda s: got.append(s.payload.to_bytes()), keep=3)
        _publish_until_heard(sender, pulled, got)
        sent = [f"plan {i}".encode() for i in range(50)]
        for body in sent:
            sender.put(KEY, body)  # never held up by a ring nobody reads
        batches = []
        deadline = time.monotonic() + 10.0
        while sent[-1] not in got and time.monotonic() < deadline:
            time.sleep(0.2)  # not read meanwhile: the ring fills and drops its oldest
            batches.append(pulled.drain())
        pulled.subscriber.undeclare()
    kept = _sent_only(got)
    assert kept[-1] == sent[-1]
    assert max(batches) <= 3  # never more than the ring holds
    assert len(kept) < len(sent)  # the oldest were dropped, not queued
    assert kept == sorted(kept, key=sent.index)  # what is kept comes in order
