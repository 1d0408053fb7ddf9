"""`formation up`, the README's mission command, as a user runs it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from recorder.flight_log import read_log

pytestmark = pytest.mark.integration


def _pids_of_run(run: str) -> list[int]:
    """Processes whose command line names the run (walks /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if f"--run {run} " in f"{cmd} " and int(entry.name) != os.getpid():
                found.append(int(entry.name))
    return found


def test_up_flies_the_mission_and_prints_the_table(tmp_path: Path) -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "mission.cli",
            "up",
            "--noise",
            "none",
            "--duration",
            "2",
            "--run",
            "up-ok",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr
    assert "leader" in out.stdout and "RMSE [m]" in out.stdout
    doc = json.loads((tmp_path / "up-ok" / "metrics.json").read_text())
    assert doc["steps"] == 40 and doc["tracking_rmse_m"] < 1e-4
    assert _pids_of_run("up-ok") == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_to_up_stops_every_child(tmp_path: Path, sig: int) -> None:
    run = f"up-stop-{int(sig)}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "mission.cli", "up", "--realtime", "--run", run, "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while len(_pids_of_run(run)) < 6 and time.monotonic() < deadline:  # up + plant + logger + 3 agents
            time.sleep(0.1)
        assert len(_pids_of_run(run)) >= 6
        flight = tmp_path / run / "flight.mcap"
        while not flight.exists() and time.monotonic() < deadline:  # the logger is recording
            time.sleep(0.05)
        plant_log = tmp_path / run / "logs" / "plant.log"
        while " plant INFO start: " not in _text(plant_log) and time.monotonic() < deadline:
            time.sleep(0.05)  # the flight is under way: stopped mid-flight, not before it
        assert " plant INFO start: " in _text(plant_log)
        signalled = time.monotonic()
        os.kill(proc.pid, sig)
        # up gives its children Mission.stop's grace, then kills what is left: it is gone by
        # then whatever the load (15 s only guards against a hang), and none outlives it
        proc.wait(timeout=15)
        gone_by = time.monotonic() + 5  # a process just SIGKILLed may still be torn down
        while _pids_of_run(run) and time.monotonic() < gone_by:
            time.sleep(0.02)
        assert _pids_of_run(run) == []
        (tmp_path / "stopped_s.txt").write_text(f"{time.monotonic() - signalled:.3f}")
        # the logger finalised its flight log (summary written) on the way out
        assert read_log(tmp_path / run / "flight.mcap").complete
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for pid in _pids_of_run(run):
            os.kill(pid, signal.SIGKILL)


def _text(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else ""


def test_up_compiled_fills_the_cache_first_and_agents_compile_nothing(tmp_path: Path) -> None:
    """`formation up --compiled`: the launcher compiles each problem shape once, before any
    process starts; the agents then load the cached libraries (no compile, no VM fallback)."""
    env = dict(os.environ, QUAD_FORMATION_CACHE=str(tmp_path / "cache"))
    argv = [sys.executable, "-m", "mission.cli", "up", "--compiled", "--noise", "none", "--duration", "1"]
    argv += ["--quiet", "--out", str(tmp_path), "--run", "cc"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=240, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert len(list((tmp_path / "cache").glob("ocp-*.so"))) == 2  # leader's, followers'
    logs = "".join(p.read_text() for p in (tmp_path / "cc" / "logs").glob("*.log"))
    assert "VM instead" not in logs
    doc = json.loads((tmp_path / "cc" / "metrics.json").read_text())
    assert doc["tracking_rmse_m"] < 1e-3


def test_two_ups_at_once_in_one_directory_make_two_complete_separate_runs(tmp_path: Path) -> None:
    """Started together, with no certificates yet: one CA made under the lock, two run names
    (a random tag beside the second), two complete flights."""
    env = {k: v for k, v in os.environ.items() if k != "QUAD_FORMATION_PKI"}  # ./pki, made by both
    cmd = [sys.executable, "-m", "mission.cli", "up", "--noise", "none", "--duration", "1", "--quiet"]
    procs = [
        subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for _ in range(2)
    ]
    try:
        outs = [p.communicate(timeout=180) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2, runs
    for run in runs:
        assert json.loads((run / "metrics.json").read_text())["steps"] == 20, run
        assert read_log(run / "flight.mcap").complete, run


def test_the_card_commands_run_twice_keep_both_flight_logs(tmp_path: Path) -> None:
    """The design card's commands default to --run mission: the second flight is recorded
    into runs/mission.2, the first is never truncated; `formation up --run mission` then
    refuses the name instead of reading the wrong run."""
    from mission.launcher import Mission, free_port, mission_commands

    for flight in (1, 2):
        port = free_port()
        specs = mission_commands(
            ("leader", "f1", "f2"),
            scenario_args=("--noise", "none", "--duration", "1"),
            port=port,
            out=str(tmp_path / "runs"),
        )
        with Mission(specs, tmp_path / f"logs-{flight}", port) as mission:
            mission.wait(120)
        assert set(mission.stop().values()) == {0}, flight
    first, second = tmp_path / "runs" / "mission", tmp_path / "runs" / "mission.2"
    for run in (first, second):
        assert read_log(run / "flight.mcap").complete and (run / "metrics.json").exists(), run
    second_log = (tmp_path / "logs-2" / "logger.log").read_text()
    assert "holds a flight already: recording this one into" in second_log
    up = [sys.executable, "-m", "mission.cli", "up", "--run", "mission", "--out", str(tmp_path / "runs")]
    out = subprocess.run(up, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "holds a flight already" in out.stderr, out.stderr


def test_up_and_sim_fly_the_same_set_alike(tmp_path: Path) -> None:
    """Every ``--set`` form ``formation sim`` takes, ``formation up`` hands on to its
    processes exactly: an inline table in a list (a cost term from the command line), a
    string, a number. Both write metrics.json and trajectories.npz, and they agree."""
    import numpy as np

    flags = [
        "--set",
        'cost.terms=[{kind = "velocity", weight = 0.02, roles = "followers"}]',
        "--set",
        'noise.kind="process"',
        "--set",
        "seed=5",
        "--duration",
        "2",
        "--out",
        str(tmp_path),
    ]
    cli = [sys.executable, "-m", "mission.cli"]
    for command, run in (("up", "set-up"), ("sim", "set-sim")):
        done = subprocess.run(
            [*cli, command, *flags, "--run", run], capture_output=True, text=True, timeout=180
        )
        assert done.returncode == 0, done.stderr
        assert "cost terms velocity" in done.stdout  # what flew, on the console
    up = json.loads((tmp_path / "set-up" / "metrics.json").read_text())
    sim = json.loads((tmp_path / "set-sim" / "metrics.json").read_text())
    assert up["configuration"] == sim["configuration"]
    assert up["configuration"]["cost_terms"] == [
        {"name": "velocity", "from": "built-in", "roles": "followers"}
    ]
    with (
        np.load(tmp_path / "set-up" / "trajectories.npz") as a,
        np.load(tmp_path / "set-sim" / "trajectories.npz") as b,
    ):
        for agent in ("leader", "f1", "f2"):
            np.testing.assert_allclose(a[f"states_{agent}"], b[f"states_{agent}"], rtol=0, atol=1e-9)
