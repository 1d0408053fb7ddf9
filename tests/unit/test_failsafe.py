"""The plant's failsafe for a missed tick (plant/failsafe.py), and the agent's estimator
predicting over missed ticks with the same inputs."""

from __future__ import annotations

import logging
import time

import numpy as np

from agents.estimator import input_over
from common.hold import Hold
from common.model import QuadrotorParams
from plant.failsafe import LastPlans
from plant.run import ControlInbox
from runtime import wire


def _control(step: int, rows: int, agent: str = "f1") -> wire.Control:
    ahead = np.column_stack([np.arange(rows) + step + 1.0, -np.arange(rows) - step - 1.0])
    return wire.Control(agent, step, np.array([float(step), -float(step)]), 0.001, 3, True, ahead)


def test_a_missed_tick_flies_the_next_input_of_the_last_plan_then_hover() -> None:
    plans = LastPlans()
    assert plans.planned("f1", 0) is None  # nothing sent yet: hover
    plans.accepted(_control(10, 29))
    # ahead[i] is the plan's input for step 11 + i
    np.testing.assert_array_equal(plans.planned("f1", 11), [11.0, -11.0])
    np.testing.assert_array_equal(plans.planned("f1", 39), [39.0, -39.0])
    assert plans.planned("f1", 40) is None  # the plan used up: hover
    assert plans.planned("f1", 10) is None  # its own step is its control's, not the failsafe's
    assert plans.planned("f2", 11) is None


def test_an_older_control_never_replaces_a_newer_plan() -> None:
    plans = LastPlans()
    plans.accepted(_control(10, 29))
    plans.accepted(_control(8, 29))
    np.testing.assert_array_equal(plans.planned("f1", 12), [12.0, -12.0])
    plans.accepted(_control(12, 0))  # a control without a plan: hover from the next miss
    assert plans.planned("f1", 13) is None


def test_the_estimator_predicts_over_a_gap_with_what_the_plant_flew() -> None:
    applied = np.array([0.3, 0.0])
    later = np.array([[0.31, 0.001], [0.32, 0.002]])
    hold = Hold(QuadrotorParams(), 0.05)
    x = np.array([1.0, 0.4, 1.0, -0.2, 0.1, 0.05])  # moving, tilted: the hold brakes and levels
    got = [input_over(i, applied, later, hold, x) for i in range(4)]
    np.testing.assert_array_equal(np.array(got), [applied, later[0], later[1], hold(x)])


class _AllAlive:
    """Presence as the inbox reads it: every agent live."""

    def is_alive(self, name: str) -> bool:
        return True


def test_a_control_that_comes_after_its_tick_is_late_though_its_step_is_still_current() -> None:
    """Between the tick (``collect`` returning) and the next step's ``begin``, a control of
    the current step is not flown: it is kept as late (its plan is flown) and the agent is
    not told the plant had it (``arrived``: the measurement's held_s)."""
    rejects = wire.RejectCounter(logging.getLogger("test"))
    inbox = ControlInbox(rejects)
    inbox.begin(10)
    inbox.on_control(_control(10, 29, "f1"))
    got = inbox.collect(_AllAlive(), ("f1", "f2"), until=time.monotonic() + 0.05)
    assert set(got) == {"f1"}
    inbox.on_control(_control(10, 29, "f2"))  # after the tick
    assert [c.agent for c in inbox.take_late()] == ["f2"]
    assert set(inbox.begin(11)) == {"f1"}
    assert rejects.counts() == {"control:stale_step": 1}
