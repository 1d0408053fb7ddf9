"""The network lab's schedule in flight time (lab/schedule.py) and the plant's gate (plant/step_gate.py)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from lab.schedule import Change, Conductor, hold_steps, schedule
from plant.step_gate import StepGate, held_path, release

DT = 0.05


def test_a_cut_and_its_heal_fall_on_the_steps_of_their_flight_times() -> None:
    assert schedule([("f2", 5.0, 2.0)], DT) == [
        Change(100, "f2", False),
        Change(140, "f2", True, after_cut_s=2.0, cut_index=0),
    ]
    assert schedule([("leader", 5.0, None)], DT) == [Change(100, "leader", False)]


def test_times_round_to_the_nearest_step_and_a_heal_is_at_least_a_step_after_its_cut() -> None:
    (cut, heal) = schedule([("f1", 5.01, 0.001)], DT)
    assert (cut.step, heal.step) == (100, 101)
    (cut, heal) = schedule([("f1", 0.024, 0.05)], DT)
    assert (cut.step, heal.step) == (0, 1)


def test_a_cut_at_zero_is_at_the_launch_and_its_heal_on_the_wall_clock() -> None:
    assert schedule([("f2", 0.0, 3.0)], DT) == [
        Change(None, "f2", False),
        Change(None, "f2", True, after_cut_s=3.0, cut_index=0),
    ]


@pytest.mark.parametrize("cut", [("f2", -1.0, 2.0), ("f2", 1.0, 0.0), ("f2", 1.0, -2.0)])
def test_a_cut_before_the_launch_or_of_no_length_is_refused(cut) -> None:
    with pytest.raises(ValueError, match="f2"):
        schedule([cut], DT)


def test_the_plant_holds_at_each_changes_step_or_at_every_step_when_paced() -> None:
    changes = schedule([("f2", 5.0, 2.0), ("f1", 0.0, None)], DT)
    assert hold_steps(changes) == [100, 140]
    assert hold_steps(changes, every_step_of=4) == [0, 1, 2, 3, 100, 140]


def test_the_conductor_heals_only_at_the_heal_step_and_once_the_cut_has_lasted() -> None:
    changes = schedule([("f2", 5.0, 2.0)], DT)
    c = Conductor(changes, hold_steps(changes))
    assert c.next_hold() == 100 and c.due(0.0, None, None) == []
    assert c.due(10.0, 100, 10.0) == [0]
    assert not c.may_release(100, 10.0, 10.0)  # the cut not yet made
    c.made(0, 10.0)
    assert c.may_release(100, 10.0, 10.0)
    c.released(100)
    assert c.next_hold() == 140
    assert c.due(11.0, 140, 11.0) == []  # only 1 s of the 2 s cut on the wall clock
    assert not c.may_release(140, 11.0, 11.0)
    assert c.due(12.0, 140, 11.0) == [1]
    c.made(1, 12.0)
    assert c.may_release(140, 12.0, 11.0)
    c.released(140)
    assert c.next_hold() is None


def test_a_launch_cut_is_made_before_the_start_and_heals_on_the_wall_clock() -> None:
    changes = schedule([("f2", 0.0, 3.0)], DT)
    c = Conductor(changes, hold_steps(changes))
    assert c.at_launch() == [0] and c.holds == []
    c.made(0, 100.0)
    assert c.due(102.0, None, None) == []
    assert c.due(103.0, None, None) == [1]


def test_a_paced_hold_is_released_no_sooner_than_its_pace() -> None:
    c = Conductor([], [0, 1], pace_s=0.02)
    assert not c.may_release(0, 5.01, 5.0)
    assert c.may_release(0, 5.021, 5.0)


def test_the_gate_holds_at_its_steps_until_released(tmp_path: Path) -> None:
    gate = StepGate(tmp_path, frozenset({3}), timeout_s=30.0)
    stop = threading.Event()
    assert gate.hold(2, stop) is None  # not a held step: no file, no wait
    assert not held_path(tmp_path, 2).exists()

    def release_when_held() -> None:
        while not held_path(tmp_path, 3).exists():
            time.sleep(0.001)
        time.sleep(0.05)
        release(tmp_path, 3)

    helper = threading.Thread(target=release_when_held)
    helper.start()
    held = gate.hold(3, stop)
    helper.join()
    assert held is not None and held >= 0.05 and gate.released(3)


def test_a_hold_nobody_releases_ends_at_its_timeout_or_on_stop(tmp_path: Path) -> None:
    stop = threading.Event()
    held = StepGate(tmp_path, frozenset({0}), timeout_s=0.05).hold(0, stop)
    assert held is not None and held >= 0.05
    assert not StepGate(tmp_path, frozenset({0})).released(0)
    stop.set()
    assert StepGate(tmp_path, frozenset({1}), timeout_s=30.0).hold(1, stop) < 1.0


def test_a_heal_of_a_host_the_plant_counts_gone_holds_the_flight_until_it_is_back() -> None:
    changes = schedule([("f2", 5.0, 2.0)], DT)
    c = Conductor(changes, hold_steps(changes))
    c.made(0, 10.0)
    c.released(100)
    c.made(1, 12.0, host_gone=True)
    assert not c.may_release(140, 12.5, 12.0)  # healed, but f2 not yet back
    c.back("f2", 13.0)
    assert c.may_release(140, 13.0, 12.0) and c.rejoin_s == {1: 1.0}


def test_a_host_that_never_comes_back_holds_the_flight_no_longer_than_the_rejoin_timeout() -> None:
    from lab.schedule import REJOIN_TIMEOUT_S

    changes = schedule([("f2", 5.0, 2.0)], DT)
    c = Conductor(changes, hold_steps(changes))
    c.made(0, 10.0)
    c.made(1, 12.0, host_gone=True)
    assert not c.may_release(140, 12.0 + REJOIN_TIMEOUT_S - 0.1, 12.0)
    assert c.may_release(140, 12.0 + REJOIN_TIMEOUT_S, 12.0) and c.rejoin_s == {1: None}
