"""The network lab: a mission spread over hosts of its own, on one machine, no privileges.

    python -m lab.netlab [--out DIR] [--cut HOST:AT_S:FOR_S ...] [--forever HOST:AT_S] [-- plant flags]

It re-runs itself inside ``unshare --user --map-root-user --net --mount --pid --fork
--kill-child``: a private user, network, mount and PID namespace, whose network namespace
(the "switch") has only a bridge and no route out.  There it makes one network namespace
per host (``plant``, holding the plant and the logger, and one per agent), each with one
veth onto the bridge and an address 10.77.0.N/24, and starts each process of the mission
on its host with the ordinary commands (``python -m agents.run --id leader ...``) over
mutual TLS.  ``--cut f2:3:2`` takes f2's link down at the flight's step 3 / dt for 2 s (a
partition that heals: lab/schedule.py says exactly what the length means in lockstep);
``--forever leader:3`` cuts the leader's link for good (``--forever f2:0``: at the launch,
before anything has joined); ``--link '*:10:0.05'`` gives every agent's link 10 ms of delay
and 5 % loss each way from the start.  Every change is made in flight time: the plant
holds at the step it is due (plant/step_gate.py) until the change is in force, so it takes
effect at that step whatever the machine's speed; netlab.json records the step.  Each host's link
runs through a userspace emulator (lab/link.py: this kernel has no netem).  When the
mission ends (or on any error) every process is stopped and the namespaces go with the
lab's PID namespace: nothing is left behind.

Safety (the lab's addresses must never be used from the machine's own network namespace,
where they would follow its default route): the inner lab refuses to start unless it runs
in a network namespace other than the one it was launched from, whose only interfaces are
its own, with no route but the bridge's.  Where user namespaces are not allowed it stops
with one line and exit 2 (:func:`available` says why; tests skip with that line).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from common import scenario as scn
from common.errors import SetupError
from common.scenario_cli import add_scenario_arguments, scenario_from_args
from lab.link import LinkState, applied_version
from lab.schedule import Change, Conductor, hold_steps, schedule
from mission.launcher import LAB_PORT, LAB_SUBNET, Mission, ProcessSpec, host_commands, hosts_of
from plant.step_gate import held_path, release
from runtime.history import format_steps
from runtime.pki import make_pki

SUBNET = LAB_SUBNET
BRIDGE = "lab0"
UNSHARE = ("unshare", "--user", "--map-root-user", "--net", "--mount", "--pid", "--fork", "--kill-child")
PORT = LAB_PORT


@dataclass(frozen=True)
class LinkSpec:
    """A host's link from before the start: one-way ``delay_ms`` (ms) each way, ``loss``
    probability per frame each way; host ``*``: every agent's."""

    host: str
    delay_ms: float
    loss: float

    @staticmethod
    def parse(text: str) -> LinkSpec:
        parts = text.split(":")
        try:
            if len(parts) == 3 and float(parts[1]) >= 0 and 0 <= float(parts[2]) <= 1:
                return LinkSpec(parts[0], float(parts[1]), float(parts[2]))
        except ValueError:
            pass
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:DELAY_MS:LOSS (loss in [0, 1])")


@dataclass(frozen=True)
class Cut:
    """Host ``host``'s link goes down at flight time ``at_s`` (s), for ``for_s`` (s; None:
    for good); ``at_s`` 0: at the launch, before anything has joined (a host cut before
    the start).  In flight time, the step each change takes effect at, never a wall-clock
    delay (lab/schedule.py)."""

    host: str
    at_s: float
    for_s: float | None

    @staticmethod
    def parse(text: str, forever: bool = False) -> Cut:
        parts = text.split(":")
        try:
            if forever and len(parts) == 2 and float(parts[1]) >= 0:
                return Cut(parts[0], float(parts[1]), None)
            if not forever and len(parts) == 3 and float(parts[1]) >= 0 and float(parts[2]) > 0:
                return Cut(parts[0], float(parts[1]), float(parts[2]))
        except ValueError:
            pass
        form = "HOST:AT_S" if forever else "HOST:AT_S:FOR_S"
        raise argparse.ArgumentTypeError(f"{text!r}: expected {form} (AT_S >= 0, FOR_S > 0)")


def available() -> str | None:
    """None if the lab can be made here, else the one-line reason it cannot."""
    try:
        out = subprocess.run(
            [*UNSHARE, "ip", "link", "add", "x0", "type", "bridge"], capture_output=True, timeout=10
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"network lab: cannot run unshare/ip ({exc})"
    if out.returncode != 0:
        return f"network lab: namespaces are not allowed here ({out.stderr.decode().strip()[:120]})"
    return None


def _ip(*args: str, netns: str | None = None) -> None:
    cmd = ["ip", *(("-n", netns) if netns else ()), *args]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise SetupError(f"network lab: `{' '.join(cmd)}` failed: {out.stderr.strip()}")


def check_isolated(outer_netns: str) -> None:
    """Refuse unless this process is in a network namespace of its own (not the one it was
    launched from) with nothing but loopback and the lab's bridge, and no route out."""
    here = os.readlink("/proc/self/ns/net")
    if here == outer_netns:
        raise SetupError("network lab: refusing to start outside its own network namespace")
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    names = {line.split(":")[1].strip().split("@")[0] for line in links.splitlines() if ":" in line}
    if names - {"lo", BRIDGE} - {n for n in names if n[:2] in ("v-", "x-", "y-")}:
        raise SetupError(f"network lab: unexpected interfaces in the lab's namespace: {sorted(names)}")
    routes = subprocess.run(["ip", "route"], capture_output=True, text=True).stdout.strip()
    if any(not line.startswith(f"{SUBNET}.0/24") for line in routes.splitlines()):
        raise SetupError(f"network lab: the lab's namespace has a route out: {routes!r}")


def build(hosts: dict[str, str], links: Path, initial: dict[str, LinkState]) -> list[subprocess.Popen]:
    """The bridge and one namespace per host, joined to it through a link emulator
    (lab/link.py) each: host eth0 = x-H ~ forwarder ~ y-H = v-H on the bridge.  Returns
    the forwarders (inside the lab)."""
    subprocess.run(["mount", "-t", "tmpfs", "lab-run", "/run"], check=True)  # a private /run/netns
    _ip("link", "add", BRIDGE, "type", "bridge")
    _ip("addr", "add", f"{SUBNET}.254/24", "dev", BRIDGE)  # the lab's own view of its hosts
    _ip("link", "set", BRIDGE, "up")
    links.mkdir(parents=True, exist_ok=True)
    forwarders = []
    for name, addr in hosts.items():
        _ip("netns", "add", name)
        _ip("link", "add", f"x-{name}", "type", "veth", "peer", "name", "eth0", "netns", name)
        _ip("link", "add", f"y-{name}", "type", "veth", "peer", "name", f"v-{name}")
        _ip("link", "set", f"v-{name}", "master", BRIDGE, "up")
        for dev in (f"x-{name}", f"y-{name}"):
            _ip("link", "set", dev, "gso_max_segs", "1", "up")  # loss hits single packets
        _ip("link", "set", "eth0", "gso_max_segs", "1", netns=name)
        _ip("addr", "add", f"{addr}/24", "dev", "eth0", netns=name)
        _ip("link", "set", "eth0", "up", netns=name)
        _ip("link", "set", "lo", "up", netns=name)
        initial.get(name, LinkState()).write(links / f"{name}.json")
        cmd = [
            sys.executable,
            "-m",
            "lab.link",
            f"x-{name}",
            f"y-{name}",
            str(links / f"{name}.json"),
            str(len(forwarders)),
        ]
        forwarders.append(subprocess.Popen(cmd))
    for name in hosts:  # each link as asked before anything starts on it
        set_link(links, name, initial.get(name, LinkState()).up)
    return forwarders


def set_link(links: Path, host: str, up: bool, timeout_s: float = 10.0) -> None:
    """Cut a host's link or heal it (both directions), keeping its delay and loss; returns
    once its emulator acts under the change (lab/link.py acknowledges each version)."""
    path = links / f"{host}.json"
    state = LinkState.read(path)
    changed = LinkState(state.delay_ms, state.loss, up, state.version + 1)
    changed.write(path)
    deadline = time.monotonic() + timeout_s
    while applied_version(path) != changed.version:
        if time.monotonic() > deadline:
            raise SetupError(
                f"network lab: {host}'s link emulator did not take the change in {timeout_s:.0f} s"
            )
        time.sleep(0.001)


def lab_specs(
    agents: tuple[str, ...],
    hosts: dict[str, str],
    out: Path,
    pki: Path,
    extra: tuple[str, ...],
    lease_ms: int | None = None,
) -> list[ProcessSpec]:
    """:func:`host_commands`, each started in its host's network namespace."""
    return [
        ProcessSpec(spec.name, ("nsenter", f"--net=/run/netns/{host}", *spec.argv), spec.background)
        for host, spec in host_commands(agents, hosts, str(out), str(pki), extra, lease_ms)
    ]


def flight_scenario(scenario: str | None, plant_args: list[str]) -> scn.Scenario:
    """The scenario the plant will fly: the file and the scenario flags among ``plant_args``."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    add_scenario_arguments(parser)
    known, _rest = parser.parse_known_args([*(("--scenario", scenario) if scenario else ()), *plant_args])
    return scenario_from_args(known)


def run_inside(args: argparse.Namespace) -> int:
    """The lab itself (in its namespaces): build, fly, cut and heal on schedule, tear down."""
    check_isolated(args.outer_netns)
    flight = flight_scenario(args.scenario, args.plant_args)
    agents = flight.agents.ids
    hosts = hosts_of(agents)
    out = Path(args.out)
    links = out / "lab" / "links"
    holds_dir = out / "lab" / "holds"
    shutil.rmtree(holds_dir, ignore_errors=True)  # a release left by an earlier run is none of this one's
    holds_dir.mkdir(parents=True)
    initial = {}
    for spec in args.links:
        for host in agents if spec.host == "*" else (spec.host,):
            initial[host] = LinkState(spec.delay_ms, spec.loss)
    try:
        changes = schedule([(c.host, c.at_s, c.for_s) for c in args.cuts], flight.time.dt_s)
    except ValueError as exc:
        raise SetupError(f"network lab: {exc}") from None
    paced = flight.time.steps if args.step_delay_ms > 0 else None
    conductor = Conductor(changes, hold_steps(changes, paced), args.step_delay_ms / 1e3)
    for i in conductor.at_launch():  # down before anything starts: nothing ever joins through it
        host = changes[i].host
        initial[host] = dataclasses.replace(initial.get(host, LinkState()), up=False)
    forwarders = build(hosts, links, initial)
    check_isolated(args.outer_netns)
    pki = out / "pki"
    make_pki(pki, agents, hosts=tuple(hosts.values()))
    extra = (*(("--scenario", args.scenario) if args.scenario else ()), *args.plant_args)
    if conductor.holds:
        longest = max((c.after_cut_s for c in changes), default=0.0)
        extra += ("--hold-at", format_steps(conductor.holds), "--hold-dir", str(holds_dir))
        extra += ("--hold-timeout-s", str(longest + 60.0))
    specs = lab_specs(agents, hosts, out, pki, extra, args.lease_ms)
    log: list[dict] = []
    made_order: list[int] = []  # the change each record of ``log`` is of
    mission = Mission(specs, out / "lab" / "logs", PORT, hub_host=hosts["plant"])
    exited: dict[str, float] = {}
    with mission:
        t0 = time.monotonic()
        for i in conductor.at_launch():
            conductor.made(i, t0)
            log.append(_record(changes[i], t0, t0, flight.time.dt_s, None))
            made_order.append(i)
        held: tuple[int, float] | None = None  # (step, monotonic s it was seen held)

        def note_exits() -> None:
            for name, proc in mission.procs.items():
                if name not in exited and proc.poll() is not None:
                    exited[name] = round(time.monotonic() - t0, 3)

        while any(mission.procs[n].poll() is None for n in ("plant", "logger")):
            note_exits()
            now = time.monotonic()
            step = conductor.next_hold()
            if held is None and step is not None and held_path(holds_dir, step).exists():
                held = (step, now)
            plant_log = out / "lab" / "logs" / "plant.log"
            for host in list(conductor.awaited):
                if plant_presence(plant_log, host) == "joined":
                    conductor.back(host, now)
            for i in conductor.due(now, *(held or (None, None))):
                set_link(links, changes[i].host, changes[i].up)
                made = time.monotonic()
                conductor.made(i, made, host_gone=plant_presence(plant_log, changes[i].host) == "left")
                cut_at = None if changes[i].cut_index is None else conductor.done[changes[i].cut_index]
                log.append(_record(changes[i], made, t0, flight.time.dt_s, cut_at))
                made_order.append(i)
                print(f"netlab: {_said(log[-1])}", file=sys.stderr)
            if held is not None and conductor.may_release(held[0], time.monotonic(), held[1]):
                release(holds_dir, held[0])
                conductor.released(held[0])
                held = None
            if now - t0 > args.timeout:
                print("netlab: the mission did not end in time", file=sys.stderr)
                break
            # quick while the plant may be held (each poll is a step's latency), idle otherwise
            time.sleep(0.001 if step is not None else 0.02)
        # the agents' own ends: each exits by itself, or is stopped after --linger
        linger_until = time.monotonic() + args.linger
        while time.monotonic() < linger_until and any(p.poll() is None for p in mission.procs.values()):
            note_exits()
            time.sleep(0.05)
        note_exits()
        codes = mission.stop()
    for f in forwarders:
        f.kill()
        f.wait()
    missed = [c for i, c in enumerate(changes) if i not in conductor.done]
    for record, i in zip(log, made_order, strict=True):
        if changes[i].up:
            back_s = conductor.rejoin_s.get(i)
            record["back_after_s"] = None if back_s is None else round(back_s, 3)
    (out / "lab" / "netlab.json").write_text(
        json.dumps(
            {
                "hosts": hosts,
                "dt_s": flight.time.dt_s,
                "step_delay_ms": args.step_delay_ms,
                "links": log,
                "not_made": [dataclasses.asdict(c) for c in missed],
                "codes": codes,
                "exited_s": exited,
            },
            indent=1,
        )
    )
    print(json.dumps(codes))
    return 0 if codes.get("plant") == 0 and codes.get("logger") == 0 else 1


def _record(change: Change, made_s: float, t0: float, dt_s: float, cut_at_s: float | None) -> dict:
    """A change as netlab.json keeps it: the step it took effect at (None: at the launch,
    before the flight) and when on each clock (the processes' logs are stamped with wall time)."""
    return {
        "step": change.step,
        "flight_s": None if change.step is None else round(change.step * dt_s, 6),
        "t_s": round(made_s - t0, 3),
        "wall_s": time.time(),
        "host": change.host,
        "link": "up" if change.up else "down",
        "cut_wall_s": None if cut_at_s is None else round(made_s - cut_at_s, 3),
    }


def plant_presence(plant_log: Path, host: str) -> str | None:
    """The plant's last word on ``host``'s presence (its log's ``<host> joined`` / ``left``
    lines: the plant's own view, from liveliness), None before any."""
    try:
        text = plant_log.read_text(errors="replace")
    except OSError:
        return None
    joined, left = text.rfind(f" plant INFO {host} joined\n"), text.rfind(f" plant INFO {host} left\n")
    if joined == left == -1:
        return None
    return "joined" if joined > left else "left"


def _said(record: dict) -> str:
    when = "at the launch" if record["step"] is None else f"at step {record['step']}"
    return f"{record['host']} link {record['link']} {when} ({record['t_s']:.2f} s after the launch)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lab.netlab", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", default="runs/netlab", help="where the run, its logs and its PKI go")
    parser.add_argument("--scenario", help="scenario file (default: the paper's)")
    parser.add_argument(
        "--cut", dest="cuts", action="append", default=[], type=Cut.parse, metavar="HOST:AT_S:FOR_S"
    )
    parser.add_argument(
        "--forever",
        dest="forever",
        action="append",
        default=[],
        type=lambda t: Cut.parse(t, True),
        metavar="HOST:AT_S",
    )
    parser.add_argument(
        "--link",
        dest="links",
        action="append",
        default=[],
        type=LinkSpec.parse,
        metavar="HOST:DELAY_MS:LOSS",
        help="a host's link delay (ms, each way) and loss (each way) from the start; HOST * for every agent",
    )
    parser.add_argument("--timeout", type=float, default=300.0, help="stop everything after this long (s)")
    parser.add_argument(
        "--linger",
        type=float,
        default=2.0,
        metavar="S",
        help="after the plant and the logger end, wait this long for the agents to exit by themselves "
        "(netlab.json's exited_s has when each did)",
    )
    parser.add_argument(
        "--lease-ms",
        type=int,
        help="every process's Zenoh transport lease (ms): how soon a cut host is declared gone",
    )
    parser.add_argument(
        "--step-delay-ms",
        type=float,
        default=0.0,
        metavar="MS",
        help="testing: hold the plant this long at every step, so a lockstep flight flies slower "
        "than the machine would (the schedule holds at any pace)",
    )
    parser.add_argument("--outer-netns", help=argparse.SUPPRESS)
    parser.add_argument(
        "plant_args", nargs="*", help="after --: more flags for the plant (--duration 20, --noise none)"
    )
    args = parser.parse_args(argv)
    args.cuts = [*args.cuts, *args.forever]
    if args.outer_netns is None:  # outside: check, then run this again in the lab's namespaces
        reason = available()
        if reason is not None:
            print(reason, file=sys.stderr)
            return 2
        Path(args.out).mkdir(parents=True, exist_ok=True)
        outer = os.readlink("/proc/self/ns/net")
        inner = [
            sys.executable,
            "-m",
            "lab.netlab",
            "--outer-netns",
            outer,
            *(argv if argv is not None else sys.argv[1:]),
        ]
        return subprocess.run([*UNSHARE, *inner]).returncode
    try:
        return run_inside(args)
    except SetupError as exc:
        print(str(exc), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
