"""Admission: what a receiver lets in, and the count of what it did not.

:func:`receive` is what every subscriber does with a sample: decode it against the
receiver's :class:`~runtime.wire.messages.Expect`, admit it at most once and only near the
receiver's clock (:class:`StepWindow`), and count a refused one per reason
(:class:`RejectCounter`), which the process carries on past.
"""

from __future__ import annotations

import heapq
import logging
import math
import threading
import time
from collections.abc import Callable

from runtime.wire.codecs import WireError, unpack
from runtime.wire.messages import KINDS, Expect, Message, PlanBroadcast, Registry


class RejectCounter:
    """Counts dropped messages per reason and logs each reason at most once a second."""

    def __init__(self, log: logging.Logger, interval_s: float = 1.0) -> None:
        self._log = log
        self._interval = interval_s
        self._counts: dict[str, int] = {}
        self._last_log: dict[str, float] = {}
        self._lock = threading.Lock()

    def reject(self, where: str, error: WireError) -> None:
        key = f"{where}:{error.reason}"
        now = time.monotonic()
        with self._lock:
            self._counts[key] = self._counts.get(key, 0) + 1
            due = now - self._last_log.get(key, -math.inf) >= self._interval
            if due:
                self._last_log[key] = now
                count = self._counts[key]
        if due:
            self._log.warning("dropped message on %s (%s), %d so far", where, error, count)

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)


def position(step: int, prior: bool) -> tuple[int, int]:
    """Where a message stands in its sender's stream: (step, 0 for a prior plan else 1).
    A sender sends each position once."""
    return (step, 0 if prior else 1)


def order(msg: Message) -> tuple[int, int]:
    """:func:`position` of a message."""
    return position(msg.step, isinstance(msg, PlanBroadcast) and msg.prior)


class StepWindow:
    """Admits each (kind, agent) stream's message of a position (:func:`order`) once, the
    first to arrive, and only for steps near the receiver's own clock.

    ``clock()`` is the newest step the receiver knows the mission to be at (-1: none yet,
    then every step is admitted).  A message more than ``behind`` steps before it is
    ``out_of_window`` (late, or a replay), and so is one more than ``ahead`` steps after it
    (no genuine sender is ahead of the plant's clock by more than the latency between two
    of its messages); a second message of a position is a ``duplicate``.  So a flood of
    well-formed messages on one sender's key, past, present or future, keeps at most
    ``2 (behind + ahead + 1)`` positions per stream (prior and solved of each step) and
    never displaces a message admitted before it.  (A monotonic gate would not do: one
    forged message far ahead would shut out every genuine one until the mission caught up
    with it.)
    """

    def __init__(self, clock: Callable[[], int], behind: int, ahead: int) -> None:
        self._clock = clock
        self.behind, self.ahead = behind, ahead
        self._seen: dict[tuple[type, str], set[tuple[int, int]]] = {}
        self._oldest: dict[tuple[type, str], list[tuple[int, int]]] = {}  # a heap of each set
        self._lock = threading.Lock()

    def screen(self, cls: type, agent: str, pos: tuple[int, int]) -> str | None:
        """Why a message of ``cls`` from ``agent`` at ``pos`` would not be admitted (None: it
        would be, if valid); cheap, for before the payload is validated."""
        now = self._clock()
        if now >= 0 and not now - self.behind <= pos[0] <= now + self.ahead:
            return "out_of_window"
        with self._lock:
            return "duplicate" if pos in self._seen.get((cls, agent), ()) else None

    def admit(self, msg: Message) -> str | None:
        """None if ``msg`` (valid) is admitted and its position taken, else the reason not."""
        pos = order(msg)
        refused = self.screen(type(msg), getattr(msg, "agent", ""), pos)
        if refused is not None:
            return refused
        stream = (type(msg), getattr(msg, "agent", ""))
        with self._lock:
            seen = self._seen.setdefault(stream, set())
            if pos in seen:  # taken by another thread since screen()
                return "duplicate"
            seen.add(pos)
            oldest = self._oldest.setdefault(stream, [])
            heapq.heappush(oldest, pos)
            while len(seen) > 2 * (self.behind + self.ahead + 1):  # two positions a step
                seen.discard(heapq.heappop(oldest))  # outside the window once the clock runs
        return None


def receive(
    payload: bytes,
    cls: type,
    expect: Expect,
    rejects: RejectCounter,
    key_agent: str | None = None,
    gate: StepWindow | None = None,
    registry: Registry = KINDS,
) -> Message | None:
    """What every subscriber does with a sample: decode and validate it and, with ``gate``,
    admit it only once and near the receiver's clock; a rejected payload is counted under
    its kind's name and gives None."""
    name = registry.of(cls).name
    try:
        raw = unpack(payload)
        kind = registry.check_header(raw, cls, expect)  # another flight's: wrong_run, whatever its step
        # a flood of well-formed copies costs little: refused before validating the rest
        step = raw.get("step")
        if gate is not None and isinstance(step, int) and key_agent is not None:
            early = gate.screen(cls, key_agent, position(step, raw.get("prior") is True))
            if early is not None:
                raise WireError(early, str(step))
        msg = registry.decode_fields(raw, kind, expect, key_agent)
    except WireError as exc:
        rejects.reject(name, exc)
        return None
    refused = gate.admit(msg) if gate is not None else None
    if refused is not None:
        rejects.reject(name, WireError(refused, str(msg.step)))
        return None
    return msg
