"""Which other agents an agent follows: those its relative sensor reads near.

An agent needs another's plans only where the two may come close enough for a separation
row (agents/separation.py); following every other agent makes each step's work grow with
the swarm (every plan received, decoded, aged and checked).  :class:`Reach` follows an
agent once the relative sensor reads it within ``safety.reach_m``, and lets it go once it
reads it ``REACH_RELEASE`` times as far, or not at all (out of the sensor's range).

A newly followed agent's plans are used from two steps after it came into reach: the
process subscribes to them at that step, and the plan of the step after is the first sure
to be sent to it (agents/process.py waits for a source heard since step s from step s + 2
on).  The single-process closed loop follows the same rule, so the two fly alike.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

REACH_RELEASE = 1.25
"""An agent followed is let go once read this many times ``reach_m`` away (the reading is
noisy: without the margin one at the edge would come and go every step)."""
FOLLOWED_FROM_START = -2
"""The step "since" of an agent followed from the start: its plans usable from step 0."""


class Reach:
    """The other agents followed, each with the step since which it has been."""

    def __init__(
        self, others: tuple[str, ...], reach_m: float, start: Mapping[str, np.ndarray], own: np.ndarray
    ) -> None:
        """``others``: every other agent, in the scenario's order; ``reach_m`` (m; 0 follows
        every one, always); ``start``: each other's starting position (dim,) and ``own``
        ours (m), which decide who is followed from the start."""
        self.others = others
        self.reach_m = reach_m
        self._since: dict[str, int] = {}
        for a in others:
            if not self.limited or np.linalg.norm(np.asarray(start[a]) - own) <= reach_m:
                self._since[a] = FOLLOWED_FROM_START

    @property
    def limited(self) -> bool:
        """Whether any agent can be out of reach (else every one is followed, always)."""
        return self.reach_m > 0

    def update(self, step: int, ranges_m: Mapping[str, float]) -> None:
        """The relative sensor's ``ranges_m`` at ``step`` (m; an agent it does not read is
        absent): follow those read within reach, let go those read far or not at all."""
        if not self.limited:
            return
        for a in self.others:
            r = ranges_m.get(a)
            if a in self._since:
                if r is None or r > REACH_RELEASE * self.reach_m:
                    del self._since[a]
            elif r is not None and r <= self.reach_m:
                self._since[a] = step

    def followed(self) -> tuple[str, ...]:
        """The agents followed now (their plans wanted), in the scenario's order."""
        return tuple(a for a in self.others if a in self._since)

    def usable(self, step: int) -> tuple[str, ...]:
        """The agents followed whose plans are used at ``step``: in reach for two steps."""
        return tuple(a for a in self.others if self._since.get(a, step) <= step - 2)
