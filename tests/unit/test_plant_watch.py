"""PlantWatch (runtime/presence.py): when a process gives up on its plant."""

from __future__ import annotations

import time

from common import names
from runtime import wire
from runtime.presence import PlantWatch


def test_a_plant_gone_before_the_start_is_given_up_on_after_the_short_grace() -> None:
    watch = PlantWatch(grace_s=60.0, start_grace_s=0.05)
    watch.changed(names.PLANT, True)
    assert watch.lost() is None
    watch.changed(names.PLANT, False)
    time.sleep(0.1)
    assert "before the flight started" in (watch.lost() or "")


def test_a_plant_never_seen_counts_as_gone_from_the_watchs_start() -> None:
    watch = PlantWatch(grace_s=60.0, start_grace_s=0.05)
    time.sleep(0.1)
    assert watch.lost() is not None


def test_once_the_flight_started_a_partition_gets_the_long_grace() -> None:
    watch = PlantWatch(grace_s=60.0, start_grace_s=0.05)
    watch.changed(names.PLANT, True)
    watch.event(wire.Event("start", 0, {"steps": 200, "dt_s": 0.05}))
    watch.changed(names.PLANT, False)
    time.sleep(0.1)
    assert watch.lost() is None  # a partition may heal within the minute


def test_an_abort_event_is_lost_at_once_with_the_plants_reason() -> None:
    watch = PlantWatch(grace_s=60.0)
    watch.event(wire.Event("abort", 0, {"reason": "start timeout: f2 never joined"}))
    assert watch.lost() == "the plant aborted the mission (start timeout: f2 never joined)"
