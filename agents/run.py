"""One quadrotor as its own OS process: ``python -m agents.run --id leader``.

Per step: wait for its own measurement (from the plant), wait for the step k-1 plans of
its live plan sources (lockstep Jacobi scheme; at its first step, their prior plans),
solve its OCP, publish plan then control.  It never reads ground truth.
"""

from __future__ import annotations

import argparse
import logging
import queue
import sys
import threading
import time

import zenoh

from agents.controller import AgentController
from agents.leadership import Leadership
from common import scenario as scn
from common import wire
from common.bus import BusConfig, Keys, add_bus_arguments, bus_config_from_args, direct, open_session
from common.lifecycle import CpuMeter, cli_exit_code, exit_code_on_bad_input, setup_logging, stop_on_signals
from common.links import LossyLink
from common.plan import Plan
from common.presence import Presence
from common.scenario_cli import add_scenario_arguments, overrides_from_args
from common.scenario_service import fetch_scenario


class PlanBook:
    """Neighbours' plans by step, filled by the subscriber thread, read by the loop."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self._solved: dict[str, dict[int, wire.PlanMsg]] = {}
        self._prior: dict[str, wire.PlanMsg] = {}

    def add(self, msg: wire.PlanMsg) -> None:
        with self.cond:
            if msg.prior:
                self._prior[msg.agent] = msg
            else:
                book = self._solved.setdefault(msg.agent, {})
                book[msg.step] = msg
                for old in [s for s in book if s < msg.step - 8]:
                    del book[old]
            self.cond.notify_all()

    def ready(self, source: str, step: int) -> bool:
        """The plan for ``step`` is here: the solved one of step-1, or a prior made at step."""
        solved = self._solved.get(source, {})
        prior = self._prior.get(source)
        return (step - 1) in solved or (prior is not None and prior.step == step)

    def select(self, source: str, step: int) -> wire.PlanMsg | None:
        """The latest solved plan before ``step``, else the latest prior not after it."""
        solved = [s for s in self._solved.get(source, {}) if s < step]
        if solved:
            return self._solved[source][max(solved)]
        prior = self._prior.get(source)
        return prior if prior is not None and prior.step <= step else None


class AgentProcess:
    """The glue between one AgentController and the bus."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, scenario: scn.Scenario, agent: str, log: logging.Logger
    ):
        self.keys = keys
        self.log = log
        self.agent = agent
        self.ctl = AgentController(scenario, agent)
        self.expect = wire.Expect(frozenset(scenario.agents.ids), scenario.time.horizon_steps + 1)
        self.rejects = wire.RejectCounter(log)
        self.gate = wire.StepGate()
        self.book = PlanBook()
        self.measurements: queue.Queue[wire.Measurement] = queue.Queue(maxsize=64)
        self.end = threading.Event()
        self.presence = Presence(session, keys, on_change=self._presence_changed)
        self.leadership = Leadership(session, keys, agent, scenario.succession(), self.presence, log)
        self._session = session
        self._subs = [
            session.declare_subscriber(keys.measurement(agent), direct(self._on_measurement)),
            session.declare_subscriber(keys.event, self._on_event),
        ]
        # Plans only from the agents this one needs (zenoh then sends it no others); a
        # handover adds subscriptions, and a source heard since step s is waited for from
        # step s + 2 on, when its step s plan is sure to have been sent after we subscribed.
        self._heard_since: dict[str, int] = {}
        self.listen_to_plans(self.ctl.plan_sources, step=-2)
        self.pub_plan = session.declare_publisher(keys.plan(agent))
        self.pub_control = session.declare_publisher(keys.control(agent))
        lk = scenario.links
        self.link = LossyLink(lk.drop_probability, lk.delay_ms, scenario.seed, agent)
        self.stale_plans = 0
        self.steps_done = 0
        self.failures = 0
        self.fail_steps: frozenset[int] = frozenset()
        self.cpu = CpuMeter()

    def listen_to_plans(self, sources: tuple[str, ...], step: int) -> None:
        """Subscribe to the plans of ``sources`` not yet heard (kept for the whole flight)."""
        for src in sources:
            if src not in self._heard_since:
                sub = self._session.declare_subscriber(self.keys.plan(src), direct(self._on_plan))
                self._subs.append(sub)
                self._heard_since[src] = step

    def _awaited(self, source: str, step: int) -> bool:
        """Whether the loop waits for ``source``'s plan at ``step`` (live and heard long enough)."""
        return self._heard_since.get(source, step) < step - 1 and self.presence.is_alive(source)

    def _presence_changed(self, name: str, arrived: bool) -> None:
        if name in self.ctl.plan_sources:
            self.log.info("%s %s", name, "joined" if arrived else "left")
        if not arrived:
            self.leadership.departed(name)
        with self.book.cond:
            self.book.cond.notify_all()

    def _on_measurement(self, sample: zenoh.Sample) -> None:
        msg = wire.receive(sample.payload.to_bytes(), "measurement", self.expect, self.rejects, self.agent)
        if msg is None:
            return
        try:
            self.measurements.put_nowait(msg)
        except queue.Full:
            self.rejects.reject("measurement", wire.WireError("queue_full"))
        with self.book.cond:
            self.book.cond.notify_all()  # a newer step has begun: stop waiting for old plans

    def _on_plan(self, sample: zenoh.Sample) -> None:
        key_agent = self.keys.last_segment(str(sample.key_expr))
        msg = wire.receive(sample.payload.to_bytes(), "plan", self.expect, self.rejects, key_agent, self.gate)
        if msg is not None:
            self.book.add(msg)

    def _on_event(self, sample: zenoh.Sample) -> None:
        msg = wire.receive(sample.payload.to_bytes(), "event", self.expect, self.rejects)
        if msg is not None and msg.event == "end":
            self.leadership.freeze()
            self.end.set()

    def _next_measurement(self, stop: threading.Event, after: int) -> wire.Measurement | None:
        while not (stop.is_set() or self.end.is_set()):
            try:
                msg = self.measurements.get(timeout=0.1)
            except queue.Empty:
                continue
            if msg.step > after:
                # a backlog after a stall: fly from the freshest localisation
                while not self.measurements.empty():
                    newer = self.measurements.get_nowait()
                    msg = newer if newer.step > msg.step else msg
                return msg
            self.rejects.reject("measurement", wire.WireError("stale_step", str(msg.step)))
        return None

    def _plans_for(self, step: int, wait_s: float) -> dict[str, Plan]:
        deadline = time.monotonic() + wait_s
        sources = self.ctl.plan_sources
        with self.book.cond:
            # Lockstep: the next measurement cannot come before our control, so this waits for
            # every live source.  Real time: a newer measurement means we are late; go on.
            self.book.cond.wait_for(
                lambda: (
                    not self.measurements.empty()
                    or all(self.book.ready(s, step) or not self._awaited(s, step) for s in sources)
                ),
                timeout=max(0.0, deadline - time.monotonic()),
            )
            # a departed agent's last plan is a ghost: fly without it
            chosen = {s: self.book.select(s, step) for s in sources if self.presence.is_alive(s)}
        # a plan older than step k-1 (lost or late): flown aged, and counted
        self.stale_plans += sum(1 for m in chosen.values() if m is not None and m.step < step - 1)
        return {s: Plan(m.agent, m.step, m.states) for s, m in chosen.items() if m is not None}

    def run(self, stop: threading.Event, plan_wait_s: float) -> None:
        last = -1
        while True:
            m = self._next_measurement(stop, last)
            if m is None:
                return
            self.cpu.start()
            if last < 0 or m.step != last + 1:
                prior = self.ctl.prior_plan(m.step, m.state)
                self.link.put(
                    self.pub_plan.put, wire.encode(wire.PlanMsg(self.agent, m.step, prior.states, True))
                )
                if last >= 0:
                    self.log.info("resuming at step %d after step %d", m.step, last)
            # Joining a mission under way: the step k-1 plans went out before we subscribed,
            # so fly the first step with what has arrived instead of waiting for them.
            joining = last < 0 and m.step > 0
            plans = self._plans_for(m.step, 0.0 if joining else plan_wait_s)
            if joining:
                self.log.info("joined the mission at step %d", m.step)
            self.ctl.set_leader(self.leadership.current())
            self.listen_to_plans(self.ctl.plan_sources, m.step)
            if m.step in self.fail_steps:
                decision = self.ctl.failed_step(m.step, m.state, "injected solver failure")
            else:
                decision = self.ctl.step(m.step, m.state, plans)
            res = decision.result
            plan_msg = wire.PlanMsg(self.agent, m.step, decision.plan.states, False)
            self.link.put(self.pub_plan.put, wire.encode(plan_msg))
            self.link.put(
                self.pub_control.put,
                wire.encode(
                    wire.Control(
                        self.agent, m.step, decision.control, res.solve_s, res.iterations, res.success
                    )
                ),
            )
            if not res.success:
                self.failures += 1
                self.log.warning("step %d: %s", m.step, res.status)
            self.steps_done += 1
            last = m.step

    def close(self) -> None:
        self.link.close()
        self.leadership.close()
        for sub in self._subs:
            sub.undeclare()
        self.presence.undeclare()


def main(
    agent: str,
    bus: BusConfig,
    scenario_file: str | None = None,
    overrides: dict | None = None,
    verbose: bool = False,
    fail_steps: frozenset[int] = frozenset(),
) -> int:
    """Run agent ``agent`` until the plant announces the end or a signal arrives.

    ``fail_steps`` are steps at which the solve is treated as failed (fault injection).
    """
    log = setup_logging(f"agent[{agent}]", verbose)
    stop = stop_on_signals()
    return exit_code_on_bad_input(
        log, lambda: _fly(agent, bus, scenario_file, overrides, log, stop, fail_steps)
    )


def _fly(
    agent: str,
    bus: BusConfig,
    scenario_file: str | None,
    overrides: dict | None,
    log: logging.Logger,
    stop: threading.Event,
    fail_steps: frozenset[int],
) -> int:
    keys = Keys(bus.run)
    local = scn.load(scenario_file, overrides) if scenario_file else None
    with open_session(bus) as session:
        scenario = local or fetch_scenario(session, keys, stop)
        if agent not in scenario.agents.ids:
            log.error("unknown agent id %r; the scenario has %s", agent, list(scenario.agents.ids))
            return 2
        proc = AgentProcess(session, keys, scenario, agent, log)
        proc.fail_steps = fail_steps
        proc.ctl.warm_up()
        proc.leadership.settle()
        proc.ctl.set_leader(proc.leadership.current())
        proc.listen_to_plans(proc.ctl.plan_sources, step=-2)  # before step 0: awaited from the start
        role = "leader" if proc.ctl.is_leader else "follower"
        token = session.liveliness().declare_token(keys.alive(agent))
        log.info(
            "ready as %s of %r (run %s, plan sources %s)", role, scenario.name, bus.run, proc.ctl.plan_sources
        )
        try:
            # wait for plans at most half the plant's deadline, so a lost plan still leaves
            # time to solve and deliver the control before the plant gives up on us
            proc.run(stop, plan_wait_s=0.5 * scenario.runtime.step_deadline_s)
        finally:
            token.undeclare()
            proc.close()
        log.info(
            "done: %d steps (%s), %d solver fallbacks, %d stale plans, %d messages lost, rejected %s",
            proc.steps_done,
            proc.cpu.summary(proc.steps_done),
            proc.failures,
            proc.stale_plans,
            proc.link.dropped,
            proc.rejects.counts() or "none",
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m agents.run",
        description="One quadrotor agent: solves its own OCP every step from the bus.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--id", required=True, dest="agent", help="agent id from the scenario (e.g. leader, f1)"
    )
    add_scenario_arguments(parser, file_default=False)
    add_bus_arguments(parser)
    parser.add_argument(
        "--fail-solves",
        type=parse_steps,
        default=frozenset(),
        metavar="STEPS",
        help="fault injection: treat the solves of these steps as failed, e.g. 50-52,80",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return parser


def parse_steps(text: str) -> frozenset[int]:
    """``"50-52,80"`` -> {50, 51, 52, 80}."""
    steps: set[int] = set()
    try:
        for part in filter(None, text.split(",")):
            lo, _, hi = part.partition("-")
            steps.update(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of steps like 50-52,80: {text!r}") from None
    return frozenset(steps)


if __name__ == "__main__":
    args = build_parser().parse_args()
    sys.exit(
        cli_exit_code(
            "agents.run",
            lambda: main(
                args.agent,
                bus_config_from_args(args),
                args.scenario,
                overrides_from_args(args),
                args.verbose,
                args.fail_solves,
            ),
        )
    )
