"""Fault injection's flags (agents/faults.py): what each reads, what it refuses, when it is due."""

from __future__ import annotations

import argparse

import pytest

from agents.faults import Faults, LeadClaim, parse_claim, parse_crash, parse_lie


def test_a_crash_is_due_from_the_step_at_its_flight_time_on() -> None:
    faults = Faults(crash_at_s=parse_crash("3"))
    dt = 0.05
    assert not faults.crashes_at(59, dt)
    assert faults.crashes_at(60, dt) and faults.crashes_at(61, dt)  # 60 * 0.05 is 3.0000000000000004
    assert not Faults().crashes_at(10**6, dt)


@pytest.mark.parametrize("text", ["soon", "-1", "nan", ""])
def test_a_crash_time_that_is_not_a_flight_time_is_refused(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="flight time"):
        parse_crash(text)


def test_the_lie_and_the_claim_read_their_fields() -> None:
    assert parse_lie("-0.6:2:2") == (-0.6, 2.0, 2.0)
    assert parse_claim("start:1") == LeadClaim(1, None)
    assert parse_claim("2.5:7") == LeadClaim(7, 2.5)
    bad_ones = (("1:2", parse_lie), ("0:-1:1", parse_lie), ("start:0", parse_claim), ("x:1", parse_claim))
    for bad, parse in bad_ones:
        with pytest.raises(argparse.ArgumentTypeError):
            parse(bad)
