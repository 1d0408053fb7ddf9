"""The plan cut-off from the link's measured round trip (agents.step_budget), on exact numbers."""

import pytest

from agents.step_budget import StepBudget


def test_the_round_trip_is_measured_from_the_agents_clock_and_the_plants_hold() -> None:
    """Control k-1 published at 10.000 s; the plant held it 0.030 s before publishing
    measurement k, which arrived at 10.050 s: 20 ms of round trip (10 ms each way)."""
    budget = StepBudget(margin_s=0.0)
    budget.published(4, at_s=10.000, work_s=0.004)
    cutoff = budget.cutoff(5, arrived_s=10.050, deadline_s=0.050, held_s=0.030)
    assert budget.rtt_s == pytest.approx(0.020)
    # 50 ms of deadline less 20 ms of round trip less 4 ms of work
    assert cutoff == pytest.approx(10.050 + 0.026)


def test_without_a_previous_control_nothing_is_measured_and_the_deadline_is_all_there_is() -> None:
    budget = StepBudget(margin_s=0.002)
    assert budget.cutoff(0, arrived_s=1.0, deadline_s=2.0, held_s=-1.0) == pytest.approx(2.998)
    assert budget.rtt_s == 0.0 and budget.work_s == 0.0


def test_a_round_trip_of_a_step_not_flown_just_before_is_not_measured() -> None:
    """After a stall the plant's previous control is not the one this agent last sent."""
    budget = StepBudget(margin_s=0.0)
    budget.published(3, at_s=1.0, work_s=0.0)
    budget.cutoff(9, arrived_s=1.5, deadline_s=0.05, held_s=0.01)
    assert budget.rtt_s == 0.0


def test_the_estimate_is_the_worst_of_the_window_and_forgets_old_ones() -> None:
    budget = StepBudget(margin_s=0.0, window=3)
    budget.published(-1, at_s=0.0, work_s=0.0)
    t = 0.0
    for step, rtt in enumerate([0.030, 0.010, 0.012, 0.011, 0.010]):
        arrived = t + 0.05
        budget.cutoff(step, arrived_s=arrived, deadline_s=0.05, held_s=0.05 - rtt)
        budget.published(step, at_s=arrived + 0.005, work_s=0.005)
        t = arrived + 0.005
    assert budget.rtt_s == pytest.approx(0.012)
    assert budget.work_s == pytest.approx(0.005)  # the 30 ms one is four steps gone


def test_a_late_step_never_gets_a_negative_wait() -> None:
    budget = StepBudget(margin_s=0.0)
    budget.published(0, at_s=0.0, work_s=0.040)
    assert budget.cutoff(1, arrived_s=0.06, deadline_s=0.03, held_s=0.0) == pytest.approx(0.06)


def test_the_latest_moment_to_publish_is_the_deadline_less_the_round_trip() -> None:
    budget = StepBudget(margin_s=0.002)
    budget.published(9, at_s=100.0, work_s=0.004)
    budget.cutoff(10, arrived_s=100.030, deadline_s=0.040, held_s=0.010)  # round trip 20 ms
    assert budget.publish_by(100.030, 0.040) == pytest.approx(100.030 + 0.040 - 0.020 - 0.002)
