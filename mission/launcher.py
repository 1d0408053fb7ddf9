"""``formation up``: every process of a mission on this machine, started from one place.

:func:`mission_commands` is the process graph (the same commands docker-compose runs and
the integration tests spawn); :class:`Mission` starts them in their own process groups,
waits for the end and stops every child on the way out, whatever happens.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from common import names
from common.errors import SetupError
from recorder.flight_log import holds_flight
from runtime.bus import endpoint, wait_listening

TOPOLOGIES = ("peer", "router")


@dataclass(frozen=True)
class ProcessSpec:
    """One OS process of a mission."""

    name: str
    argv: tuple[str, ...]
    background: bool = False
    """Not waited for (the router, an attacker): stopped when the rest have ended."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def mission_commands(
    agents: tuple[str, ...],
    *,
    scenario_args: tuple[str, ...] = (),
    topology: str = "peer",
    port: int = 7447,
    host: str = "127.0.0.1",
    run: str = "mission",
    out: str = "runs",
    realtime: bool = False,
    python: str = sys.executable,
    pki: str | None = None,
    pki_per_process: bool = True,
    live_port: int | None = None,
    live_wait_s: float = 0.0,
    zenoh_args: tuple[str, ...] = (),
) -> list[ProcessSpec]:
    """The commands of every process, in start order.

    ``scenario_args`` (``--scenario FILE`` and overrides) go to the plant only: the logger
    and the agents fetch the effective scenario from the plant's queryable.  ``host`` is
    the hub's address (``zenoh`` in docker-compose).  ``pki`` is the deployment's
    certificates (mutual TLS): each process is given its own directory in it,
    ``pki/<name>`` (runtime/pki.py), or, with ``pki_per_process`` false, ``pki`` itself (a
    container that mounts its own directory there); None runs them ``--insecure``.
    ``live_port``: the logger serves the flight to Foxglove on that port (``--live``),
    having waited up to ``live_wait_s`` (s) for a viewer.  ``zenoh_args``
    (``--zenoh-config FILE``, ``--zenoh-cfg KEY:VALUE``) go to every process.
    """
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology: must be one of {TOPOLOGIES}, got {topology!r}")
    hub = endpoint(host, port, secure=pki is not None)
    if topology == "peer":
        hub_bus = ("--listen", hub)
        bus = ("--connect", hub)
    else:
        hub_bus = ("--mode", "client", "--connect", hub)
        bus = hub_bus

    def security(name: str) -> tuple[str, ...]:
        if pki is None:
            return ("--insecure",)
        return ("--pki", f"{pki}/{name}" if pki_per_process else pki)

    common = ("--run", run, *zenoh_args)
    specs = []
    if topology == "router":
        router = (
            python,
            "-m",
            "mission.cli",
            "router",
            "--listen",
            hub,
            *security(names.ROUTER),
            *zenoh_args,
        )
        specs.append(ProcessSpec(names.ROUTER, router, background=True))
    plant = (python, "-m", "plant.run", *scenario_args, *hub_bus, *security(names.PLANT), *common)
    specs.append(ProcessSpec(names.PLANT, plant + (("--realtime",) if realtime else ())))
    live = ("--live", "--live-port", str(live_port)) if live_port is not None else ()
    live += ("--live-wait-s", str(live_wait_s)) if live and live_wait_s > 0 else ()
    logger = (python, "-m", "recorder.logger", *bus, *security(names.LOGGER), *common, "--out", out, *live)
    specs.append(ProcessSpec(names.LOGGER, logger))
    specs += [
        ProcessSpec(a, (python, "-m", "agents.run", "--id", a, *bus, *security(a), *common)) for a in agents
    ]
    return specs


def with_args(specs: list[ProcessSpec], extra: Mapping[str, tuple[str, ...]]) -> list[ProcessSpec]:
    """``specs`` with ``extra[name]`` appended to the command of the process ``name``."""
    unknown = set(extra) - {s.name for s in specs}
    if unknown:
        raise ValueError(f"extra arguments for processes the mission has not: {sorted(unknown)}")
    return [dataclasses.replace(s, argv=(*s.argv, *extra.get(s.name, ()))) for s in specs]


@dataclass
class Mission:
    """Running children of one mission; a context manager that always stops them."""

    specs: list[ProcessSpec]
    log_dir: Path
    port: int
    hub_host: str = "127.0.0.1"
    """Where the hub (router or plant) listens: waited for before the rest start."""
    gates: dict[str, Callable[[], None]] = field(default_factory=dict)
    """Name -> a call that blocks, after that process is started, until the rest may start."""
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    _files: list = field(default_factory=list)

    def __enter__(self) -> Mission:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        for spec in self.specs:
            f = open(self.log_dir / f"{spec.name}.log", "wb")
            self._files.append(f)
            # own session = own process group: a signal to the group reaches every descendant
            self.procs[spec.name] = subprocess.Popen(
                spec.argv, stdout=f, stderr=subprocess.STDOUT, start_new_session=True, env=env
            )
            # the hub (router or plant) must listen before the rest connect
            # (a TCP accept: TLS listens on TCP too)
            tcp = endpoint(self.hub_host, self.port, secure=False)
            alive = functools.partial(_running, self.procs[spec.name])
            if spec is self.specs[0] and not wait_listening(tcp, 30, alive):
                self.stop(grace_s=1.0)
                raise SetupError(self._hub_down(spec.name))
            if spec.name in self.gates:
                self.gates[spec.name]()
        return self

    def _hub_down(self, name: str) -> str:
        """One line on why the hub never listened: its exit and its log's last line."""
        log = self.log_dir / f"{name}.log"
        lines = log.read_text(errors="replace").strip().splitlines() if log.exists() else []
        last = lines[-1] if lines else "(its log is empty)"
        code = self.procs[name].returncode
        how = f"exited {code}" if code is not None and code >= 0 else "never listened"
        return f"{name} {how} before listening on port {self.port}: {last} ({log})"

    def wait(self, timeout_s: float, on_tick=None) -> dict[str, int | None]:
        """Wait until every process but the background ones (the router) has exited;
        returns the exit codes.

        An agent that dies does not end the mission (the plant flies it on the failsafe and
        the others go on); the plant or the logger failing does, and so does the timeout.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            codes = {n: p.poll() for n, p in self.procs.items()}
            if any(codes.get(n) not in (None, 0) for n in ("plant", "logger")):
                break
            background = {s.name for s in self.specs if s.background}
            if all(c is not None for n, c in codes.items() if n not in background):
                break
            if on_tick:
                on_tick()
            time.sleep(0.05)
        return {n: p.poll() for n, p in self.procs.items()}

    def stop(self, grace_s: float = 5.0) -> dict[str, int | None]:
        """SIGINT every live child's group, then SIGKILL what is left after ``grace_s``."""
        for p in self.procs.values():
            if p.poll() is None:
                _signal_group(p, signal.SIGINT)
        deadline = time.monotonic() + grace_s
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(p, signal.SIGKILL)
                p.wait()
        for p in self.procs.values():
            _signal_group(p, signal.SIGKILL)  # any grandchild left in the group
        for f in self._files:
            f.close()
        return {n: p.returncode for n, p in self.procs.items()}

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _running(p: subprocess.Popen) -> bool:
    return p.poll() is None


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(p.pid, sig)


def run_mission(
    agents: tuple[str, ...],
    scenario_args: tuple[str, ...],
    out: Path,
    run: str,
    *,
    topology: str = "peer",
    realtime: bool = False,
    timeout_s: float = 600.0,
    pki: str | None = None,
    alongside: Callable[[int], list[ProcessSpec]] | None = None,
    live: bool = False,
    extra_args: Mapping[str, tuple[str, ...]] | None = None,
) -> tuple[dict[str, int | None], dict, float]:
    """Fly one mission to its end: (exit codes, metrics document, wall time incl. start-up s);
    over mutual TLS with the certificates in ``pki``, plain TCP without.  ``alongside(port)``:
    more processes started after the mission's own (an attacker, bench/flood.py; background
    ones are stopped with the mission).  ``live``: the logger serves the live view and a
    Foxglove client (recorder/viewer.py) watches it from before the start.  ``extra_args``:
    process name -> flags appended to its command (``{"leader": ("--crash-at", "3")}``)."""
    if holds_flight(out / run):
        raise FileExistsError(f"{out / run} holds a flight already")
    port = free_port()
    live_port = free_port() if live else None
    specs = mission_commands(
        agents,
        scenario_args=scenario_args,
        topology=topology,
        port=port,
        run=run,
        out=str(out),
        realtime=realtime,
        pki=pki,
        live_port=live_port,
        live_wait_s=60.0 if live else 0.0,
    )
    specs = with_args(specs, extra_args or {})
    if live_port is not None:
        viewer = (sys.executable, "-m", "recorder.viewer", "--port", str(live_port))
        specs.append(ProcessSpec("viewer", viewer, background=True))
    if alongside is not None:
        specs += alongside(port)
    t0 = time.monotonic()
    with Mission(specs, out / run / "logs", port) as m:
        m.wait(timeout_s)
    codes = m.stop()
    total = time.monotonic() - t0
    metrics = out / run / "metrics.json"
    doc = json.loads(metrics.read_text()) if metrics.exists() else {}
    return codes, doc, total


LAB_SUBNET = "10.77.0"
"""The network lab's addresses (lab/netlab.py), also those of docs/compose-hosts.yml."""
LAB_PORT = 7447


def hosts_of(agents: tuple[str, ...]) -> dict[str, str]:
    """Host name -> address: the plant's host first (plant and logger), then one per agent."""
    return {name: f"{LAB_SUBNET}.{i + 1}" for i, name in enumerate(("plant", *agents))}


def host_commands(
    agents: tuple[str, ...],
    hosts: dict[str, str],
    out: str,
    pki: str,
    extra: tuple[str, ...],
    lease_ms: int | None = None,
    python: str = sys.executable,
    pki_per_process: bool = True,
) -> list[tuple[str, ProcessSpec]]:
    """The mission's commands with the host each runs on, each peer listening on its
    host's address (and with ``--lease-ms`` when given: every process's transport lease).
    The same commands on real hosts are docs/compose-hosts.yml (mission.compose)."""
    specs = mission_commands(
        agents,
        scenario_args=extra,
        host=hosts["plant"],
        port=LAB_PORT,
        run="lab",
        out=out,
        python=python,
        pki=pki,
        pki_per_process=pki_per_process,
    )
    placed = []
    for spec in specs:
        host = spec.name if spec.name in hosts else "plant"
        argv = spec.argv
        if spec.name != "plant":  # a peer's own listener, on its host's address
            argv = (*argv, "--listen", f"tls/{hosts[host]}:0")
        if lease_ms is not None:
            argv = (*argv, "--lease-ms", str(lease_ms))
        placed.append((host, ProcessSpec(spec.name, argv, spec.background)))
    return placed
