"""The distributed mission reproduces the single-process closed loop, in both topologies."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import pytest

from common import scenario as scn
from common.bus import BusConfig, Keys, open_session
from common.presence import Presence
from mission.closed_loop import closed_loop_metrics, run_closed_loop
from tests.integration.conftest import kill_at_step, signal_at_step

pytestmark = pytest.mark.integration

CASES = [
    ("peer", "none", ()),
    ("router", "both", ("--seed", "7")),
]


def _no_survivors(run) -> None:
    for pid in run.pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.parametrize(("topology", "noise", "extra"), CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_lockstep_mission_equals_single_process(spawn, topology: str, noise: str, extra: tuple) -> None:
    run = spawn(topology, ("--noise", noise, *extra))
    assert all(code == 0 for name, code in run.codes.items() if name != "router"), run.codes
    _no_survivors(run)
    scenario = scn.load(overrides={"noise.kind": noise, **({"seed": int(extra[1])} if extra else {})})
    reference = run_closed_loop(scenario)
    for agent in scenario.agents.ids:
        np.testing.assert_allclose(run.states(agent), reference.states[agent], rtol=0, atol=1e-9)
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    ref_doc = closed_loop_metrics(scenario, reference, run="ref")
    assert doc["tracking_rmse_m"] == pytest.approx(ref_doc["tracking_rmse_m"], rel=1e-9)
    for f, v in ref_doc["formation_rmse_m"].items():
        assert doc["formation_rmse_m"][f] == pytest.approx(v, rel=1e-9)
    assert doc["steps"] == 200 and doc["deadline_misses"] == {"leader": 0, "f1": 0, "f2": 0}
    assert set(doc["solve_ms"]) == {"leader", "f1", "f2"} and doc["solve_ms"]["f1"]["median"] > 0


def _garbage(_mission, port: int, run: str) -> None:
    """Publish malformed payloads on every key of the run while it flies (bounded count)."""
    prefix = f"formation/{run}"
    bad = [
        b"\x00\xff garbage",
        msgpack.packb([1, 2, 3]),
        msgpack.packb({"v": 99, "kind": "control", "agent": "leader", "step": 0, "u": [0.3, 0.0]}),
        msgpack.packb({"v": 1, "kind": "control", "agent": "leader", "step": 0, "u": [float("nan"), 0.0]}),
        msgpack.packb({"v": 1, "kind": "plan", "agent": "f2", "step": 1, "rows": 3, "states": [0.0] * 18}),
        msgpack.packb({"v": 1, "kind": "measurement", "agent": "ghost", "step": 1, "t_s": 0.0}),
    ]
    keys = [
        f"{prefix}/{t}/{a}"
        for t in ("control", "plan", "measurement", "truth")
        for a in ("leader", "f1", "f2")
    ]
    keys.append(f"{prefix}/event")
    bus = BusConfig(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), run=run)
    with open_session(bus) as session:
        presence = Presence(session, Keys(run))
        # the logger declares its token after its subscribers: from then on it hears the garbage
        assert presence.wait_for({"plant", "logger"}, timeout_s=60)
        presence.undeclare()
        for _ in range(10):
            for k in keys:
                for payload in bad:
                    session.put(k, payload)
            time.sleep(0.02)


def test_malformed_payloads_are_counted_and_dropped(spawn) -> None:
    clean = run_closed_loop(scn.load(overrides={"noise.kind": "none"}))
    run = spawn("peer", ("--noise", "none"), during=_garbage)
    assert all(code == 0 for code in run.codes.values()), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert sum(doc["rejected_messages"].values()) > 0
    for agent in ("leader", "f1", "f2"):
        np.testing.assert_allclose(run.states(agent), clean.states[agent], rtol=0, atol=1e-9)


def _agent(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "agents.run", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def test_unreachable_router_is_one_line_and_exit_2() -> None:
    bad = _agent("--id", "leader", "--mode", "client", "--connect", "tcp/127.0.0.1:9")
    assert bad.returncode == 2 and "not reachable" in bad.stderr and "Traceback" not in bad.stderr


def test_unknown_agent_id_exits_2() -> None:
    bad = _agent("--id", "ghost", "--scenario", str(scn.DEFAULT_SCENARIO), "--listen", "tcp/127.0.0.1:0")
    assert bad.returncode == 2 and "unknown agent id 'ghost'" in bad.stderr and "Traceback" not in bad.stderr


def test_killed_follower_gets_the_failsafe_and_the_others_fly_on(spawn) -> None:
    run = spawn("peer", ("--noise", "none"), during=kill_at_step("f1", 40))
    assert run.codes["f1"] == -signal.SIGKILL
    assert all(code == 0 for name, code in run.codes.items() if name != "f1"), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps"] == 200 and doc["steps_completed"] == 200
    assert 100 < doc["failsafe_steps"]["f1"] < 161  # killed at step >= 40, hover from then on
    assert doc["failsafe_steps"]["leader"] == doc["failsafe_steps"]["f2"] == 0
    assert doc["tracking_rmse_m"] < 1e-4  # the leader never waited on the dead follower
    assert "f1 left" in run.log("plant")


def _kill_and_restart_f1(mission, port: int, run: str) -> None:
    """SIGKILL f1 at step 40, then start it again with the very same command."""
    kill_at_step("f1", 40)(mission, port, run)
    mission.procs["f1"].wait(10)
    spec = next(s for s in mission.specs if s.name == "f1")
    log = open(mission.log_dir / "f1-restarted.log", "wb")  # noqa: SIM115 - closed by Mission.stop
    mission._files.append(log)
    mission.procs["f1-restarted"] = subprocess.Popen(
        spec.argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )


def test_restarted_follower_rejoins_and_the_formation_reforms(spawn) -> None:
    run = spawn("peer", ("--noise", "none"), during=_kill_and_restart_f1)
    assert run.codes["f1"] == -signal.SIGKILL
    assert all(c == 0 for n, c in run.codes.items() if n != "f1"), run.codes
    log = run.log("f1-restarted")
    joined = int(log.split("joined the mission at step ")[1].split()[0])
    with np.load(run.run_dir / "trajectories.npz") as data:
        failsafe = data["failsafe_f1"]
        states = {a: data[f"states_{a}"] for a in ("leader", "f1", "f2")}
    gone = int(np.argmax(failsafe))
    assert 40 <= gone < joined and failsafe[gone:joined].all()  # hovered while it was gone
    assert not failsafe[joined + 3 :].any()  # and flies again within 3 steps of its return
    # the formation re-forms: f1's distance errors under 0.05 m within 2 s (40 steps)
    settle = joined + 40
    for other in ("leader", "f2"):
        gaps = np.linalg.norm(states["f1"][settle:, [0, 2]] - states[other][settle:, [0, 2]], axis=1)
        assert np.max(np.abs(gaps - 0.5)) < 0.05, other


def _hang_f1(mission, port: int, run: str) -> None:
    """SIGSTOP f1 at step 40, time how soon the swarm sees it gone, SIGKILL it after the end."""
    left = threading.Event()
    bus = BusConfig(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), run=run)
    with open_session(bus) as session:
        presence = Presence(
            session, Keys(run), on_change=lambda n, up: left.set() if n == "f1" and not up else None
        )
        signal_at_step("f1", 40, signal.SIGSTOP)(mission, port, run)
        stopped = time.monotonic()
        assert left.wait(30), "the hung agent was never declared gone"
        detect_s = time.monotonic() - stopped
        presence.undeclare()
    (mission.log_dir / "hang.json").write_text(json.dumps({"detect_s": detect_s}))
    mission.procs["plant"].wait(120)  # the mission goes on without it
    mission.procs["f1"].send_signal(signal.SIGKILL)


def test_hung_agent_gets_the_failsafe_and_the_lease_removes_it(spawn) -> None:
    run = spawn("peer", ("--noise", "none"), during=_hang_f1)
    assert all(c == 0 for n, c in run.codes.items() if n != "f1"), run.codes
    detect_s = json.loads((run.run_dir / "logs" / "hang.json").read_text())["detect_s"]
    assert detect_s < 3.0  # lease 1 s (transport/link/tx/lease), with slack for a loaded machine
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps_completed"] == 200
    assert 100 < doc["failsafe_steps"]["f1"] < 161
    assert doc["failsafe_steps"]["leader"] == doc["failsafe_steps"]["f2"] == 0
    assert "f1 left" in run.log("plant")


def test_injected_solver_failures_fly_the_shifted_plan_and_recover(spawn) -> None:
    clean = run_closed_loop(scn.load(overrides={"noise.kind": "none"}))
    run = spawn("peer", ("--noise", "none"), extra_args={"f1": ("--fail-solves", "50-52,120")})
    assert all(c == 0 for c in run.codes.values()), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["solver_fallbacks"] == {"leader": 0, "f1": 4, "f2": 0}
    assert doc["deadline_misses"]["f1"] == 0  # a fallback is a control, not a miss
    assert "injected solver failure: shifted previous plan (age 3)" in run.log("f1")
    assert max(doc["formation_rmse_m"].values()) < 1e-3  # three steps of the old plan cost little
    # the leader does not depend on f1: its trajectory is the clean one
    np.testing.assert_allclose(run.states("leader"), clean.states["leader"], rtol=0, atol=1e-9)
    assert not np.array_equal(run.states("f1"), clean.states["f1"])
