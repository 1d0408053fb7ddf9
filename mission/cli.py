"""The ``formation`` command line: one entry point for every way of flying a mission.

The solvers (casadi), the closed loop and the figures (matplotlib) are imported by the
commands that use them, so the others start at once (`formation pki`, the compose file's
one-shot service, in about 0.5 s instead of 2.6 s; `--help` likewise)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import secrets
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from common import names
from common.errors import INTERRUPTED_EXIT
from common.scenario import TABLE2_SCENARIO, Scenario
from common.scenario_cli import (
    HelpFormatter,
    add_scenario_arguments,
    scenario_flags,
    scenario_from_args,
    scenario_toml,
)
from mission.compose import compose_yaml, hosts_compose_yaml
from mission.launcher import TOPOLOGIES, Mission, free_port, mission_commands
from mission.progress import Progress
from mission.progress import subscribe as subscribe_progress
from recorder.flight_log import holds_flight
from recorder.tables import paper_table, rmse_table
from runtime.blas import single_threaded_blas
from runtime.bus import (
    DEFAULT_PORT,
    BusConfig,
    Keys,
    add_security_arguments,
    add_zenoh_arguments,
    credentials_from_args,
    endpoint,
    open_session,
    zenoh_flags,
)
from runtime.lifecycle import setup_logging, stop_on_signals
from runtime.pki import CA_DIR, DEFAULT_PKI_DIR, Credentials, identities, make_pki, pki_dir
from runtime.process import cli_exit_code


def _write_json(path: str, doc: dict[str, Any]) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {p}", file=sys.stderr)


def cmd_paper(args: argparse.Namespace) -> int:
    from mission.paper import paper_experiment

    scenario = scenario_from_args(args)
    result = paper_experiment(scenario, log=None if args.quiet else lambda m: print(m, file=sys.stderr))
    print(paper_table(result))
    if args.json:
        _write_json(args.json, result)
    return 0


class SimStepCounter:
    """``formation sim``'s step counter: one line, redrawn in place on a terminal; nothing
    otherwise (the table follows).  ``formation up`` has the richer mission.progress.Progress."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()

    def __call__(self, k: int, total: int, _decisions: object = None) -> None:
        done = k + 1
        if self.enabled and (done % 10 == 0 or done == total):
            end = "\n" if done == total else ""
            print(f"\rstep {done}/{total}", end=end, file=sys.stderr, flush=True)


def cmd_sim(args: argparse.Namespace) -> int:
    from mission.closed_loop import closed_loop_metrics, run_centralised, run_closed_loop

    scenario = scenario_from_args(args)
    fly = run_centralised if args.centralised else run_closed_loop
    result = fly(scenario, warm_start=not args.cold, on_step=SimStepCounter(not args.quiet))
    doc = closed_loop_metrics(scenario, result, run=args.run)
    print(
        rmse_table(
            doc, title=f"formation sim: {scenario.name}, noise {scenario.noise.kind}, seed {scenario.seed}"
        )
    )
    if args.json:
        _write_json(args.json, doc)
    if args.out:
        import numpy as np

        from recorder.flight_log import write_run

        flown = {a: np.zeros(len(u), dtype=bool) for a, u in result.controls.items()}  # never a fail-safe
        write_run(Path(args.out) / args.run, doc, result.states, result.controls, flown)
    return 0


def precompile(scenario: Scenario, say: Callable[[str], None]) -> None:
    """Build every agent's OCP once with ``solver.compiled`` on, so the compiled-code cache
    holds each problem shape before the agents start (and compile nothing, in parallel, on
    the plant's start clock)."""
    from agents.compiled import cache_dir
    from agents.controller import AgentController

    compiled = dataclasses.replace(scenario, solver=dataclasses.replace(scenario.solver, compiled=True))
    n = len(scenario.agents.ids)
    say(f"compiling the OCPs of {n} agents into {cache_dir()} (cached shapes are reused)")
    for i, agent in enumerate(scenario.agents.ids, 1):
        t0 = time.monotonic()
        AgentController(compiled, agent)
        say(f"  {i}/{n} {agent}: {time.monotonic() - t0:.1f} s")


def ensure_pki(directory: Path, agents: tuple[str, ...], say: Callable[[str], None]) -> Path:
    """The deployment's certificates in ``directory``, made for the identities that lack one."""
    missing = [i for i in identities(agents) if not (directory / i / f"{i}.pem").is_file()]
    if missing:
        say(f"formation: certificates for {', '.join(missing)} into {directory} (formation pki)")
        make_pki(directory, agents)
    return directory


def cmd_pki(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    directory = Path(args.out)
    made = make_pki(directory, scenario.agents.ids, tuple(args.host), keep_ca_key=not args.no_ca_key)
    ca_key = "with its key" if (directory / CA_DIR / "ca.key").is_file() else "without its key"
    print(
        f"{directory}: CA in {directory / CA_DIR} ({ca_key}) and a directory per identity "
        f"({', '.join(c.identity for c in made)}); keys 0600; hand each process its own directory"
    )
    return 0


def cmd_scenario(args: argparse.Namespace) -> int:
    print(scenario_toml(scenario_from_args(args)), end="")
    return 0


def cmd_compile(args: argparse.Namespace) -> int:
    precompile(scenario_from_args(args), lambda m: print(m, file=sys.stderr, flush=True))
    return 0


def cmd_up(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)  # fail here, before any process starts
    # the second and a random tag: two started in the same second never share a run
    run = args.run or f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"
    if holds_flight(Path(args.out) / run):
        taken = Path(args.out) / run
        print(f"formation up: {taken} holds a flight already: pass another --run", file=sys.stderr)
        return 2
    port = args.port or free_port()
    say = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    pki = None if args.insecure else ensure_pki(pki_dir(args.pki), scenario.agents.ids, say)
    specs = mission_commands(
        scenario.agents.ids,
        scenario_args=scenario_flags(args),
        topology=args.topology,
        port=port,
        run=run,
        out=str(Path(args.out).resolve()),
        realtime=args.realtime,
        live_port=args.live_port if args.live else None,
        live_wait_s=args.live_wait_s,
        pki=None if pki is None else str(pki.resolve()),
        zenoh_args=zenoh_flags(args),
    )
    run_dir = Path(args.out) / run
    if scenario.solver.compiled:
        precompile(scenario, say)
    say(
        f"formation up: run {run}, {len(specs)} processes ({args.topology} topology, port {port}), "
        f"noise {scenario.noise.kind}, logs in {run_dir / 'logs'}"
    )
    timeout = scenario.runtime.start_timeout_s + scenario.time.steps * scenario.runtime.step_deadline_s + 60
    # SIGTERM takes the same path as Ctrl-C, so the children are stopped, never orphaned;
    # and Ctrl-C is ours even when we were started with SIGINT ignored (a background job)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    progress = None if args.quiet else Progress(scenario)
    with Mission(specs, run_dir / "logs", port) as mission:
        if progress is None:
            mission.wait(timeout)
        else:
            # a session of our own, opened after the children were spawned (no fork with a live session)
            watch = BusConfig(
                mode="client" if args.topology == "router" else "peer",
                connect=(endpoint("127.0.0.1", port, secure=pki is not None),),
                run=run,
                tls=None if pki is None else Credentials.of(names.OBSERVER, pki),
            )
            with open_session(watch) as session:
                sub = subscribe_progress(session, Keys(run), progress)
                mission.wait(timeout, on_tick=progress.tick)
                progress.tick(final=True)
                sub.undeclare()
    codes = mission.stop()
    failed = {n: c for n, c in codes.items() if c not in (0, None) and not (n == names.ROUTER and c < 0)}
    metrics = run_dir / "metrics.json"
    if metrics.exists():
        doc = json.loads(metrics.read_text())
        print(rmse_table(doc, title=f"formation up: run {run}, noise {scenario.noise.kind}"))
        if doc.get("wall_s"):
            say(f"wall time {doc['wall_s']:.2f} s: {scenario.time.duration_s / doc['wall_s']:.1f}x real time")
    if failed:
        for name in failed:
            tail = (run_dir / "logs" / f"{name}.log").read_text(errors="replace").splitlines()[-5:]
            print(f"formation up: {name} exited {failed[name]}:\n  " + "\n  ".join(tail), file=sys.stderr)
        return 1
    if not metrics.exists():
        print("formation up: the logger wrote no metrics", file=sys.stderr)
        return 1
    say(f"metrics: {metrics}, flight log: {run_dir / 'flight.mcap'}")
    if args.report:
        from mission.report import make_report

        files = make_report([run_dir])["files"]
        say(f"report: {len(files)} files in {files[0].parent}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from mission.report import make_report

    runs = [Path(r) for r in args.runs]
    for r in runs:
        if not (r / "flight.mcap").exists():
            print(f"formation report: {r / 'flight.mcap'} does not exist", file=sys.stderr)
            return 2
    result = make_report(runs, Path(args.out) if args.out else None)
    for f in result["files"]:
        print(f)
    return 0


def cmd_compose(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    flags = list(scenario_flags(args))
    flags[1] = f"/scenarios/{Path(args.scenario).name}"  # the scenarios/ folder is mounted there
    if args.hosts:
        text = hosts_compose_yaml(scenario.agents.ids)
    else:
        text = compose_yaml(scenario.agents.ids, tuple(flags), run=args.run)
    if args.output == "-":
        print(text, end="")
    else:
        Path(args.output).write_text(text, encoding="utf-8")
        print(f"wrote {args.output} ({len(scenario.agents.ids)} agents)", file=sys.stderr)
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    log = setup_logging("router")
    stop = stop_on_signals()
    tls = credentials_from_args(args, names.ROUTER)  # a router's ACL: the per-role rules
    bus = BusConfig(
        mode="router",
        listen=tuple(args.listen),
        lease_ms=args.lease_ms,
        tls=tls,
        zenoh_file=args.zenoh_config,
        zenoh_settings=tuple(args.zenoh_cfg),
    )
    if tls is None:
        log.warning("INSECURE: plain TCP without certificates")
    with open_session(bus):
        log.info("Zenoh router listening on %s", ", ".join(args.listen))
        stop.wait()
    log.info("router stopped")
    return 0


def build_parser() -> argparse.ArgumentParser:
    fmt = HelpFormatter
    parser = argparse.ArgumentParser(
        prog="formation",
        description="Distributed optimal formation control of planar quadrotors (Enwerem, Baras, Romero).",
        formatter_class=fmt,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, func: Callable[[argparse.Namespace], int], text: str, scenario: bool):
        """A subcommand running ``func``, with the scenario flags if it flies one."""
        p = sub.add_parser(name, help=text, formatter_class=fmt)
        if scenario:
            add_scenario_arguments(p)
        p.set_defaults(func=func)
        return p

    p = command("paper", cmd_paper, "the paper's open-loop FHOCP and its Table III beside ours", True)
    p.set_defaults(scenario=str(TABLE2_SCENARIO))  # Table III was made with Table II's cost
    p.add_argument("--json", metavar="FILE", help="write the metrics documents of every case")
    p.add_argument("--quiet", action="store_true", help="no progress lines")

    command(
        "scenario",
        cmd_scenario,
        "print the effective scenario as TOML: the file, the flags and every default filled in",
        True,
    )
    s = command("sim", cmd_sim, "receding-horizon closed loop, every agent in this one process", True)
    s.add_argument("--json", metavar="FILE", help="write the metrics document")
    s.add_argument("--run", default="sim", help="run name recorded in the metrics document")
    s.add_argument(
        "--out", help="also write OUT/<run>/metrics.json and trajectories.npz, as formation up does"
    )
    s.add_argument("--cold", action="store_true", help="solve every step from a cold start (no warm start)")
    s.add_argument(
        "--centralised", action="store_true", help="one joint OCP for all agents per step (the baseline)"
    )
    s.add_argument("--quiet", action="store_true", help="no progress line")

    u = command("up", cmd_up, "the whole distributed mission: plant, logger and one process per agent", True)
    u.add_argument(
        "--topology",
        choices=TOPOLOGIES,
        default="peer",
        help="peer mesh, or clients through `formation router`",
    )
    u.add_argument("--run", help="run name (default: <scenario>-<timestamp>)")
    u.add_argument("--out", default="runs", help="output directory; files go to OUT/<run>/")
    u.add_argument("--port", type=int, help="port of the hub on 127.0.0.1 (TLS; default: a free one)")
    u.add_argument("--realtime", action="store_true", help="the plant ticks on the wall clock at dt")
    u.add_argument(
        "--live", action="store_true", help="serve the flight to Foxglove as it flies (ws://127.0.0.1:PORT)"
    )
    u.add_argument("--live-port", type=int, default=8765, help="the live view's port (Foxglove's is 8765)")
    u.add_argument(
        "--live-wait-s",
        type=float,
        default=0.0,
        help="with --live: wait this long (s) for Foxglove to connect",
    )
    u.add_argument("--quiet", action="store_true", help="no progress bar, only the final table")
    u.add_argument("--report", action="store_true", help="make the figures of `formation report` at the end")
    add_zenoh_arguments(u)
    add_security_arguments(u)

    rp = command(
        "report",
        cmd_report,
        "figures and an animation from a run's flight.mcap (RUN_B overlays a second run)",
        False,
    )
    rp.add_argument("runs", nargs="+", metavar="RUN", help="run directories (runs/<run>), first one reported")
    rp.add_argument("--out", help="output directory (default: RUN/report)")

    k = command("pki", cmd_pki, "make the deployment's CA and a certificate per process identity", True)
    k.add_argument("--out", default=str(DEFAULT_PKI_DIR), help="directory (keep it out of version control)")
    k.add_argument(
        "--host", action="append", default=[], help="another name or address a listener is reached by"
    )
    k.add_argument(
        "--no-ca-key",
        action="store_true",
        help="never write a new CA's key: it signs this run's identities and is gone (no identity "
        "can be added later; the compose pki service's way)",
    )

    command(
        "compile",
        cmd_compile,
        "fill the compiled-OCP cache for the scenario's agents (what --compiled uses)",
        True,
    )

    c = command(
        "compose", cmd_compose, "docker-compose.yml for the scenario's agents (one service each)", True
    )
    c.add_argument("--run", default="mission", help="run name of the containers")
    c.add_argument(
        "--hosts",
        action="store_true",
        help="the network lab's topology over many machines, a profile each (docs/deploy.md)",
    )
    c.add_argument("-o", "--output", default="docker-compose.yml", help="file to write, - for stdout")

    r = command("router", cmd_router, "a Zenoh router in this process (stand-in for zenohd)", False)
    r.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint, repeatable (default tls/127.0.0.1:7447, tcp/ with --insecure)",
    )
    r.add_argument("--lease-ms", type=int, default=1000, help="Zenoh transport lease (ms)")
    add_zenoh_arguments(r)
    add_security_arguments(r)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    single_threaded_blas()
    if args.command == "router" and not args.listen:
        args.listen = [endpoint("127.0.0.1", DEFAULT_PORT, secure=not args.insecure)]
    try:
        return cli_exit_code(f"formation {args.command}", lambda: int(args.func(args)))
    except KeyboardInterrupt:
        print(f"formation {args.command}: interrupted", file=sys.stderr)
        return INTERRUPTED_EXIT


if __name__ == "__main__":
    sys.exit(main())
