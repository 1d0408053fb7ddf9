"""bench/threads.py's reading of thread CPU from /proc and its grouping by kind."""

from __future__ import annotations

import os
import threading
import time

import pytest

from bench.threads import KINDS, ThreadTime, by_kind, kind_of, threads_of


@pytest.mark.parametrize(
    ("tid", "comm", "kind"),
    [
        (100, "python3", "python main"),
        (101, "python3", "python other"),
        (102, "rx-0", "zenoh rx"),
        (103, "tx-1", "zenoh tx"),
        (104, "net-0", "zenoh other"),
        (105, "acc-2", "zenoh other"),
        (106, "lossy-link", "python other"),
    ],
)
def test_threads_are_grouped_by_the_names_zenoh_gives_its_own(tid: int, comm: str, kind: str) -> None:
    assert kind_of(100, tid, comm) == kind


def test_cpu_between_two_readings_counts_new_threads_from_zero_and_drops_gone_ones() -> None:
    main, rx, tx = "python main", "zenoh rx", "zenoh tx"
    before = {1: ThreadTime(main, 1.0), 2: ThreadTime(rx, 0.5), 3: ThreadTime(tx, 9.0)}
    after = {1: ThreadTime(main, 1.25), 2: ThreadTime(rx, 1.0), 4: ThreadTime(rx, 0.1)}
    spent = by_kind(before, after)
    assert set(spent) == set(KINDS)
    assert spent["python main"] == pytest.approx(0.25) and spent["zenoh rx"] == pytest.approx(0.6)
    assert spent["zenoh tx"] == 0.0


def test_this_process_spinning_shows_as_its_main_threads_cpu() -> None:
    stop = threading.Event()
    idle = threading.Thread(target=stop.wait, name="idle")
    idle.start()
    try:
        first = threads_of(os.getpid())
        end = time.process_time() + 0.3
        while time.process_time() < end:  # spin on this (the main) thread
            pass
        second = threads_of(os.getpid())
    finally:
        stop.set()
        idle.join()
    spent = by_kind(first, second)
    assert spent["python main"] >= 0.2 and spent["python other"] < 0.1, spent
