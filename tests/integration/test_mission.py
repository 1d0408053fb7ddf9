"""The distributed mission reproduces the single-process closed loop, in both topologies."""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from common import names
from common import scenario as scn
from common.scenario_cli import setting_args
from mission.closed_loop import closed_loop_metrics, run_closed_loop
from mission.launcher import Mission, free_port, mission_commands
from recorder.flight_log import read_log
from runtime import wire
from runtime.bus import BusConfig, Keys, endpoint, open_session
from runtime.lifecycle import CpuMeter
from runtime.pki import Credentials, pki_dir
from runtime.presence import Presence
from tests.integration.conftest import kill_at_step, observer, relaunch, send, wait_for_line

pytestmark = pytest.mark.integration

CASES = [
    ("peer", "none", ()),
    ("router", "both", ("--seed", "7")),
]
MISSED = "10-14,30"
"""In the router case the logger loses every message of these steps on its way in
(``--miss-steps``) and asks the senders' histories for them at the end (runtime/history.py)."""


NEW_OPTIONS = {
    "estimator.kind": "ekf",
    "plant.model": "nonlinear",
    "safety.right_of_way": False,
    "cost.terminal": "lqr",
    "solver.plan_model": "nonlinear",
    "solver.leader_method": "rti",
    "safety.track_growth_m_s": 0.1,
    "safety.guard_sensed": True,
    "solver.move_block": 2,
    "noise.kind": "both",
    "seed": 7,
    "time.duration_s": 4.0,
}
"""The options that are not the default, all at once (over 4 s: the followers' nonlinear
MPC by Ipopt is the suite's slowest solve): agents/estimator.py's EKF on the
nonlinear plant, every agent yielding to every other (right of way off), the LQR terminal
weight, nonlinear MPC (the leader's by the real-time iteration, the followers' by Ipopt),
a sensed track's uncertainty grown over the horizon, the sensed guard, move blocking."""


def test_lockstep_mission_with_the_optional_ingredients_equals_single_process(spawn, unhurried: Path) -> None:
    run = spawn("peer", setting_args(NEW_OPTIONS), scenario_file=unhurried)
    assert all(code == 0 for code in run.codes.values()), run.codes
    scenario = scn.load(unhurried, overrides=NEW_OPTIONS)
    reference = run_closed_loop(scenario)
    for agent in scenario.agents.ids:
        np.testing.assert_allclose(run.states(agent), reference.states[agent], rtol=0, atol=1e-9)


SPACE = {
    "noise.kind": "both",
    "seed": 3,
    "time.duration_s": 4.0,
    "solver.leader_method": "daqp",
    "solver.follower_method": "gn",
}


def test_a_lockstep_flight_in_space_equals_single_process(spawn, tmp_path: Path) -> None:
    """scenarios/helix.toml over Zenoh: 12 states and 4 inputs on the wire (protocol v4),
    four agents in their tetrahedron, by the fast paths, with both noise kinds."""
    unhurried = tmp_path / "helix.toml"
    text = (scn.DEFAULT_SCENARIO.parent / "helix.toml").read_text()
    # Ipopt's cap well inside the deadline: a fast solve stopped short is then taken over by
    # Ipopt, as in one process, never flown for want of time (agents/ocp.py solve_problem)
    unhurried.write_text(text + "\n[solver]\nmax_wall_time_s = 5.0\n\n[runtime]\nstep_deadline_s = 30.0\n")
    run = spawn("peer", setting_args(SPACE), scenario_file=unhurried)
    assert all(code == 0 for code in run.codes.values()), run.codes
    scenario = scn.load(unhurried, overrides=SPACE)
    reference = run_closed_loop(scenario)
    for agent in scenario.agents.ids:
        assert run.states(agent).shape == (81, 12)
        np.testing.assert_allclose(run.states(agent), reference.states[agent], rtol=0, atol=1e-9)
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    ref_doc = closed_loop_metrics(scenario, reference, run="ref")
    assert doc["tracking_rmse_m"] == pytest.approx(ref_doc["tracking_rmse_m"], rel=1e-9)
    assert doc["pair_distance_rmse_m"] == pytest.approx(ref_doc["pair_distance_rmse_m"], rel=1e-9)
    assert doc["lost_messages"] == {} and doc["steps"] == 80


def _no_survivors(run) -> None:
    for pid in run.pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


@pytest.mark.parametrize(("topology", "noise", "extra"), CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_lockstep_mission_equals_single_process(
    spawn, unhurried: Path, topology: str, noise: str, extra: tuple
) -> None:
    missing = {"logger": ("--miss-steps", MISSED)} if topology == "router" else None
    run = spawn(topology, ("--noise", noise, *extra), scenario_file=unhurried, extra_args=missing)
    assert all(code == 0 for name, code in run.codes.items() if name != "router"), run.codes
    _no_survivors(run)
    scenario = scn.load(
        unhurried, overrides={"noise.kind": noise, **({"seed": int(extra[1])} if extra else {})}
    )
    assert scenario.estimator.kind == "kalman" and scenario.sensor_model().unobserved  # filter on
    reference = run_closed_loop(scenario)
    for agent in scenario.agents.ids:
        np.testing.assert_allclose(run.states(agent), reference.states[agent], rtol=0, atol=1e-9)
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    ref_doc = closed_loop_metrics(scenario, reference, run="ref")
    assert doc["tracking_rmse_m"] == pytest.approx(ref_doc["tracking_rmse_m"], rel=1e-9)
    assert doc["configuration"] == ref_doc["configuration"]  # what flew, named alike
    assert doc["configuration"]["estimator"] == {"name": "kalman", "from": "built-in"}
    for f, v in ref_doc["formation_rmse_m"].items():
        assert doc["formation_rmse_m"][f] == pytest.approx(v, rel=1e-9)
    assert doc["steps"] == 200 and doc["deadline_misses"] == {"leader": 0, "f1": 0, "f2": 0}
    assert set(doc["solve_ms"]) == {"leader", "f1", "f2"} and doc["solve_ms"]["f1"]["median"] > 0
    # the record is whole: every message each sender says it put was recorded, kind by kind
    assert doc["lost_messages"] == {}, doc["lost_messages"]
    for kind in ("measurement", "truth", "control", "estimate"):
        for agent in scenario.agents.ids:
            assert doc["messages"][kind][agent] == {"sent": 200, "recorded": 200}, (kind, agent)
    for agent in scenario.agents.ids:  # a prior plan, then one a step
        assert doc["messages"]["plan"][agent] == {"sent": 201, "recorded": 201}, agent
    assert doc["messages"]["event"]["plant"] == {"sent": 2, "recorded": 2}  # start, end
    # what the logger lost on the way in, each sender's history answered for, through the router
    kept = ("control", "estimate", "measurement", "plan", "truth")
    recovered = {k: dict.fromkeys(scenario.agents.ids, 6) for k in kept} if missing else {}
    assert doc["recovered_messages"] == recovered
    topics = Counter(topic for topic, _, _ in read_log(run.run_dir / "flight.mcap").messages)
    for agent in scenario.agents.ids:
        assert [topics[f"/{k}/{agent}"] for k in kept] == [200, 200, 200, 201, 200], agent
    # every process says what it cost a step (bench/mission.py reads it); the logger's is its
    # flight's, its files written after the end are logged apart
    cpu = CpuMeter.per_process(run.run_dir / "logs")
    for name in ("plant", "logger", *scenario.agents.ids):
        assert (cpu[name] or 0.0) > 0.0, name
    assert "in flight cpu" in run.log("logger") and "after it for the scene and files" in run.log("logger")


def _f64(values: list[float]) -> bytes:
    return np.array(values, dtype="<f8").tobytes()


def _bad_payloads(rng: random.Random, key_agent: str) -> list[bytes]:
    """Every kind of malformed payload, seeded: raw bytes, odd msgpack values, wrong schema
    version, NaN and inf, wrong and huge arrays, forged sender ids, wrong types."""
    forged = "f2" if key_agent != "f2" else "leader"
    out = [rng.randbytes(rng.randint(0, 300)) for _ in range(150)]
    out += [msgpack.packb(v) for v in ([1, 2, 3], "text", 42, None, 3.5, {"v": 1}, {"kind": "plan"})]
    for kind in ("measurement", "truth", "control", "plan"):
        base = {"v": wire.SCHEMA_VERSION, "kind": kind, "agent": key_agent, "step": 500, "t_s": 1.0}
        base.update(state=_f64([0.0] * 6), control=_f64([0.27, 0.0]), failsafe=False, u=_f64([0.27, 0.0]))
        base.update(solve_s=0.001, iterations=1, rows=31, states=_f64([0.0] * 186), prior=False, success=True)
        variants = [
            {"v": 0},
            {"v": "2"},
            {"agent": forged},
            {"agent": "ghost"},
            {"step": -3},
            {"step": 2.5},
            {"state": _f64([math.nan] * 6), "u": _f64([math.nan, 0.0]), "states": _f64([math.inf] * 186)},
            {"state": _f64([0.0] * 7), "u": _f64([0.0] * 3), "rows": 100_000},
            {"state": _f64([0.0] * 60_000), "u": _f64([0.0] * 60_000), "states": _f64([0.0] * 60_000)},
            {"state": [0.0] * 6, "u": [0.27, 0.0], "states": [0.0] * 186},  # schema 1's lists
            {"state": "x", "u": "x", "states": "x"},
        ]
        out += [msgpack.packb({**base, **change}) for change in variants]
    keys = ["v", "kind", "agent", "step", "u", "x"]
    values = [1, "a", None, [1.0], {"k": 2}]
    out += [msgpack.packb({rng.choice(keys): rng.choice(values)}) for _ in range(40)]
    return out


def _fuzz(mission, port: int, run: str, report: dict) -> None:
    """While the mission flies, publish thousands of bad payloads on every key, then replay
    real messages of early steps once the mission is well past them."""
    rng = random.Random(1234)
    prefix = f"formation/{run}"
    captured: dict[str, bytes] = {}
    reached = threading.Event()

    expect = wire.Expect(frozenset({"leader", "f1", "f2"}))

    def capture(sample) -> None:
        key = str(sample.key_expr)
        topic = key.split("/")[2]
        try:  # only the real messages (ours are bad by construction)
            msg = wire.decode(
                sample.payload.to_bytes(), wire.KINDS.named(topic).cls, expect, key.rsplit("/", 1)[-1]
            )
        except wire.WireError:
            return
        captured.setdefault(key, sample.payload.to_bytes())
        if key.endswith("truth/leader") and msg.step >= 60:
            reached.set()

    logged = 0  # payloads on keys the logger subscribes to: it must reject every one
    block = zenoh.CongestionControl.BLOCK
    with observer(port, run, insecure=True) as (session, ready):
        presence = Presence(session, Keys(run))
        assert presence.wait_for({"plant", "logger"}, timeout_s=60)
        presence.undeclare()
        sub = session.declare_subscriber(f"{prefix}/**", capture)
        ready()  # the mission starts now, while the garbage flies
        for topic in ("control", "plan", "measurement", "truth"):
            for a in ("leader", "f1", "f2"):
                for payload in _bad_payloads(rng, a):
                    session.put(f"{prefix}/{topic}/{a}", payload, congestion_control=block)
                    logged += 1
        for _ in range(100):
            session.put(f"{prefix}/event", rng.randbytes(rng.randint(0, 200)), congestion_control=block)
            logged += 1
        assert reached.wait(60)
        sub.undeclare()
        topics = ("truth", "control", "plan", "measurement")
        replays = {k: v for k, v in captured.items() if k.split("/")[2] in topics}
        for key, payload in replays.items():
            for _ in range(5):
                session.put(key, payload, congestion_control=block)
                logged += 1
    report["logged"] = logged
    report["replayed_keys"] = len(replays)


def test_fuzzed_bus_changes_nothing_and_every_bad_payload_is_counted(spawn) -> None:
    """The second line of defence, message validation, met head on: on an --insecure
    mission (with TLS and access control the garbage would not reach anyone,
    test_security.py) every bad payload and replay reaches the logger and is rejected."""
    clean = run_closed_loop(scn.load(overrides={"noise.kind": "both", "seed": 3}))
    report: dict = {}
    fuzz = lambda m, p, r: _fuzz(m, p, r, report)  # noqa: E731
    run = spawn("peer", ("--noise", "both", "--seed", "3"), during=fuzz, insecure=True)
    assert all(code == 0 for code in run.codes.values()), run.codes
    assert report["logged"] > 2500 and report["replayed_keys"] >= 12
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert sum(doc["rejected_messages"].values()) == report["logged"], doc["rejected_messages"]
    assert sum(doc["plant_rejected_messages"].values()) > 0
    for agent in ("leader", "f1", "f2"):
        np.testing.assert_allclose(run.states(agent), clean.states[agent], rtol=0, atol=1e-9)


def _agent(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "agents.run", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def test_unreachable_router_is_one_line_and_exit_2() -> None:
    bad = _agent(
        "--id", "leader", "--mode", "client", "--connect", "tls/127.0.0.1:9", "--connect-timeout", "2"
    )
    assert bad.returncode == 2 and "not reachable" in bad.stderr and "Traceback" not in bad.stderr


def test_unknown_agent_id_exits_2() -> None:
    # --insecure: with TLS the missing certificate of 'ghost' would be the first error
    scenario = ("--scenario", str(scn.DEFAULT_SCENARIO))
    bad = _agent("--id", "ghost", *scenario, "--insecure", "--listen", "tcp/127.0.0.1:0")
    assert bad.returncode == 2 and "unknown agent id 'ghost'" in bad.stderr and "Traceback" not in bad.stderr


def test_killed_follower_gets_the_failsafe_and_the_others_fly_on(spawn) -> None:
    run = spawn("peer", ("--noise", "none"), at_steps=kill_at_step("f1", 40))
    assert run.codes["f1"] == -signal.SIGKILL
    assert all(code == 0 for name, code in run.codes.items() if name != "f1"), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps"] == 200 and doc["steps_completed"] == 200
    assert doc["failsafe_steps"]["f1"] == 160  # killed before step 40, flown on its fail-safe from it
    assert doc["failsafe_steps"]["leader"] == doc["failsafe_steps"]["f2"] == 0
    assert doc["tracking_rmse_m"] < 1e-4  # the leader never waited on the dead follower
    assert "f1 left" in run.log("plant")
    # scores say what happened: the dead follower's pairs count only the steps it flew
    flown = 200 - doc["failsafe_steps"]["f1"]
    assert doc["pair_steps_scored"] == {"leader-f1": flown, "leader-f2": 200, "f1-f2": flown}
    assert doc["formation_rmse_m"]["f2"] < 1e-3  # not poisoned by its distance to a hovering wreck


def test_with_the_separation_on_a_killed_followers_wreck_is_given_way(spawn) -> None:
    """The same kill with ``--separation 0.3``: f2 keeps 0.3 m from the wreck (it glides on at
    its last velocity while the formation follows the sinusoid), at a small cost to its
    formation; the leader, with right of way, is not moved."""
    run = spawn("peer", ("--noise", "none", "--separation", "0.3"), at_steps=kill_at_step("f1", 40))
    assert all(code == 0 for name, code in run.codes.items() if name != "f1"), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps_completed"] == 200 and doc["tracking_rmse_m"] < 1e-4
    assert doc["formation_rmse_m"]["f2"] < 1e-2, doc["formation_rmse_m"]
    assert min(doc["pair_min_separation_m"].values()) >= 0.3, doc["pair_min_separation_m"]


def test_a_leader_that_crashes_hands_over_and_its_wreck_is_given_way(spawn) -> None:
    """``--crash-at 3``: the leader SIGKILLs itself at 3 s; f1 takes the lead, and with the
    separation on nobody comes within 0.3 m of the wreck the plant flies on in fail-safe."""
    crash = {"leader": ("--crash-at", "3")}
    run = spawn("peer", ("--noise", "none", "--separation", "0.3"), extra_args=crash)
    assert run.codes["leader"] == -signal.SIGKILL, run.codes
    assert all(code == 0 for name, code in run.codes.items() if name != "leader"), run.codes
    assert "fault injection: crashing at step 60" in run.log("leader")
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps_completed"] == 200 and [h["leader"] for h in doc["handovers"]] == ["f1"]
    assert 60 <= doc["handovers"][0]["step"] <= 70, doc["handovers"]
    assert doc["failsafe_steps"]["leader"] == 140  # from step 60 to the end
    assert doc["min_separation_m"] >= 0.3, doc["pair_min_separation_m"]


def test_in_space_a_leader_that_crashes_hands_over_and_its_wreck_is_given_way(spawn) -> None:
    """The helix's leader SIGKILLs itself at 3 s: f1 takes the lead of the tetrahedron in
    space as in the plane, and nobody comes within 0.3 m of the wreck the plant flies on."""
    crash = {"leader": ("--crash-at", "3")}
    flags = ("--noise", "none", "--duration", "6", "--leader-method", "daqp", "--follower-method", "gn")
    helix = scn.DEFAULT_SCENARIO.parent / "helix.toml"
    run = spawn("peer", flags, extra_args=crash, scenario_file=helix)
    assert run.codes["leader"] == -signal.SIGKILL, run.codes
    assert all(code == 0 for name, code in run.codes.items() if name != "leader"), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps_completed"] == 120 and [h["leader"] for h in doc["handovers"]] == ["f1"]
    assert 60 <= doc["handovers"][0]["step"] <= 70, doc["handovers"]
    assert doc["failsafe_steps"]["leader"] == 60  # from step 60 to the end
    assert doc["min_separation_m"] >= 0.3, doc["pair_min_separation_m"]


# The formation hovers in place for the restart test: f1, gone from step 40 to step 60, is
# held where it was, and the test is of its return, not of re-forming from a distance
# (bench.recovery measures that).  The plant holds the flight while f1 is relaunched, so
# how long a new process takes to start (imports, OCP build, Ipopt warm-up: the load of
# the machine) never moves the step it comes back at.
HOVERING = (
    "--noise",
    "none",
    "--duration",
    "10",
    "--set",
    "reference.y_speed_m_s=0",
    "--set",
    "reference.z_amplitude_m=0",
)


def test_restarted_follower_rejoins_and_the_formation_keeps_its_shape(spawn) -> None:
    run = spawn("peer", HOVERING, at_steps={40: send("f1"), 60: relaunch("f1", "f1-restarted")})
    assert run.codes["f1"] == -signal.SIGKILL
    assert all(c == 0 for n, c in run.codes.items() if n != "f1"), run.codes
    log = run.log("f1-restarted")
    joined = int(log.split("joined the mission at step ")[1].split()[0])
    assert joined == 60, log
    with np.load(run.run_dir / "trajectories.npz") as data:
        failsafe = data["failsafe_f1"]
        states = {a: data[f"states_{a}"] for a in ("leader", "f1", "f2")}
    gone = int(np.argmax(failsafe))
    assert gone == 40 and failsafe[gone:joined].all()  # held while it was gone
    assert not failsafe[joined + 3 :].any()  # and flies again within 3 steps of its return

    def worst_gap_error(steps: slice) -> float:
        """f1's largest distance error (m) to the leader and f2 over ``steps``."""
        pos = {a: states[a][steps][:, [0, 2]] for a in states}
        return max(
            float(np.max(np.abs(np.linalg.norm(pos["f1"] - pos[o], axis=1) - 0.5))) for o in ("leader", "f2")
        )

    # held in its slot while it was gone (under 1 mm; flown, 5e-5 m), and the formation
    # keeps its shape through the return: a fresh estimator and a cold OCP must not kick it
    assert worst_gap_error(slice(gone, joined)) < 1e-3
    assert worst_gap_error(slice(joined, None)) < 1e-3


class _Hang:
    """SIGSTOP f1 while the plant holds at step 40 (the flight then waits on an agent that is
    hung, not gone), time how soon the swarm sees it gone, SIGKILL it once the mission is over."""

    def __init__(self) -> None:
        self.left = threading.Event()
        self.held = contextlib.ExitStack()
        self.stopped = 0.0

    def stop(self, mission, port: int, run: str) -> None:
        tls = Credentials.of(names.OBSERVER, pki_dir())
        bus = BusConfig(mode="peer", connect=(endpoint("127.0.0.1", port),), run=run, tls=tls)
        session = self.held.enter_context(open_session(bus))
        presence = Presence(
            session, Keys(run), on_change=lambda n, up: self.left.set() if n == "f1" and not up else None
        )
        self.held.callback(presence.undeclare)
        assert presence.wait_for({"f1"}, 30), "the watcher never saw f1"  # a departure needs an arrival
        mission.procs["f1"].send_signal(signal.SIGSTOP)
        self.stopped = time.monotonic()

    def then(self, mission, _port: int, _run: str) -> None:
        with self.held:
            assert self.left.wait(30), "the hung agent was never declared gone"
            detect_s = time.monotonic() - self.stopped
        (mission.log_dir / "hang.json").write_text(json.dumps({"detect_s": detect_s}))
        mission.procs["plant"].wait(120)  # the mission goes on without it
        mission.procs["f1"].send_signal(signal.SIGKILL)


def test_hung_agent_gets_the_failsafe_and_the_lease_removes_it(spawn) -> None:
    hang = _Hang()
    run = spawn("peer", ("--noise", "none"), at_steps={40: hang.stop}, after=hang.then)
    assert all(c == 0 for n, c in run.codes.items() if n != "f1"), run.codes
    detect_s = json.loads((run.run_dir / "logs" / "hang.json").read_text())["detect_s"]
    assert detect_s < 3.0  # lease 1 s (transport/link/tx/lease), with slack for a loaded machine
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps_completed"] == 200
    assert doc["failsafe_steps"]["f1"] == 160  # hung before step 40: its fail-safe from then on
    assert doc["failsafe_steps"]["leader"] == doc["failsafe_steps"]["f2"] == 0
    assert "f1 left" in run.log("plant")


def test_injected_solver_failures_fly_the_shifted_plan_and_recover(spawn, unhurried: Path) -> None:
    clean = run_closed_loop(scn.load(unhurried, overrides={"noise.kind": "none"}))
    run = spawn(
        "peer",
        ("--noise", "none"),
        extra_args={"f1": ("--fail-solves", "50-52,120")},
        scenario_file=unhurried,
    )
    assert all(c == 0 for c in run.codes.values()), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["solver_fallbacks"] == {"leader": 0, "f1": 4, "f2": 0}
    assert doc["deadline_misses"]["f1"] == 0  # a fallback is a control, not a miss
    assert "injected solver failure: shifted previous plan (age 3)" in run.log("f1")
    assert max(doc["formation_rmse_m"].values()) < 1e-3  # three steps of the old plan cost little
    # the leader does not depend on f1: its trajectory is the clean one
    np.testing.assert_allclose(run.states("leader"), clean.states["leader"], rtol=0, atol=1e-9)
    assert not np.array_equal(run.states("f1"), clean.states["f1"])


def test_mission_completes_over_lossy_late_links(spawn) -> None:
    lossy = (
        "--noise",
        "none",
        "--drop",
        "0.2",
        "--delay-ms",
        "2",
        "--step-deadline",
        "0.15",
        "--duration",
        "4",
    )
    run = spawn("peer", lossy)
    assert all(c == 0 for c in run.codes.values()), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps_completed"] == 80
    # lost measurements and controls become failsafe steps: about p + p(1 - p) of them
    for agent, misses in doc["deadline_misses"].items():
        assert 5 < misses < 50, (agent, misses)
    assert doc["tracking_rmse_m"] < 0.05
    follower_log = run.log("f1")
    stale = int(follower_log.split("solver fallbacks, ")[1].split(" stale plans")[0])
    assert stale > 0  # lost plans were replaced by older ones, aged, and counted


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (("-m", "plant.run", "--scenario", "{bad}"), "vehicle.mass_kg"),
        (("-m", "recorder.logger", "--scenario", "{bad}"), "vehicle.mass_kg"),
        (("-m", "agents.run", "--id", "leader", "--scenario", "{bad}"), "vehicle.mass_kg"),
        (("-m", "mission.cli", "up", "--scenario", "{bad}"), "vehicle.mass_kg"),
        (("-m", "mission.cli", "up", "--drop", "2"), "links.drop_probability"),
        (("-m", "mission.cli", "sim", "--scenario", "/nonexistent.toml"), "no such file"),
        (("-m", "mission.cli", "report", "/nonexistent"), "does not exist"),
        (("-m", "plant.run", "--connect", "nonsense"), "must look like tls/HOST:PORT"),
        (("-m", "plant.run", "--connect", "tcp/127.0.0.1:7447"), "this process speaks tls"),
        (("-m", "agents.run", "--id", "f1", "--pki", "{empty}"), "no certificate for 'f1'"),
        (("-m", "recorder.logger", "--pki", "{empty}"), "no certificate for 'logger'"),
    ],
)
def test_bad_files_and_flags_are_one_line_and_exit_2(tmp_path, argv: tuple, needle: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(scn.DEFAULT_SCENARIO.read_text().replace("mass_kg = 0.028", "mass_kg = -0.028"))
    empty = tmp_path / "no-pki"
    cmd = [sys.executable, *(a.format(bad=bad, empty=empty) for a in argv)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert needle in out.stderr and "Traceback" not in out.stderr


def _kill_leader(mission, _port: int, _run: str) -> None:
    """SIGKILL the leader (while the plant holds at step 60), noting the wall time."""
    send("leader")(mission, _port, _run)
    (mission.log_dir / "kill.json").write_text(json.dumps({"wall": time.time()}))


def _relaunch_leader_once_f1_leads(mission, port: int, run: str) -> None:
    """Once f1 leads (its claim comes from liveliness, while the flight is held), start the
    old leader again with its very command; it joins as a follower."""
    wait_for_line(mission.log_dir / "f1.log", "leading the formation (term 1)")
    relaunch("leader", "leader-restarted", "ready as follower")(mission, port, run)


def test_leader_dies_the_next_takes_over_and_the_old_one_rejoins_as_follower(spawn) -> None:
    run = spawn(
        "peer",
        ("--noise", "none"),
        at_steps={60: _kill_leader, 100: _relaunch_leader_once_f1_leads},
    )
    assert run.codes["leader"] == -signal.SIGKILL
    assert all(c == 0 for n, c in run.codes.items() if n != "leader"), run.codes
    # f2 learns it from the leader's departure or from f1's claim, whichever comes first
    assert "leader leader left; f1 leads now" in run.log("f2") or "f1 leads the formation" in run.log("f2")
    assert "leading the formation" in run.log("f1")
    back = run.log("leader-restarted")
    assert "f1 leads the formation" in back and "ready as follower" in back
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["steps_completed"] == 200
    # f1 claims while the flight is held before step 60: the logger stamps the handover with
    # the newest step it has the truth of (59), or 60 if the claim reaches it after that truth
    assert [h["leader"] for h in doc["handovers"]] == ["f1"], doc["handovers"]
    assert 59 <= doc["handovers"][0]["step"] <= 60, doc["handovers"]
    assert "joined the mission at step 100" in back, back
    # the followers learn of the loss from liveliness within 0.5 s
    killed = json.loads((run.run_dir / "logs" / "kill.json").read_text())["wall"]
    line = next(x for x in run.log("f2").splitlines() if "leader left" in x or "f1 lead" in x)
    clock = datetime.datetime.strptime(line.split()[0], "%H:%M:%S.%f").time()
    seen = datetime.datetime.combine(datetime.date.today(), clock).timestamp()
    assert -0.05 < seen - killed < 0.5, seen - killed


def test_a_mission_that_cannot_start_stops_every_process_with_one_line(tmp_path: Path) -> None:
    """f2 never comes (its host cut before the start): the plant gives up after its start
    timeout and says so to everyone; each process exits 2 by itself, with one line."""
    quick = tmp_path / "quick-start.toml"
    text = scn.DEFAULT_SCENARIO.read_text()
    # long enough for every process that can come to be up on a busy machine (seen once
    # at 4 s: f1, still starting, was named with f2), short enough to keep the test quick
    quick.write_text(text.replace("start_timeout_s = 60.0", "start_timeout_s = 10.0"))
    port = free_port()
    specs = mission_commands(
        ("leader", "f1", "f2"),
        scenario_args=("--scenario", str(quick)),
        port=port,
        run="nostart",
        out=str(tmp_path),
        pki=str(pki_dir()),
    )
    with Mission([s for s in specs if s.name != "f2"], tmp_path / "logs", port) as mission:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and any(p.poll() is None for p in mission.procs.values()):
            time.sleep(0.1)
        codes = {n: p.poll() for n, p in mission.procs.items()}
    assert codes == {"plant": 2, "logger": 2, "leader": 2, "f1": 2}, codes
    logs = {n: (tmp_path / "logs" / f"{n}.log").read_text() for n in codes}
    assert logs["plant"].count("start timeout: f2 never joined") == 1
    for name in ("logger", "leader", "f1"):  # one line each, and no traceback
        assert logs[name].count("the plant aborted the mission (start timeout: f2 never joined)") == 1, name
        assert "Traceback" not in logs[name]
    assert not (tmp_path / "nostart" / "metrics.json").exists()


def test_a_compromised_follower_that_lies_about_its_plans_is_caught(spawn) -> None:
    """f2, with its own legitimate certificate and keys, flies its slot but broadcasts its
    plans 0.6 m low from t = 2 s (eased in over 2 s): nothing on the wire is malformed, so
    nothing is rejected, but f1 and the leader check its position against their relative
    sensors, mark it suspect (logged once), and f1 keeps clear of it, as in the
    single-process flight with the same lie."""
    from agents.faults import PlanLie

    run = spawn("peer", ("--separation", "0.3"), extra_args={"f2": ("--lie-plans=-0.6:2:2",)})
    assert all(c == 0 for c in run.codes.values()), run.codes
    doc = json.loads((run.run_dir / "metrics.json").read_text())
    assert doc["rejected_messages"] == {}
    assert set(doc["suspects"]["f1"]) == {"f2"} and set(doc["suspects"]["leader"]) == {"f2"}
    assert doc["suspects"]["f2"] == {}
    assert doc["pair_min_separation_m"]["f1-f2"] >= 0.25
    assert run.log("f1").count("f2 is suspect") == 1
    sc = scn.load(overrides={"safety.separation_m": 0.3})
    alone = run_closed_loop(sc, broadcast=PlanLie(-0.6, 2.0, 2.0, sc.time.dt_s, "f2").told)
    # how well f1 holds its slot beside a liar is a band over seeds (tests/unit/
    # test_separation.py); here, one seed, it is the single process's own figure
    ref = closed_loop_metrics(sc, alone, run="ref")
    assert doc["formation_rmse_m"]["f1"] == pytest.approx(ref["formation_rmse_m"]["f1"], rel=1e-6)
    # the same detection as in one process (the trajectories themselves were seen to part
    # by 2e-9 m after step 125 in one of four runs on a loaded machine: not asserted here)
    assert doc["suspects"]["f1"]["f2"] == alone.suspects["f1"]["f2"]
    assert doc["suspects"]["leader"]["f2"] == alone.suspects["leader"]["f2"]
