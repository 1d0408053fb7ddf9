"""What the plant flies for an agent whose control is missing on a tick: the rest of the
plan that agent last sent (a flight controller flying its setpoint stream), then hover.

Each control carries, beside the input of its own interval, its plan's inputs for the
intervals after it (``Control.ahead``).  A missed tick k, j < k being the step of the
agent's newest control the plant received (flown on its tick, or come after it: a late
control's input is not flown, its plan is the newest there is), flies ``ahead[k - j - 1]``;
once the plan is used up (or before any control came) the caller flies hover.  Pure: no
bus, no clock.
"""

from __future__ import annotations

import numpy as np

from runtime import wire


class LastPlans:
    """Each agent's last accepted control, and the input it plans for a later step."""

    def __init__(self) -> None:
        self._last: dict[str, tuple[int, np.ndarray]] = {}

    def accepted(self, control: wire.Control) -> None:
        """A control the plant received (on time or late): its plan supersedes an older one."""
        held = self._last.get(control.agent)
        if held is None or control.step > held[0]:
            self._last[control.agent] = (control.step, control.ahead)

    def planned(self, agent: str, step: int) -> np.ndarray | None:
        """The (2,) input (N, N m) ``agent``'s last plan holds for ``step``; None once it
        is used up, or when no control of it came before ``step``."""
        held = self._last.get(agent)
        if held is None:
            return None
        sent, ahead = held
        i = step - sent - 1
        return ahead[i].copy() if 0 <= i < len(ahead) else None
