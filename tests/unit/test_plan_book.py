"""PlanBook: which plan an agent flies with at step k (the Jacobi scheme's k-1 plan)."""

from __future__ import annotations

import threading
import time

import numpy as np

from agents.plan_book import KEEP_STEPS, PlanBook
from runtime.wire import PlanBroadcast


def _plan(agent: str, step: int, prior: bool = False) -> PlanBroadcast:
    return PlanBroadcast(agent, step, np.full((4, 6), float(step)), prior)


def test_a_prior_made_at_the_step_is_ready_and_selected_until_a_solved_one_arrives() -> None:
    book = PlanBook()
    assert not book.ready("f1", 0) and book.select("f1", 0) is None
    book.add(_plan("f1", 0, prior=True))
    assert book.ready("f1", 0)
    assert book.select("f1", 0).prior
    assert not book.ready("f1", 1)  # step 1 needs the solved plan of step 0
    book.add(_plan("f1", 0))
    assert book.ready("f1", 1)
    chosen = book.select("f1", 1)
    assert chosen.step == 0 and not chosen.prior


def test_select_takes_the_latest_solved_plan_before_the_step_never_a_later_one() -> None:
    book = PlanBook()
    for k in (3, 5, 9):
        book.add(_plan("leader", k))
    assert book.select("leader", 6).step == 5
    assert book.select("leader", 10).step == 9
    assert book.select("leader", 3) is None  # nothing solved before step 3, no prior
    assert not book.ready("leader", 7)  # the plan of step 6 is missing: stale, not ready


def test_a_prior_from_after_the_step_is_not_used() -> None:
    book = PlanBook()
    book.add(_plan("f2", 12, prior=True))  # it resumed at 12
    assert book.select("f2", 11) is None
    assert book.select("f2", 12).step == 12


def _gather_now(book: PlanBook, step: int) -> dict[str, PlanBroadcast]:
    return book.gather(
        ("f1",), step, awaited=lambda s: False, alive=lambda s: True, give_up=lambda: True, timeout_s=0.0
    )


def test_solved_plans_older_than_keep_steps_before_the_gathered_step_are_trimmed() -> None:
    book = PlanBook()
    for k in range(30):
        book.add(_plan("f1", k))
    _gather_now(book, 30)
    assert book.select("f1", 30 - KEEP_STEPS) is None  # trimmed: older than KEEP_STEPS
    assert book.select("f1", 30 - KEEP_STEPS + 1).step == 30 - KEEP_STEPS


def test_a_plan_from_far_ahead_does_not_push_out_the_one_this_step_needs() -> None:
    book = PlanBook()
    book.add(_plan("f1", 9))
    book.add(_plan("f1", 10**6))  # forged, or we lag behind the mission
    assert book.ready("f1", 10)
    assert _gather_now(book, 10)["f1"].step == 9


def test_gather_leaves_a_departed_source_out_and_waits_for_the_awaited_one() -> None:
    book = PlanBook()
    book.add(_plan("f1", 4))
    book.add(_plan("f2", 4))
    alive = {"f1"}

    def late() -> None:
        time.sleep(0.05)
        book.add(_plan("leader", 4))

    threading.Thread(target=late).start()
    t0 = time.monotonic()
    got = book.gather(
        ("leader", "f1", "f2"),
        5,
        awaited=lambda s: s == "leader",
        alive=lambda s: s in alive | {"leader"},
        give_up=lambda: False,
        timeout_s=5.0,
    )
    assert time.monotonic() - t0 < 4.0  # woken by the plan, not by the timeout
    assert sorted(got) == ["f1", "leader"]  # f2 departed: its last plan is a ghost
    assert got["leader"].step == 4


def test_gather_gives_up_when_told_and_returns_what_it_has() -> None:
    book = PlanBook()
    book.add(_plan("f1", 2))
    got = book.gather(
        ("leader", "f1"), 3, awaited=lambda s: True, alive=lambda s: True, give_up=lambda: True, timeout_s=5.0
    )
    assert list(got) == ["f1"]


def test_a_plan_still_missing_is_asked_for_again_and_the_answer_ends_the_wait() -> None:
    """The leader's plan of step 4 was lost; every ask_every_s the loop asks for the
    sources still missing (f1's is here), and the answer, added by another thread, is flown."""
    book = PlanBook()
    book.add(_plan("f1", 4))
    asked: list[tuple[str, ...]] = []

    def ask(missing: tuple[str, ...]) -> None:
        asked.append(missing)
        if len(asked) == 2:  # the first answer was lost too
            threading.Thread(target=book.add, args=(_plan("leader", 4),)).start()

    t0 = time.monotonic()
    got = book.gather(
        ("leader", "f1"),
        5,
        awaited=lambda s: True,
        alive=lambda s: True,
        give_up=lambda: False,
        timeout_s=10.0,
        ask=ask,
        ask_every_s=0.05,
    )
    assert asked == [("leader",), ("leader",)]
    assert got["leader"].step == 4 and got["f1"].step == 4
    assert time.monotonic() - t0 < 5.0  # ended by the answer, not the timeout


def test_without_an_answer_the_wait_still_ends_at_its_timeout() -> None:
    book = PlanBook()
    asked: list[tuple[str, ...]] = []
    got = book.gather(
        ("leader",),
        5,
        awaited=lambda s: True,
        alive=lambda s: True,
        give_up=lambda: False,
        timeout_s=0.3,
        ask=asked.append,
        ask_every_s=0.1,
    )
    assert got == {} and 2 <= len(asked) <= 3


def test_the_newest_step_of_a_source_counts_solved_and_prior_plans() -> None:
    book = PlanBook()
    assert book.newest_step("f2") is None
    book.add(_plan("f2", 7))
    book.add(_plan("f2", 5))
    assert book.newest_step("f2") == 7
    book.add(_plan("f2", 9, prior=True))  # announced on resuming after a stall
    assert book.newest_step("f2") == 9


def test_a_gather_is_woken_by_the_last_plan_it_waits_for_not_by_each() -> None:
    """Nine plans a step at ten agents: each waking the loop to look over every source cost
    a thread switch and nine looks a plan.  The loop looks when the wait begins and when
    the last awaited plan is in (or wake() tells of a measurement or a departure)."""
    book = PlanBook()
    sources = ("f1", "f2", "f3", "f4")
    looks: list[str] = []
    got: dict[str, PlanBroadcast] = {}

    def awaited(source: str) -> bool:
        looks.append(source)
        return True

    def gather() -> None:
        got.update(
            book.gather(
                sources, 5, awaited=awaited, alive=lambda s: True, give_up=lambda: False, timeout_s=10.0
            )
        )

    waiting = threading.Thread(target=gather)
    waiting.start()
    deadline = time.monotonic() + 5.0
    while len(looks) < len(sources) and time.monotonic() < deadline:
        time.sleep(0.001)  # the wait has begun: one look over every source
    for source in sources:
        book.add(_plan(source, 3))  # not the plan of step 4: nothing to look at
        book.add(_plan(source, 4))
        time.sleep(0.01)  # the loop would look now if every plan woke it
    waiting.join(timeout=5.0)
    assert not waiting.is_alive()
    assert {s: m.step for s, m in got.items()} == dict.fromkeys(sources, 4)
    assert len(looks) == 2 * len(sources)  # as the wait began, and once all were in


def test_a_gather_reads_its_pulled_plans_itself_and_ends_when_the_last_is_read() -> None:
    # nothing notifies the book: the plans come only through the pump, a few per call, as a
    # pulled subscriber hands them over (agents/process.py)
    book = PlanBook()
    waiting = [[_plan("f1", 4)], [], [_plan("f2", 4), _plan("f3", 3)], [_plan("f3", 4)]]
    pumped = []

    def pump() -> int:
        batch = waiting.pop(0) if waiting else []
        for msg in batch:
            book.add(msg)
        pumped.append(len(batch))
        return len(batch)

    got = book.gather(
        ("f1", "f2", "f3"),
        5,
        awaited=lambda s: True,
        alive=lambda s: True,
        give_up=lambda: False,
        timeout_s=30.0,
        pump=pump,
    )
    assert {s: m.step for s, m in got.items()} == {"f1": 4, "f2": 4, "f3": 4}
    assert pumped == [1, 0, 2, 1]  # read until complete, then no more


def test_a_gather_with_a_pump_still_gives_up_at_its_timeout() -> None:
    book = PlanBook()
    book.add(_plan("f1", 2))
    got = book.gather(
        ("f1", "f2"),
        4,
        awaited=lambda s: True,
        alive=lambda s: True,
        give_up=lambda: False,
        timeout_s=0.05,
        pump=lambda: 0,
    )
    assert {s: m.step for s, m in got.items()} == {"f1": 2}  # the aged plan: f2 never came
