"""What senders keep of what they put, and how the steps asked for are written (runtime/history.py)."""

from __future__ import annotations

import argparse
import logging

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common import scenario as scn
from recorder.logger import KEPT, Recorder
from runtime.history import MAX_ASKED, SentHistory, format_steps, parse_steps, steps_arg


@given(st.sets(st.integers(min_value=0, max_value=100_000), min_size=1, max_size=300))
def test_steps_written_as_ranges_read_back_the_same(steps: set[int]) -> None:
    text = format_steps(steps)
    assert parse_steps(text) == sorted(steps)
    assert len(text.split(",")) <= len(steps)


def test_runs_of_steps_are_ranges() -> None:
    assert format_steps([111, 45, 46, 47]) == "45-47,111"
    assert parse_steps("45-47,111") == [45, 46, 47, 111]


@given(st.text(max_size=30))
def test_a_question_that_is_no_steps_is_answered_with_nothing(text: str) -> None:
    steps = parse_steps(text)
    assert all(isinstance(s, int) and s >= 0 for s in steps)
    assert steps == [] or format_steps(steps)  # what it read, it can write


def test_malformed_and_oversized_questions_are_refused_whole() -> None:
    for text in ("", "5,", "a", "-3", "7-5", "\u00b2", "1-2-3", "1 ,2", f"0-{MAX_ASKED}"):
        assert parse_steps(text) == [], text
    assert len(parse_steps(f"0-{MAX_ASKED - 1}")) == MAX_ASKED


def test_a_history_keeps_each_stream_by_step_and_lets_the_oldest_go() -> None:
    history = SentHistory(keep_steps=3)
    for step in range(5):
        history.keep("control", "f1", step, b"c%d" % step)
    history.keep("control", "f2", 0, b"other")
    assert history.payloads("control", "f1", range(5)) == [b"c2", b"c3", b"c4"]
    assert history.payloads("control", "f2", [0, 1]) == [b"other"]
    assert history.payloads("plan", "f1", [3]) == []


def test_only_what_was_put_is_kept() -> None:
    """A put that raised (or a simulated lossy link that never called it) keeps nothing."""
    history = SentHistory()
    sent: list[bytes] = []
    history.keeping("truth", "f1", 7, sent.append)(b"x")
    assert sent == [b"x"] and history.payloads("truth", "f1", [7]) == [b"x"]

    def failing(_payload: bytes) -> None:
        raise RuntimeError("link down")

    with pytest.raises(RuntimeError):
        history.keeping("truth", "f1", 8, failing)(b"y")
    assert history.payloads("truth", "f1", [8]) == []


def test_the_recorder_asks_for_every_step_it_has_not_recorded_of_each_kept_stream() -> None:
    scenario = scn.load(overrides={"time.duration_s": 0.5})  # 10 steps
    rec = Recorder(scenario, logging.getLogger("test"))
    for kind in KEPT:
        for agent in scenario.agents.ids:
            first = 1 if kind == "truth" else 0
            rec.seen[(kind, agent)].update(k for k in range(first, first + 10) if k not in (3, 4))
    rec.seen[("control", "f1")].update({3, 4})
    gaps = rec.missing(10)
    assert ("control", "f1") not in gaps
    assert len(gaps) == len(KEPT) * len(scenario.agents.ids) - 1
    assert all(steps == [3, 4] for steps in gaps.values())
    assert rec.missing(12)[("truth", "leader")] == [3, 4, 11, 12]  # truth is of steps 1..K


def test_a_flag_of_steps_reads_the_same_syntax_and_refuses_the_rest_in_one_line() -> None:
    assert steps_arg("50-52,80") == frozenset({50, 51, 52, 80})
    for text in ("", "x", "3-1", "5,"):
        with pytest.raises(argparse.ArgumentTypeError, match="not a list of steps like 50-52,80"):
            steps_arg(text)
