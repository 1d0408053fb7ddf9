"""bench/exchange.py: the plan exchange a deployment has, over the real bus between two
processes (its timings are measured there, never asserted here)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration


def test_every_plan_is_answered_over_mutual_tls_and_nothing_is_rejected() -> None:
    cmd = [sys.executable, "-m", "bench.exchange", "--rounds", "30", "--period-ms", "2"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["rounds"] == 30 and doc["lost"] == 0 and doc["rejected"] == {}, doc
    trip, one_way = doc["round_trip_ms"], doc["one_way_ms"]
    assert 0 < trip["median"] <= trip["p95"] <= trip["max"]
    assert one_way["median"] == pytest.approx(trip["median"] / 2)
    assert doc["decode_ms"] > 0


def test_bad_arguments_fail_with_a_usage_line() -> None:
    cmd = [sys.executable, "-m", "bench.exchange", "--rounds", "0"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--rounds must be at least 1" in out.stderr
