"""The logger's scene feed (plant/logger.py): without a viewer it draws after the flight,
but never more than its lag behind, so the plans it keeps for the scene stay bounded."""

from __future__ import annotations

import logging

import numpy as np

from common import scenario as scn
from plant.logger import Recorder, SceneFeed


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
