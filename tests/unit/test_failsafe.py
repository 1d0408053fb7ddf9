"""The plant's failsafe for a missed tick (plant/failsafe.py), and the agent's estimator
predicting over missed ticks with the same inputs."""

from __future__ import annotations

import numpy as np

from agents.estimator import input_over
from common import wire
from plant.failsafe import LastPlans


def _control(step: int, rows: int) -> wire.Control:
    ahead = np.column_stack([np.arange(rows) + step + 1.0, -np.arange(rows) - step - 1.0])
    return wire.Control("f1", step, np.array([float(step), -float(step)]), 0.001, 3, True, ahead)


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
    applied, hover = np.array([0.3, 0.0]), np.array([0.27, 0.0])
    later = np.array([[0.31, 0.001], [0.32, 0.002]])
    got = [input_over(i, applied, later, hover) for i in range(4)]
    np.testing.assert_array_equal(np.array(got), [applied, later[0], later[1], hover])
