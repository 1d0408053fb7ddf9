"""The plant as its own OS process: ``python -m plant.run``.

Serves the scenario (queryable), waits for every participant's liveliness, then per step
k: publishes each agent's measurement, waits for the controls of step k from every live
agent (lockstep) or until the next tick (``--realtime``), applies the failsafe (hover
thrust, zero torque) to any agent whose control is missing, integrates and publishes
ground truth for the logger.  After T it announces the end.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import zenoh

from common import names, wire
from common import scenario as scn
from common.bus import BusConfig, Keys, add_bus_arguments, bus_config_from_args
from common.lifecycle import CpuMeter
from common.links import LossyLink
from common.presence import Presence
from common.process import ProcessContext, cli_exit_code, run_process
from common.scenario_cli import add_scenario_arguments, scenario_from_args
from common.scenario_service import serve_scenario
from plant.metrics import timing_summary
from plant.sim import Plant


class ControlInbox:
    """Controls of the current step, filled by the subscriber thread."""

    def __init__(self, expect: wire.Expect, rejects: wire.RejectCounter, keys: Keys) -> None:
        self.cond = threading.Condition()
        self.step = 0
        self.controls: dict[str, wire.Control] = {}
        self._expect = expect
        self._rejects = rejects
        self._keys = keys

    def on_sample(self, sample: zenoh.Sample) -> None:
        key_agent = self._keys.last_segment(str(sample.key_expr))
        msg = wire.receive(sample.payload.to_bytes(), wire.Control, self._expect, self._rejects, key_agent)
        if msg is None:
            return
        with self.cond:
            if msg.step != self.step:
                self._rejects.reject("control", wire.WireError("stale_step", f"{msg.step} at {self.step}"))
                return
            self.controls[msg.agent] = msg
            self.cond.notify_all()

    def wake(self) -> None:
        """Re-check the wait condition (someone arrived or left)."""
        with self.cond:
            self.cond.notify_all()

    def begin(self, step: int) -> None:
        with self.cond:
            self.step = step
            self.controls = {}

    def collect(self, presence: Presence, agents: tuple[str, ...], until: float) -> dict[str, wire.Control]:
        """Wait until every live agent's control is in, or the monotonic time ``until``."""
        with self.cond:
            self.cond.wait_for(
                lambda: all(a in self.controls or not presence.is_alive(a) for a in agents),
                timeout=max(0.0, until - time.monotonic()),
            )
            return dict(self.controls)


def fly(ctx: ProcessContext, realtime: bool, wait_for_logger: bool, wait_for: tuple[str, ...] = ()) -> int:
    """The plant's process body: wait for everyone, fly the mission, announce its end."""
    scenario, keys, log, stop = ctx.scenario, ctx.keys, ctx.log, ctx.stop
    agents = scenario.agents.ids
    rejects = wire.RejectCounter(log)
    expect = wire.Expect(frozenset(agents))
    inbox = ControlInbox(expect, rejects, keys)

    def presence_changed(name: str, arrived: bool) -> None:
        log.info("%s %s", name, "joined" if arrived else "left")
        inbox.wake()  # a departed agent's control is no longer awaited

    presence = Presence(ctx.session, keys, on_change=presence_changed)
    ctx.on_close(presence.undeclare)
    # Announce the scenario to any process that asks (agents and logger started without a file).
    ctx.hold(serve_scenario(ctx.session, keys, scenario))
    ctx.subscribe(keys.all("control"), inbox.on_sample)
    pub_meas = {a: ctx.publisher(keys.measurement(a)) for a in agents}
    links = scenario.links
    link = LossyLink(links.drop_probability, links.delay_ms, scenario.seed, names.PLANT)
    ctx.on_close(link.close)
    pub_truth = {a: ctx.publisher(keys.truth(a)) for a in agents}
    pub_event = ctx.publisher(keys.event)
    ctx.token(keys.alive(names.PLANT))
    needed = set(agents) | ({names.LOGGER} if wait_for_logger else set()) | set(wait_for)
    log.info("waiting for %s (up to %.0f s)", sorted(needed), scenario.runtime.start_timeout_s)
    if not presence.wait_for(needed, scenario.runtime.start_timeout_s, stop):
        if stop.is_set():
            return 0
        missing = sorted(needed - presence.alive())
        log.error("start timeout: %s never joined", missing)
        return 1
    plant = Plant(scenario)
    steps = scenario.time.steps
    dt = scenario.time.dt_s
    misses = dict.fromkeys(agents, 0)
    step_s: list[float] = []
    overhead_s: list[float] = []
    pub_event.put(wire.encode(wire.Event("start", 0, {"steps": steps, "dt_s": dt})))
    log.info("start: %d steps of %.3f s, %s", steps, dt, "real time" if realtime else "lockstep")
    t0 = time.monotonic()
    cpu = CpuMeter()
    cpu.start()
    pending: list[tuple[str, bytes]] = []  # truth of the step just flown, not yet sent

    def publish_truth() -> None:
        for a, payload in pending:
            pub_truth[a].put(payload)
        pending.clear()

    k = 0
    for k in range(steps):
        if stop.is_set():
            log.info("stopping at step %d on signal", k)
            break
        inbox.begin(k)
        measured = plant.measure()
        for a in agents:
            link.put(pub_meas[a].put, wire.encode(wire.Measurement(a, k, plant.t_s, measured[a])))
        published = time.monotonic()
        # the previous step's truth only after the measurements: the agents wait for those
        publish_truth()
        until = t0 + (k + 1) * dt if realtime else published + scenario.runtime.step_deadline_s
        got = inbox.collect(presence, agents, until)
        if got and len(got) == len(agents):
            # publish -> last control, less the slowest solve: what the bus and glue cost
            waited = time.monotonic() - published
            step_s.append(waited)
            overhead_s.append(waited - max(c.solve_s for c in got.values()))
        failsafe = {a for a in agents if a not in got}
        for a in failsafe:
            misses[a] += 1
            if misses[a] == 1 or misses[a] % 20 == 0:
                log.warning("step %d: no control from %s, failsafe (%d so far)", k, a, misses[a])
        truth = plant.step({a: c.u for a, c in got.items()})
        pending[:] = [
            (a, wire.encode(wire.Truth(a, k + 1, plant.t_s, truth[a], plant.applied[a], a in failsafe)))
            for a in agents
        ]
        if realtime:
            time.sleep(max(0.0, t0 + (k + 1) * dt - time.monotonic()))
    else:
        k = steps
    publish_truth()
    elapsed = time.monotonic() - t0
    detail = {
        "steps": k,
        "deadline_misses": misses,
        "wall_s": elapsed,
        "rejected": rejects.counts(),
        "step_ms": timing_summary(step_s),
        "bus_overhead_ms": timing_summary(overhead_s),
        "measurements_dropped": link.dropped,
    }
    pub_event.put(wire.encode(wire.Event("end", k, detail)))
    log.info(
        "end after %d steps in %.2f s (%.1fx real time, %s), misses %s",
        k,
        elapsed,
        k * dt / max(elapsed, 1e-9),
        cpu.summary(k),
        misses,
    )
    if wait_for_logger:
        # keep serving until the logger has written its files and left
        with presence.changed:
            presence.changed.wait_for(
                lambda: names.LOGGER not in presence.alive() or stop.is_set(), timeout=30
            )
    return 0


def main(
    scenario: scn.Scenario,
    bus: BusConfig,
    realtime: bool,
    wait_for_logger: bool,
    verbose: bool,
    wait_for: tuple[str, ...] = (),
) -> int:
    """Serve ``scenario`` and fly it once every participant is there."""
    body = lambda ctx: fly(ctx, realtime, wait_for_logger, wait_for)  # noqa: E731
    return run_process(names.PLANT, bus, body, scenario=scenario, verbose=verbose)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m plant.run",
        description="The plant: ground truth, noise, lockstep clock and the scenario server.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_scenario_arguments(parser)
    add_bus_arguments(parser, listen_default=("tcp/127.0.0.1:7447",))
    parser.add_argument(
        "--realtime", action="store_true", help="tick on the wall clock at dt instead of lockstep"
    )
    parser.add_argument("--no-logger", action="store_true", help="do not wait for the logger before step 0")
    parser.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="NAME",
        help="also wait for this liveliness name before step 0 (an observer, a test harness)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return parser


if __name__ == "__main__":
    args = build_parser().parse_args()
    sys.exit(
        cli_exit_code(
            "plant.run",
            lambda: main(
                scenario_from_args(args),
                bus_config_from_args(args),
                args.realtime,
                not args.no_logger,
                args.verbose,
            ),
        )
    )
