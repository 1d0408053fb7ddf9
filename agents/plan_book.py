"""An agent's store of its neighbours' broadcast plans, read by the agent's loop (the
Jacobi scheme: at step k, every source's plan of step k-1) and filled by that loop from
its pulled subscribers while it gathers, and by Zenoh's threads with answers asked for.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable

from runtime.wire import PlanBroadcast

KEEP_STEPS = 8
"""Solved plans more than this many steps before the step being gathered are dropped."""
PULL_POLL_S = 0.0005
"""While a gather waits, its pulled subscribers are read at least this often (s): a plan
delivered is in the book within this.  In lockstep the step k-1 plans went out before
the measurement of step k, so a gather seldom waits at all."""
ASK_EVERY_S = 0.25
"""How long a plan is waited for before its source is asked for it again (s): in lockstep
a plan is in within milliseconds, unless the link that carried it was lost (a transport
torn down and rebuilt does not resend what it held)."""


class PlanBook:
    """Plans by source and step: solved ones (the last few steps) and each source's latest
    prior plan (the hover plan announced before its first solve)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._solved: dict[str, dict[int, PlanBroadcast]] = {}
        self._prior: dict[str, PlanBroadcast] = {}
        # what the loop's gather still waits for: (step, sources), None when not gathering
        self._pending: tuple[int, set[str]] | None = None

    def add(self, msg: PlanBroadcast) -> None:
        """Store a plan, and wake the loop when it was the last one its gather waits for
        (waking it on every plan cost the receiver a thread switch and a look over every
        source per plan, nine a step at ten agents)."""
        with self._cond:
            if msg.prior:
                self._prior[msg.agent] = msg
            else:
                self._solved.setdefault(msg.agent, {})[msg.step] = msg
            if self._pending is None:
                return
            step, sources = self._pending
            if msg.agent in sources and self.ready(msg.agent, step):
                sources.discard(msg.agent)
                if not sources:
                    self._cond.notify_all()

    def forget(self, source: str) -> None:
        """Drop every plan of ``source`` (no longer followed: one kept would be flown stale
        when it is followed again)."""
        with self._cond:
            self._solved.pop(source, None)
            self._prior.pop(source, None)

    def wake(self) -> None:
        """Something the loop waits on besides plans changed (a measurement, a departure)."""
        with self._cond:
            self._cond.notify_all()

    def ready(self, source: str, step: int) -> bool:
        """The plan for ``step`` is here: the solved one of step-1, or a prior made at step."""
        with self._cond:
            prior = self._prior.get(source)
            return (step - 1) in self._solved.get(source, {}) or (prior is not None and prior.step == step)

    def newest_step(self, source: str) -> int | None:
        """The step of the newest plan of ``source`` here (solved or prior), None if none."""
        with self._cond:
            steps = [*self._solved.get(source, {})]
            if source in self._prior:
                steps.append(self._prior[source].step)
            return max(steps, default=None)

    def select(self, source: str, step: int) -> PlanBroadcast | None:
        """The latest solved plan before ``step``, else the latest prior not after it."""
        with self._cond:
            solved = [s for s in self._solved.get(source, {}) if s < step]
            if solved:
                return self._solved[source][max(solved)]
            prior = self._prior.get(source)
            return prior if prior is not None and prior.step <= step else None

    def gather(
        self,
        sources: Iterable[str],
        step: int,
        *,
        awaited: Callable[[str], bool],
        alive: Callable[[str], bool],
        give_up: Callable[[], bool],
        timeout_s: float,
        ask: Callable[[tuple[str, ...]], None] | None = None,
        ask_every_s: float = ASK_EVERY_S,
        pump: Callable[[], object] | None = None,
    ) -> dict[str, PlanBroadcast]:
        """Wait until every ``awaited`` source's plan for ``step`` is here, ``give_up()`` holds
        or ``timeout_s`` (s) passes; then each ``alive`` source's :meth:`select` (a departed
        agent's last plan is a ghost: left out).  Every ``ask_every_s`` (s) of waiting,
        ``ask(missing)`` is called with the sources still missing (to ask them again).
        ``pump()`` reads the plans waiting on the pulled subscribers into the book (:meth:`add`):
        called before each look, and every PULL_POLL_S while waiting."""
        sources = tuple(sources)
        deadline = time.monotonic() + timeout_s

        def missing() -> tuple[str, ...]:
            return tuple(s for s in sources if awaited(s) and not self.ready(s, step))

        def complete() -> bool:
            # looked at when the wait begins and when woken (the last plan awaited, a
            # measurement, a departure): what add() then counts down
            lacking = missing()
            self._pending = (step, set(lacking))
            return not lacking

        with self._cond:
            # trimmed by our own step, not by what arrived: a plan from far ahead (forged,
            # or ours lagging) must not push out the ones this step needs
            for book in self._solved.values():
                for old in [s for s in book if s < step - KEEP_STEPS]:
                    del book[old]
        while True:
            with self._cond:
                left = deadline - time.monotonic()
                done = self._wait_for(
                    lambda: give_up() or complete(),
                    max(0.0, min(left, ask_every_s if ask is not None else left)),
                    pump,
                )
                self._pending = None
                lacking = () if done else missing()
                if done or time.monotonic() >= deadline or not lacking:
                    chosen = {s: self.select(s, step) for s in sources if alive(s)}
                    return {s: m for s, m in chosen.items() if m is not None}
            if ask is not None:
                ask(lacking)  # outside the lock: the answers are added by another thread

    def _wait_for(
        self, predicate: Callable[[], bool], timeout_s: float, pump: Callable[[], object] | None
    ) -> bool:
        """The condition's ``wait_for`` (the caller holds it), reading the pulled
        subscribers before each look at ``predicate`` when there is a ``pump``."""
        if pump is None:
            return self._cond.wait_for(predicate, timeout=timeout_s)
        end = time.monotonic() + timeout_s
        while True:
            pump()
            if predicate():
                return True
            left = end - time.monotonic()
            if left <= 0.0:
                return False
            self._cond.wait(min(left, PULL_POLL_S))
