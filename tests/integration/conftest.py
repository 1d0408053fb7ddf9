"""Spawning real missions: every process a real OS process on real Zenoh sessions on 127.0.0.1."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import msgpack
import numpy as np
import pytest

from common import names
from common import scenario as scn
from common.bus import BusConfig, Keys, endpoint, open_session
from common.pki import Credentials, pki_dir
from mission.launcher import Mission, free_port, mission_commands, with_args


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


def kill_at_step(process: str, step: int):
    """A ``during`` hook for ``spawn``: SIGKILL ``process`` once the leader's truth reaches ``step``."""
    return signal_at_step(process, step, signal.SIGKILL)


def signal_at_step(process: str, step: int, sig: int):
    """A ``during`` hook for ``spawn``: send ``sig`` to ``process`` at the leader's step ``step``."""

    def during(mission: Mission, port: int, run: str) -> None:
        seen = threading.Event()
        with observer(port, run) as (session, ready):
            sub = session.declare_subscriber(
                f"formation/{run}/truth/leader",
                lambda s: seen.set() if msgpack.unpackb(s.payload.to_bytes())["step"] >= step else None,
            )
            ready()
            assert seen.wait(60), f"the mission never reached step {step}"
            sub.undeclare()
        mission.procs[process].send_signal(sig)

    return during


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
    ) -> MissionRun:
        """``without``: processes not started (something else takes their place); ``first``:
        (a process, a gate): that process starts right after the plant and the logger, and
        the rest once ``gate(port, run)`` returns."""
        port = free_port()
        run = f"it-{topology}-{port}"
        specs = mission_commands(
            scn.load().agents.ids,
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
