"""The CPU meter every process logs with, and the parse the benches read it back with."""

from __future__ import annotations

import pytest

from runtime.lifecycle import CpuMeter


def test_cpu_summary_round_trips_through_a_log_line() -> None:
    meter = CpuMeter()
    assert meter.summary(10) == "cpu n/a"
    meter.start()
    sum(i * i for i in range(200_000))  # some CPU to measure
    line = f"12:00:00.000 agent[f1] INFO done: 10 steps ({meter.summary(10)}), 0 solver fallbacks"
    ms = CpuMeter.ms_per_step(line)
    assert ms is not None and ms > 0
    assert CpuMeter.ms_per_step("no figure here") is None


def test_every_entry_point_maps_bad_input_to_exit_2_in_one_line() -> None:
    from agents.compiled import CompileError
    from common.errors import PeerTimeout
    from common.scenario import ScenarioError
    from runtime.bus import BusError
    from runtime.process import guarded

    said: list[str] = []
    for exc in (
        ScenarioError("time.dt_s", "must be > 0"),
        BusError("x"),
        CompileError("y"),
        PeerTimeout("z"),
    ):

        def body(exc: Exception = exc) -> int:
            raise exc

        assert guarded(said.append, body) == 2
    assert said[0] == "scenario error: time.dt_s: must be > 0" and len(said) == 4

    def bug() -> int:
        raise KeyError("a bug is not bad input")

    with pytest.raises(KeyError):
        guarded(said.append, bug)
