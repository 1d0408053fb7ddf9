"""What a sender put, kept so the recorder can ask again for what did not reach it.

Zenoh drops a put whose link is congested (its default for data): a logger that falls
behind, reading twenty agents' plans on a shared machine, loses a few steps of one agent's
messages while the plant, which read them, flew every one.  So every sender keeps what it
put for the flight (the last :data:`HISTORY_STEPS` steps of each stream) and answers for
it on ``formation/<run>/history/<kind>/<source>?steps=45-47,111``; the logger asks, once
the flight has ended and its record has stopped growing, for the steps it is missing, and
takes each answer through the same checks as the broadcast it stands for (run nonce, key,
each position once: runtime/receiver.py).  What no one could answer stays counted as lost
(``lost_messages``), never silent.

Kept: the plant's ``truth`` and ``measurement`` of each agent, an agent's ``control``,
``estimate`` and solved ``plan``, by step.  A plan asked for on a neighbour's behalf stays
``plans/<agent>`` (agents/run.py), which is part of the control loop; this is the record's.
"""

from __future__ import annotations

import argparse
import threading
from collections.abc import Callable, Iterable

import zenoh

HISTORY_STEPS = 6000
"""Steps kept per stream (5 min of flight at 20 Hz): a long flight's early gaps stay lost, counted."""
MAX_ASKED = 10_000
"""At most this many steps in one question (a longer one is refused whole)."""


class SentHistory:
    """Payloads put, by (kind, source) and step; thread-safe (Zenoh's queryable threads read it)."""

    def __init__(self, keep_steps: int = HISTORY_STEPS) -> None:
        self.keep_steps = keep_steps
        self._streams: dict[tuple[str, str], dict[int, bytes]] = {}
        self._lock = threading.Lock()

    def keep(self, kind: str, source: str, step: int, payload: bytes) -> None:
        """``payload`` was put as ``source``'s ``kind`` of ``step``; the stream's oldest step
        beyond :attr:`keep_steps` is let go (steps come in order, so one at a time)."""
        with self._lock:
            stream = self._streams.setdefault((kind, source), {})
            stream[step] = payload
            stream.pop(step - self.keep_steps, None)

    def keeping(
        self, kind: str, source: str, step: int, put: Callable[[bytes], None]
    ) -> Callable[[bytes], None]:
        """``put``, keeping each payload it puts (so a message a simulated lossy link never
        put is not kept either: it was never sent)."""

        def kept(payload: bytes) -> None:
            put(payload)
            self.keep(kind, source, step, payload)

        return kept

    def payloads(self, kind: str, source: str, steps: Iterable[int]) -> list[bytes]:
        """What is held of ``steps`` (those not held are skipped)."""
        with self._lock:
            stream = self._streams.get((kind, source), {})
            return [stream[s] for s in steps if s in stream]

    def answer(self, query: zenoh.Query, kind: str) -> None:
        """Reply to a question on ``history/<kind>/<source>`` with each step held of those
        asked (the source read from the key: one queryable may answer for ``history/truth/*``)."""
        source = str(query.key_expr).rsplit("/", 1)[-1]
        steps = parse_steps(query.parameters.get("steps") or "")
        for payload in self.payloads(kind, source, steps):
            query.reply(query.key_expr, payload)


def parse_steps(text: str) -> list[int]:
    """``"45-47,111"`` -> [45, 46, 47, 111]; anything else (not ASCII digits, a reversed
    range, more than :data:`MAX_ASKED` steps) -> [] (a question no one answers)."""
    steps: list[int] = []
    for part in text.split(","):
        first, dash, last = part.partition("-")
        if not (_digits(first) and (not dash or _digits(last))):
            return []
        lo, hi = int(first), int(last) if dash else int(first)
        if hi < lo or len(steps) + hi - lo + 1 > MAX_ASKED:
            return []
        steps.extend(range(lo, hi + 1))
    return steps


def steps_arg(text: str) -> frozenset[int]:
    """The steps of a command-line flag (``--fail-solves 50-52,80``), as :func:`parse_steps`
    reads them; anything else is one line for argparse."""
    steps = parse_steps(text)
    if not steps:
        raise argparse.ArgumentTypeError(f"not a list of steps like 50-52,80: {text!r}")
    return frozenset(steps)


def format_steps(steps: Iterable[int]) -> str:
    """[45, 46, 47, 111] -> ``"45-47,111"`` (sorted, runs as ranges)."""
    out: list[str] = []
    ordered = sorted(set(steps))
    i = 0
    while i < len(ordered):
        j = i
        while j + 1 < len(ordered) and ordered[j + 1] == ordered[j] + 1:
            j += 1
        out.append(str(ordered[i]) if i == j else f"{ordered[i]}-{ordered[j]}")
        i = j + 1
    return ",".join(out)


def _digits(text: str) -> bool:
    return 0 < len(text) <= 9 and text.isascii() and text.isdigit()
