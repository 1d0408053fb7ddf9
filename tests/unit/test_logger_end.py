"""The logger's end of a flight (recorder/logger.py): without a viewer the scene is drawn
after the flight, but never more than its lag behind, so the plans it keeps for it stay
bounded; at the end it waits for the messages still coming in behind the end event."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from common import scenario as scn
from recorder.logger import Recorder, SceneFeed
from runtime import wire


class Drawn:
    """Stands in for the live view's publishing: the steps it was handed, in order."""

    def __init__(self) -> None:
        self.steps: list[int] = []

    def publish(self, view) -> None:
        self.steps.append(view.step)


def _flown(rec: Recorder, start: int, upto: int) -> None:
    """Truth and a plan of every agent for steps ``start`` .. ``upto``."""
    for a, states in rec.states.items():
        states[start : upto + 1] = states[0]
        for k in range(start, upto + 1):
            rec.plans[a][k] = np.zeros((rec.scenario.time.horizon_steps + 1, 6))


def test_the_scene_lags_the_flight_by_at_most_its_lag_and_keeps_only_the_plans_not_yet_drawn() -> None:
    sc = scn.load(overrides={"time.duration_s": 5.0})  # 100 steps
    rec, drawn = Recorder(sc, logging.getLogger("test")), Drawn()
    feed = SceneFeed(rec, drawn)
    _flown(rec, 0, 60)
    feed.pump(lag=25)
    # step k is drawn once the truth of k + 1 + lag is in: 0 .. 34
    assert drawn.steps == list(range(35))
    assert all(min(book) == 35 and len(book) == 26 for book in rec.plans.values())
    feed.pump(lag=25)
    assert len(drawn.steps) == 35  # nothing new in: nothing drawn
    _flown(rec, 61, sc.time.steps)
    feed.pump(final=True)
    assert drawn.steps == list(range(sc.time.steps + 1))
    assert all(not book for book in rec.plans.values())


def test_with_a_viewer_every_step_is_drawn_as_soon_as_the_next_ones_truth_is_in() -> None:
    sc = scn.load(overrides={"time.duration_s": 1.0})
    rec, drawn = Recorder(sc, logging.getLogger("test")), Drawn()
    _flown(rec, 0, 7)
    SceneFeed(rec, drawn).pump()
    assert drawn.steps == list(range(7))


def test_the_end_waits_for_the_messages_still_coming_in_behind_it() -> None:
    """An agent's link read behind the plant's: its last estimates come after the end event
    and all the truth, and the logger waits for them before it draws and writes."""
    sc = scn.load(overrides={"time.duration_s": 0.5})  # 10 steps
    rec = Recorder(sc, logging.getLogger("test"))
    zero = np.zeros(6)

    def late_link() -> None:
        for k in range(1, sc.time.steps + 1):
            for a in sc.agents.ids:
                rec._store(wire.Truth(a, k, k * sc.time.dt_s, zero, np.zeros(2), False))
        for k in range(sc.time.steps + 1):  # 11 estimates of f1, 20 ms apart: 0.2 s behind the truth
            time.sleep(0.02)
            rec._store(wire.EstimateReport("f1", k, k * sc.time.dt_s, zero, zero, np.zeros(3)))

    sender = threading.Thread(target=late_link)
    sender.start()
    rec.drain(sc.time.steps, quiet_s=0.1, timeout_s=5.0)
    sender.join()
    assert rec.truth_complete(sc.time.steps)
    assert not np.isnan(rec.estimates["f1"]).any()


def test_the_end_waits_no_longer_than_its_timeout() -> None:
    sc = scn.load(overrides={"time.duration_s": 0.5})
    rec = Recorder(sc, logging.getLogger("test"))  # no truth will ever come
    start = time.monotonic()
    rec.drain(sc.time.steps, quiet_s=0.02, timeout_s=0.3)
    assert 0.3 <= time.monotonic() - start < 2.0
