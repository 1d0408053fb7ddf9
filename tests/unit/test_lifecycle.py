"""The CPU meter every process logs with, and the parse the benches read it back with."""

from __future__ import annotations

from common.lifecycle import CpuMeter


def test_cpu_summary_round_trips_through_a_log_line() -> None:
    meter = CpuMeter()
    assert meter.summary(10) == "cpu n/a"
    meter.start()
    sum(i * i for i in range(200_000))  # some CPU to measure
    line = f"12:00:00.000 agent[f1] INFO done: 10 steps ({meter.summary(10)}), 0 solver fallbacks"
    ms = CpuMeter.ms_per_step(line)
    assert ms is not None and ms > 0
    assert CpuMeter.ms_per_step("no figure here") is None
