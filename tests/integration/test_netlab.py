"""Partitions in the network lab (lab/netlab.py): a host per process, links cut and healed.

Skipped, with the lab's own one-line reason, where namespaces are not allowed."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common import scenario as scn
from lab.netlab import available

pytestmark = [pytest.mark.integration]
UNAVAILABLE = available()
needs_lab = pytest.mark.skipif(UNAVAILABLE is not None, reason=UNAVAILABLE or "")

DURATION_S = 20
"""Long enough to see a cut at 5 s heal at 7 s and the formation settle after it."""
STEPS = DURATION_S * 20  # dt 0.05 s
FLIGHT = ("--duration", str(DURATION_S), "--noise", "none")
UNCUT_TRACKING_MAX_M = 0.128
"""The top of the leader's tracking RMSE band over 40 uncut flights of the paper's mission
under its localisation noise, separation on (m): `python -m bench.safety --seeds 0-39`,
its localisation row (docs/results.md, "Separation over seeds")."""


PACES = {
    # as fast as this machine flies the mission: the fast solve methods, no hold but the cuts'
    # (a 20 s flight in about 1.5 s on an idle 2-core machine)
    "fast": ((), ("--leader-method", "daqp", "--follower-method", "gn")),
    # Ipopt, and every step held 20 ms more (the lab's test knob, lab/netlab.py)
    "slow": (("--step-delay-ms", "20"), ()),
}
"""Each pace: (the lab's flags, the plant's).  A change is made in flight time, so the
partition tests pass at either pace: the machine's speed must never decide them."""


def _lab(
    out: Path, *cuts: str, scenario: Path | None = None, flight=FLIGHT, pace: str = "fast"
) -> tuple[int, dict, dict]:
    """Fly the lab mission: (lab exit code, metrics document or {}, the lab's record)."""
    lab_flags, plant_flags = PACES[pace]
    cmd = [sys.executable, "-m", "lab.netlab", "--out", str(out), "--timeout", "120", *lab_flags, *cuts]
    cmd += ["--scenario", str(scenario)] if scenario else []
    done = subprocess.run([*cmd, "--", *flight, *plant_flags], capture_output=True, text=True, timeout=240)
    metrics = out / "lab" / "metrics.json"
    doc = json.loads(metrics.read_text()) if metrics.exists() else {}
    record = json.loads((out / "lab" / "netlab.json").read_text())
    # nothing of the lab outlives it: its processes died with its PID namespace
    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True).stdout.split()
    assert left == [], left
    return done.returncode, doc, record


def _log(out: Path, name: str) -> str:
    return (out / "lab" / "logs" / f"{name}.log").read_text()


def _failsafe_steps(out: Path, agent: str) -> np.ndarray:
    """The steps at which the plant flew ``agent`` on its fail-safe (no control of its own)."""
    with np.load(out / "lab" / "trajectories.npz") as data:
        return np.flatnonzero(data[f"failsafe_{agent}"])


def _assert_cut_at(out: Path, record: dict, host: str, cut: int, heal: int | None, for_s: float) -> None:
    """The lab made the cut at step ``cut`` and the heal at step ``heal`` (None: none), the
    heal no sooner than ``for_s`` of wall clock after the cut (lab/schedule.py), and the
    flight shows it: the host flies on its fail-safe from the cut's step on (its
    measurements no longer reach it), within one step, and after a heal, which the flight
    is held at until the plant sees the host back, it flies again within three steps."""
    made = [(x["host"], x["link"], x["step"]) for x in record["links"]]
    assert made == [(host, "down", cut), *([(host, "up", heal)] if heal is not None else [])], record
    assert record["not_made"] == [], record
    failsafe = _failsafe_steps(out, host)
    assert abs(int(failsafe[0]) - cut) <= 1, (failsafe[0], cut)
    if heal is not None:
        assert record["links"][1]["cut_wall_s"] >= for_s, record
        assert record["links"][1]["back_after_s"] is not None, record  # the lease declared it gone
        assert heal - 1 <= int(failsafe[-1]) <= heal + 3, (failsafe[-1], heal)


@needs_lab
@pytest.mark.parametrize("pace", PACES)
def test_a_follower_cut_off_and_healed_never_makes_a_second_leader(tmp_path: Path, pace: str) -> None:
    """f2 cut for 2 s: alone it has no quorum and claims nothing; after the heal it flies
    on under the same leader (term 0 throughout), and the tracking RMSE is within 1.5x of
    the top of the uncut flights' band (under the paper's noise: a step the cut delays past
    the plant's deadline is flown on the fail-safe, by any agent).  When f2 hears of the
    leader's going is Zenoh's: mostly while cut, after f1's (no quorum); once in CI only
    after the heal, when f1 was back, and on a loaded machine before f1's, which it then
    never heard of (f1 next, never itself, until the leader's return a moment later)."""
    code, doc, record = _lab(tmp_path, "--cut", "f2:5:2", flight=("--duration", str(DURATION_S)), pace=pace)
    assert code == 0 and set(record["codes"].values()) == {0}, record
    _assert_cut_at(tmp_path, record, "f2", 100, 140, 2.0)
    assert doc["handovers"] == [] and doc["leader"] == "leader" and doc["ignored_leader_claims"] == 0
    f2 = _log(tmp_path, "f2")
    assert "leading the formation" not in f2, f2  # cut off, it never claimed
    f1_here, computed = True, False
    for line in f2.splitlines():
        if "f1 left" in line or "f1 joined" in line:
            f1_here = "joined" in line
        elif "leader leader left" in line:
            expected = "f1 leads now" if f1_here else "no quorum of agents here: nobody takes the lead"
            assert expected in line, f2
            computed = f1_here
    if computed:
        # f2 heard of the leader's going before f1's (or never of f1's: under load Zenoh's
        # leases expire unevenly): f1, which never lost the leader, never claimed, so f2
        # follows the leader again once it is back (its return, or its term-0 claim seen
        # again, whichever f2 hears of first)
        back = (
            "leader leader is back before f1 claimed (term 1): following it again",
            "leader leads the formation (term 0)",
        )
        assert any(line in f2 for line in back), f2
    assert doc["failsafe_steps"]["f2"] > 0 and doc["steps_completed"] == STEPS
    # neither the leader nor f1 loses a step to f2's link closing (with Zenoh's default
    # thread pools the leader once stood still 2 s as it closed: runtime.bus.ZENOH_RUNTIME)
    assert doc["failsafe_steps"]["leader"] == 0 and doc["failsafe_steps"]["f1"] == 0, doc["failsafe_steps"]
    # a noisy loop is judged against the band of uncut flights, not one seed's: a cut moves
    # this chaotic loop onto another path (once 1.64x one uncut seed, inside the band)
    assert doc["tracking_rmse_m"] <= 1.5 * UNCUT_TRACKING_MAX_M, doc["tracking_rmse_m"]


@needs_lab
@pytest.mark.parametrize("pace", PACES)
def test_a_leader_cut_off_and_healed_steps_down_to_the_majoritys_leader(tmp_path: Path, pace: str) -> None:
    """The leader cut for 2 s: f1 and f2 (two of three) pass the lead to f1 for term 1;
    when the link heals the old leader sees the later term of its successor, withdraws
    its claim and flies on as a follower: one handover, one leader after it."""
    code, doc, record = _lab(tmp_path, "--cut", "leader:5:2", pace=pace)
    assert code == 0 and set(record["codes"].values()) == {0}, record
    _assert_cut_at(tmp_path, record, "leader", 100, 140, 2.0)
    assert [(h["leader"], h["term"]) for h in doc["handovers"]] == [("f1", 1)]
    assert doc["steps_completed"] == STEPS and doc["leader"] == "f1"
    assert "withdrawing my claim: f1 leads (term 1)" in _log(tmp_path, "leader")
    assert "leading the formation (term 1)" in _log(tmp_path, "f1")


@needs_lab
@pytest.mark.parametrize("pace", PACES)
def test_a_leader_cut_for_good_is_replaced_within_half_a_second_and_the_mission_completes(
    tmp_path: Path, pace: str
) -> None:
    """How soon the cut is seen is the transport lease (docs/deploy.md): with a 300 ms
    lease f1 leads within 0.5 s of the cut (with the default 1 s, about 1.0 s)."""
    code, doc, record = _lab(tmp_path, "--forever", "leader:5", "--lease-ms", "300", pace=pace)
    assert code == 0, record
    _assert_cut_at(tmp_path, record, "leader", 100, None, 0.0)
    assert [(h["leader"], h["term"]) for h in doc["handovers"]] == [("f1", 1)]
    assert doc["steps_completed"] == STEPS and doc["failsafe_steps"]["f1"] <= 10
    (cut,) = [e["wall_s"] for e in record["links"] if e["link"] == "down"]
    (leads,) = [
        line for line in _log(tmp_path, "f1").splitlines() if "leading the formation (term 1)" in line
    ]
    assert 0.0 < (_seconds_of_day(leads.split()[0]) - _seconds_of_day(cut)) % 86400 < 0.5, (leads, cut)


def _seconds_of_day(stamp: str | float) -> float:
    """A log line's local ``HH:MM:SS.mmm`` or a wall time (s), as seconds since midnight."""
    if isinstance(stamp, float):
        t = time.localtime(stamp)
        return t.tm_hour * 3600 + t.tm_min * 60 + t.tm_sec + stamp % 1
    hours, minutes, seconds = stamp.split(":")
    return int(hours) * 3600 + int(minutes) * 60 + float(seconds)


@needs_lab
def test_a_host_cut_before_the_start_stops_the_rest_with_one_line(tmp_path: Path) -> None:
    """f2's link is down from the start: the plant gives up after its start timeout and
    says so; the logger and the other agents exit 2 by themselves, each with one line."""
    quick = tmp_path / "quick-start.toml"
    text = scn.DEFAULT_SCENARIO.read_text()
    # long enough for every process that can come to be up on a busy machine (seen once
    # at 4 s: f1, still starting, was named with f2), short enough to keep the test quick
    quick.write_text(text.replace("start_timeout_s = 60.0", "start_timeout_s = 10.0"))
    code, doc, record = _lab(tmp_path / "lab", "--forever", "f2:0", scenario=quick)
    assert code == 1 and doc == {}
    # down from the launch: before any step (there is none)
    assert [(x["host"], x["link"], x["step"]) for x in record["links"]] == [("f2", "down", None)], record
    stayed = ("plant", "logger", "leader", "f1")
    assert {n: record["codes"][n] for n in stayed} == dict.fromkeys(stayed, 2), record
    for name in ("logger", "leader", "f1"):  # one line each
        log = _log(tmp_path / "lab", name)
        assert log.count("the plant aborted the mission (start timeout: f2 never joined)") == 1, name


@needs_lab
def test_five_percent_loss_from_the_start_still_starts_and_completes(tmp_path: Path) -> None:
    """Every agent's link drops 5 % of frames each way (lab/link.py) from before the start."""
    cmd = [
        sys.executable,
        "-m",
        "lab.netlab",
        "--out",
        str(tmp_path),
        "--link",
        "*:0:0.05",
        "--timeout",
        "120",
    ]
    done = subprocess.run(
        [*cmd, "--", "--duration", "10", "--noise", "none"], capture_output=True, timeout=240
    )
    record = json.loads((tmp_path / "lab" / "netlab.json").read_text())
    assert done.returncode == 0 and set(record["codes"].values()) == {0}, record
    doc = json.loads((tmp_path / "lab" / "metrics.json").read_text())
    assert doc["steps_completed"] == scn.load(overrides={"time.duration_s": 10.0}).time.steps
