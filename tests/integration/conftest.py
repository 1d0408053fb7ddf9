"""Spawning real missions: every process a real OS process on real Zenoh sessions on 127.0.0.1."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common import names
from common import scenario as scn
from mission.launcher import Mission, free_port, mission_commands, with_args
from plant.step_gate import held_path, release
from runtime.bus import BusConfig, Keys, endpoint, open_session
from runtime.history import format_steps
from runtime.pki import Credentials, pki_dir

StepAction = Callable[[Mission, int, str], None]
"""What a test does at a step of the flight: (the mission, its port, its run name)."""

HOLD_WAIT_S = 120.0
"""The longest a test waits for the plant to reach a held step (s): a bound, not a timing."""


@dataclass
class MissionRun:
    """The outcome of one spawned mission."""

    codes: dict[str, int | None]
    run_dir: Path
    pids: list[int]
    port: int

    def states(self, agent: str) -> np.ndarray:
        with np.load(self.run_dir / "trajectories.npz") as data:
            return data[f"states_{agent}"]

    def log(self, name: str) -> str:
        return (self.run_dir / "logs" / f"{name}.log").read_text(errors="replace")


OBSERVER = names.OBSERVER


@contextlib.contextmanager
def session_pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two plain Zenoh sessions on 127.0.0.1, the second connected to the first."""
    port = free_port()
    hub = BusConfig(listen=(endpoint("127.0.0.1", port, False),))
    peer = BusConfig(connect=(endpoint("127.0.0.1", port, False),))
    with open_session(hub) as a, open_session(peer) as b:
        yield a, b


@contextlib.contextmanager
def observer(port: int, run: str, insecure: bool = False):
    """A session for a ``during`` hook (with the observer's certificate, or plain TCP for an
    ``insecure`` mission); call the yielded ``ready()`` once subscribed, and the plant
    (started with ``--wait-for observer``) begins its first step."""
    tls = None if insecure else Credentials.of(OBSERVER, pki_dir())
    bus = BusConfig(mode="peer", connect=(endpoint("127.0.0.1", port, not insecure),), run=run, tls=tls)
    with open_session(bus) as session:
        tokens = []

        def ready() -> None:
            tokens.append(session.liveliness().declare_token(Keys(run).alive(OBSERVER)))

        yield session, ready
        for t in tokens:
            t.undeclare()


def send(process: str, sig: int = signal.SIGKILL) -> StepAction:
    """An ``at_steps`` action for ``spawn``: send ``sig`` to ``process`` (SIGKILL: and wait
    for its end, so the step flies without it)."""

    def action(mission: Mission, _port: int, _run: str) -> None:
        mission.procs[process].send_signal(sig)
        if sig == signal.SIGKILL:
            mission.procs[process].wait(10)

    return action


def kill_at_step(process: str, step: int) -> dict[int, StepAction]:
    """``spawn``'s ``at_steps``: SIGKILL ``process`` while the plant holds at ``step``."""
    return {step: send(process)}


def relaunch(process: str, as_name: str, ready_line: str = "ready as ") -> StepAction:
    """An ``at_steps`` action: start ``process`` again with its very command (log
    ``<as_name>.log``) and return once it logs ``ready_line`` (it has joined the mesh and
    waits for the plant's next measurement)."""

    def action(mission: Mission, _port: int, _run: str) -> None:
        spec = next(s for s in mission.specs if s.name == process)
        path = mission.log_dir / f"{as_name}.log"
        log = open(path, "wb")  # noqa: SIM115 - closed by Mission.stop
        mission._files.append(log)
        proc = subprocess.Popen(spec.argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        mission.procs[as_name] = proc
        wait_for_line(path, ready_line, proc)

    return action


def wait_for_line(path: Path, line: str, proc: subprocess.Popen | None = None) -> None:
    """Return once ``path`` holds ``line``; fails if ``proc`` ends first or after :data:`HOLD_WAIT_S`."""
    deadline = time.monotonic() + HOLD_WAIT_S
    while line not in (path.read_text(errors="replace") if path.exists() else ""):
        assert proc is None or proc.poll() is None, f"{path.name}: exited {proc.poll()} before {line!r}"
        assert time.monotonic() < deadline, f"{path.name}: no {line!r} in {HOLD_WAIT_S:.0f} s"
        time.sleep(0.01)


def _act_at_steps(mission: Mission, port: int, run: str, holds: Path, actions: dict[int, StepAction]) -> None:
    """Each action while the plant holds at its step (plant/step_gate.py), then release it."""
    for step in sorted(actions):
        deadline = time.monotonic() + HOLD_WAIT_S
        while not held_path(holds, step).exists():
            plant = mission.procs[names.PLANT]
            assert plant.poll() is None, f"the plant exited ({plant.poll()}) before step {step}"
            assert time.monotonic() < deadline, f"the mission never reached step {step}"
            time.sleep(0.005)
        actions[step](mission, port, run)
        release(holds, step)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator:
    """Start a mission's processes; the finaliser stops every child even if the test fails."""
    started: list[Mission] = []

    def _spawn(
        topology: str,
        overrides: tuple[str, ...] = (),
        timeout_s: float = 120.0,
        during=None,
        extra_args: dict[str, tuple[str, ...]] | None = None,
        scenario_file: Path | None = None,
        insecure: bool = False,
        without: tuple[str, ...] = (),
        first: tuple[str, Callable[[int, str], None]] | None = None,
        at_steps: dict[int, StepAction] | None = None,
        after: StepAction | None = None,
    ) -> MissionRun:
        """``without``: processes not started (something else takes their place); ``first``:
        (a process, a gate): that process starts right after the plant and the logger, and
        the rest once ``gate(port, run)`` returns; ``at_steps``: step -> what the test does
        while the plant holds the flight at that step (after ``during``): a fault in flight
        time, whatever the machine's speed; ``after``: what the test does once the last of
        them is done, while the mission flies on."""
        port = free_port()
        run = f"it-{topology}-{port}"
        specs = mission_commands(
            scn.load(scenario_file or scn.DEFAULT_SCENARIO).agents.ids,
            scenario_args=("--scenario", str(scenario_file or scn.DEFAULT_SCENARIO), *overrides),
            topology=topology,
            port=port,
            run=run,
            out=str(tmp_path),
            pki=None if insecure else str(pki_dir()),
        )
        extra = dict(extra_args or {})
        if during is not None:  # the plant starts only once the hook is listening
            extra["plant"] = (*extra.get("plant", ()), "--wait-for", OBSERVER)
        holds = tmp_path / run / "holds"
        if at_steps:
            holds.mkdir(parents=True)
            extra["plant"] = (
                *extra.get("plant", ()),
                "--hold-at",
                format_steps(at_steps),
                "--hold-dir",
                str(holds),
            )
        specs = [s for s in specs if s.name not in without]
        specs = with_args(specs, extra)
        gates = {}
        if first is not None:
            name, gate = first
            early = [s for s in specs if s.name in (names.PLANT, names.LOGGER, name)]
            specs = early + [s for s in specs if s not in early]
            gates[name] = lambda: gate(port, run)
        mission = Mission(specs, tmp_path / run / "logs", port, gates=gates)
        started.append(mission)
        mission.__enter__()
        if during is not None:
            during(mission, port, run)
        if at_steps:
            _act_at_steps(mission, port, run, holds, at_steps)
        if after is not None:
            after(mission, port, run)
        mission.wait(timeout_s)
        codes = mission.stop()
        return MissionRun(codes, tmp_path / run, [p.pid for p in mission.procs.values()], port)

    yield _spawn
    for m in started:
        m.stop(grace_s=2.0)
        for p in m.procs.values():
            assert not _alive(p.pid) or p.poll() is not None


@pytest.fixture(scope="session")
def unhurried(tmp_path_factory) -> Path:
    """The paper scenario with a generous solve cap and step deadline: on a loaded machine a
    capped solve or a missed deadline is a legitimate, timing-dependent fallback, which an
    equality test of two implementations must not depend on."""
    text = scn.DEFAULT_SCENARIO.read_text()
    text = text.replace("max_wall_time_s = 0.5", "max_wall_time_s = 30.0")
    text = text.replace("step_deadline_s = 2.0", "step_deadline_s = 30.0")
    path = tmp_path_factory.mktemp("scenario") / "unhurried.toml"
    path.write_text(text)
    return path
