"""How long an agent may wait for its neighbours' plans and still make the plant's deadline.

Every measurement says how long the plant will wait for its control (``deadline_s``, by the
plant's clock, from when it published the measurement) and how long before publishing it
the plant had received this agent's previous control (``held_s``).  With the agent's own
clock for when it published that control and when the measurement arrived, the round
trip of the agent's link is measured without comparing clocks:

    rtt = (measurement arrived - previous control published) - held_s

so the latest moment the agent can publish this step's control is ``arrived + deadline_s -
rtt``, and the plans it waits for must be in by that, less its own work (solve and
publish).  A plan that is not in by then is not waited for: the agent flies with the
newest plan it has, aged by its step (common.plan.aged), which is how a late plan's
delay is accounted for.

In lockstep the plant's deadline is seconds, so the cut-off never binds before the plan
wait; in real time it is the tick (dt) and it does.  Pure: times are given, never read.
"""

from __future__ import annotations

from collections import deque

WINDOW = 20
"""Steps of round trips and work times kept: the estimate is the worst of them."""


class StepBudget:
    """The plan cut-off of each step from the link's measured round trip and the agent's
    measured work per step.  Times are monotonic seconds of the agent's own clock."""

    def __init__(self, margin_s: float = 0.002, window: int = WINDOW) -> None:
        """``margin_s`` (s): kept in hand for the scheduler and the plant's own reading."""
        self.margin_s = margin_s
        self._rtt_s: deque[float] = deque(maxlen=window)
        self._work_s: deque[float] = deque(maxlen=window)
        self._published: tuple[int, float] | None = None

    @property
    def rtt_s(self) -> float:
        """The round-trip estimate (s): the worst of the last few measured, 0 before any."""
        return max(self._rtt_s, default=0.0)

    @property
    def work_s(self) -> float:
        """The work estimate (s): the worst time from plans gathered to control published."""
        return max(self._work_s, default=0.0)

    def published(self, step: int, at_s: float, work_s: float) -> None:
        """This agent published its control of ``step`` at ``at_s``, ``work_s`` (s) after it
        stopped waiting for plans."""
        self._published = (step, at_s)
        self._work_s.append(max(0.0, work_s))

    def cutoff(self, step: int, arrived_s: float, deadline_s: float, held_s: float) -> float:
        """When to stop waiting for the plans of ``step`` (monotonic s), its measurement
        having arrived at ``arrived_s``; ``held_s`` < 0: the plant had no previous control
        (nothing measured this step)."""
        if held_s >= 0 and self._published is not None and self._published[0] == step - 1:
            rtt = arrived_s - self._published[1] - held_s
            if rtt >= 0:  # a negative one is a mismatched pair (a resumed stall): ignored
                self._rtt_s.append(rtt)
        return max(arrived_s, self.publish_by(arrived_s, deadline_s) - self.work_s)

    def publish_by(self, arrived_s: float, deadline_s: float) -> float:
        """The latest moment (monotonic s) this step's control can be published and still
        make the plant's deadline, its measurement having arrived at ``arrived_s`` (after
        :meth:`cutoff` has taken the step's round trip)."""
        return arrived_s + deadline_s - self.rtt_s - self.margin_s
