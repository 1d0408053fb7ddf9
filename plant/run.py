"""The plant as its own OS process: ``python -m plant.run``.

Serves the scenario (queryable), waits for every participant's liveliness, then per step
k: publishes each agent's measurement, waits for the controls of step k from every live
agent (lockstep) or until the next tick (``--realtime``), applies the failsafe to any agent
whose control is missing (the rest of the plan it last sent, plant/failsafe.py, then hover
thrust and zero torque), integrates and publishes ground truth for the logger.  After T it
announces the end.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

from common import names
from common.configuration import flown_configuration, one_line
from common.errors import MissionAborted, SetupError
from common.scenario_cli import HelpFormatter, add_scenario_arguments
from common.timing import timing_summary
from plant.failsafe import LastPlans
from plant.sim import Plant
from plant.step_gate import StepGate
from runtime import wire
from runtime.bus import DEFAULT_ENDPOINT, Impostor, add_bus_arguments, impostors
from runtime.counters import Counters
from runtime.history import SentHistory, steps_arg
from runtime.lifecycle import CpuMeter
from runtime.links import LossyLink
from runtime.presence import LINGER_S, Presence
from runtime.process import ProcessContext, process_main
from runtime.scenario_service import serve_scenario


class ControlInbox:
    """Controls of the current step, filled by the subscriber thread."""

    def __init__(self, rejects: wire.RejectCounter) -> None:
        self.cond = threading.Condition()
        self.step = 0
        self.controls: dict[str, wire.Control] = {}
        self.arrived: dict[str, float] = {}
        """Monotonic time (s) each control of the current step arrived."""
        self.open = False
        """Whether the current step still takes controls (from ``begin`` until ``collect``
        returns: one that comes after is late, though of the current step)."""
        self.late: dict[str, wire.Control] = {}
        """Each agent's newest control that came after its tick: its input is not flown, its
        plan is (the fail-safe flies its later inputs, plant/failsafe.py)."""
        self._rejects = rejects

    def on_control(self, msg: wire.Control) -> None:
        """An admitted control (Zenoh's thread): kept for its step, or as late, or refused."""
        with self.cond:
            if msg.step != self.step or not self.open:
                if msg.step <= self.step and msg.step > getattr(self.late.get(msg.agent), "step", -1):
                    self.late[msg.agent] = msg
                self._rejects.reject("control", wire.WireError("stale_step", f"{msg.step} at {self.step}"))
                return
            if msg.agent in self.controls:  # the first of a step is flown; a second is not genuine
                self._rejects.reject("control", wire.WireError("duplicate", f"{msg.agent} {msg.step}"))
                return
            self.controls[msg.agent] = msg
            self.arrived[msg.agent] = time.monotonic()
            self.cond.notify_all()

    def wake(self) -> None:
        """Re-check the wait condition (someone arrived or left)."""
        with self.cond:
            self.cond.notify_all()

    def begin(self, step: int) -> dict[str, float]:
        """Start collecting ``step``; returns when each control of the step before arrived."""
        with self.cond:
            self.step = step
            self.open = True
            self.controls = {}
            arrived, self.arrived = self.arrived, {}
            return arrived

    def take_late(self) -> list[wire.Control]:
        """The late controls kept since the last call."""
        with self.cond:
            late, self.late = list(self.late.values()), {}
            return late

    def collect(self, presence: Presence, agents: tuple[str, ...], until: float) -> dict[str, wire.Control]:
        """Wait until every live agent's control is in, or the monotonic time ``until``."""
        with self.cond:
            self.cond.wait_for(
                lambda: all(a in self.controls or not presence.is_alive(a) for a in agents),
                timeout=max(0.0, until - time.monotonic()),
            )
            self.open = False
            return dict(self.controls)


class PlantProcess:
    """The glue between the simulated world (plant.sim.Plant) and the bus; :meth:`run` is
    the lockstep (or real-time) clock."""

    def __init__(self, ctx: ProcessContext, realtime: bool, gate: StepGate | None = None) -> None:
        scenario, keys = ctx.scenario, ctx.keys
        self.ctx = ctx
        self.log = ctx.log
        self.realtime = realtime
        self.gate = gate
        """Steps held at for an outside party (the network lab's link changes, plant/step_gate.py)."""
        self.agents = scenario.agents.ids
        self.rejects = wire.RejectCounter(ctx.log)
        self.inbox = ControlInbox(self.rejects)
        receiver = ctx.receiver(wire.Expect(frozenset(self.agents), run=ctx.run_nonce), self.rejects)
        self.presence = Presence(ctx.session, keys, on_change=self._presence_changed)
        ctx.on_close(self.presence.undeclare)
        # Announce the scenario to any process that asks (agents and logger started without a file).
        ctx.hold(serve_scenario(ctx.session, keys, scenario, ctx.run_nonce))
        ctx.subscribe(keys.every(wire.Control), receiver.callback(wire.Control, self.inbox.on_control))
        self.pub_measurement = {a: ctx.publisher(keys.of(wire.Measurement, a)) for a in self.agents}
        lk = scenario.links
        self.link = LossyLink(lk.drop_probability, lk.delay_ms, scenario.seed, names.PLANT)
        ctx.on_close(self.link.close)
        self.pub_truth = {a: ctx.publisher(keys.of(wire.Truth, a)) for a in self.agents}
        self.pub_event = ctx.publisher(keys.event)
        self.sent = {kind: Counters() for kind in ("measurement", "truth", "event")}
        """Per kind, messages put by source (an agent; the plant for events): the end event
        reports them (the logger's check)."""
        self.history = SentHistory()
        """What we put, for the recorder to ask again for what it missed (runtime/history.py)."""
        for kind in (wire.Measurement, wire.Truth):
            ctx.serve_history(self.history, kind, "*")
        ctx.token(keys.alive(names.PLANT))
        self.plant = Plant(scenario)
        self.misses = dict.fromkeys(self.agents, 0)
        self.named_impostors: list[Impostor] = []
        self.hovered = dict.fromkeys(self.agents, 0)
        """Missed ticks flown on the vehicle's hold: the agent's last plan was used up (or never came)."""
        self.last_plans = LastPlans()
        self.step_s: list[float] = []
        self.overhead_s: list[float] = []
        self._pending_truth: list[tuple[str, int, bytes]] = []  # of the step just flown, not yet sent
        self.held_s = 0.0
        """Wall time (s) the flight stood at the gate's steps."""

    def _presence_changed(self, name: str, arrived: bool) -> None:
        self.log.info("%s %s", name, "joined" if arrived else "left")
        self.inbox.wake()  # a departed agent's control is no longer awaited

    def wait_for(self, needed: set[str]) -> bool:
        """Wait for every participant before step 0; False on the start timeout or a signal.
        A session holding an agent's bound id under another certificate is named at once."""
        timeout_s = self.ctx.scenario.runtime.start_timeout_s
        self.log.info("waiting for %s (up to %.0f s)", sorted(needed), timeout_s)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self.ctx.stop.is_set():
            if self.presence.wait_for(needed, min(1.0, deadline - time.monotonic()), self.ctx.stop):
                return True
            for impostor in self.impostors():
                if impostor not in self.named_impostors:
                    self.named_impostors.append(impostor)
                    self.log.error("%s", impostor)
        return False

    def impostors(self) -> list[Impostor]:
        """Links holding a bound identity's session id under another certificate (TLS only)."""
        tls = self.ctx.bus.tls
        return [] if tls is None else impostors(self.ctx.session, dict(tls.session_ids))

    def run(self) -> int:
        """Fly every step (measure -> collect controls -> integrate), then announce the end;
        returns the number of steps flown."""
        steps, dt = self.ctx.scenario.time.steps, self.ctx.scenario.time.dt_s
        self.pub_event.put(self.ctx.encode(wire.Event("start", 0, {"steps": steps, "dt_s": dt})))
        self.sent["event"].add(names.PLANT)
        self.log.info(
            "start: %d steps of %.3f s, %s", steps, dt, "real time" if self.realtime else "lockstep"
        )
        self.log.info("flying %s", one_line(flown_configuration(self.ctx.scenario)))
        t0 = time.monotonic()
        cpu = CpuMeter()
        cpu.start()
        k = 0
        while k < steps and not self.ctx.stop.is_set():
            if self.realtime and k == 1:
                # the clock runs from the first step's controls: step 0 is the arming step,
                # awaited like lockstep (first solves, prior plans), then the tick runs
                t0 = time.monotonic() - dt
            held_s = self._hold(k)
            if self.realtime:
                t0 += held_s  # the tick clock stands while the flight is held
            until = self._deadline(k, t0)
            published = self._measure(k, until)
            self._integrate(k, self._collect(k, published, until))
            if self.realtime:
                time.sleep(max(0.0, t0 + (k + 1) * dt - time.monotonic()))
            k += 1
        if k < steps:
            self.log.info("stopping at step %d on signal", k)
        self._publish_truth()
        self._announce_end(k, time.monotonic() - t0, cpu)
        return k

    def _hold(self, k: int) -> float:
        """Hold at step ``k`` if the gate says so; returns how long (s)."""
        held = None if self.gate is None else self.gate.hold(k, self.ctx.stop)
        if held is None:
            return 0.0
        self.held_s += held
        if self.gate.released(k):
            self.log.debug("held at step %d for %.3f s", k, held)
        elif not self.ctx.stop.is_set():
            self.log.warning("held at step %d: no release in %.0f s, flying on", k, held)
        return held

    def _deadline(self, k: int, t0: float) -> float | None:
        """When (monotonic s) the plant stops waiting for step ``k``'s controls; None:
        ``step_deadline_s`` after its measurements are published (lockstep, arming)."""
        if self.realtime and k > 0:
            return t0 + (k + 1) * self.ctx.scenario.time.dt_s
        return None

    def _measure(self, k: int, until: float | None) -> float:
        """Publish every agent's measurement of step ``k``, each with the time left until
        ``until`` and how long ago its previous control arrived; returns when (monotonic s)."""
        arrived = self.inbox.begin(k)
        measured, relative = self.plant.measure(), self.plant.measure_relative()
        observed = self.plant.sensors.observed
        now = time.monotonic()
        deadline_s = self.ctx.scenario.runtime.step_deadline_s if until is None else until - now
        for a in self.agents:
            held_s = now - arrived[a] if a in arrived else -1.0
            msg = wire.Measurement(
                a, k, self.plant.t_s, observed, measured[a], deadline_s, held_s, relative[a]
            )
            put = self.sent["measurement"].counting(a, self.pub_measurement[a].put)
            put = self.history.keeping("measurement", a, k, put)
            self.link.put(put, self.ctx.encode(msg))
        published = time.monotonic()
        # the previous step's truth only after the measurements: the agents wait for those
        self._publish_truth()
        return published

    def _collect(self, k: int, published: float, until: float | None) -> dict[str, wire.Control]:
        """The controls of step ``k`` from every live agent, or those in by ``until``."""
        if until is None:
            until = published + self.ctx.scenario.runtime.step_deadline_s
        got = self.inbox.collect(self.presence, self.agents, until)
        if got and len(got) == len(self.agents):
            # publish -> last control, less the slowest solve: what the bus and glue cost
            waited = time.monotonic() - published
            self.step_s.append(waited)
            self.overhead_s.append(waited - max(c.solve_s for c in got.values()))
        for a in self.agents:
            if a not in got:
                self.misses[a] += 1
                if self.misses[a] == 1 or self.misses[a] % 20 == 0:
                    self.log.warning(
                        "step %d: no control from %s, failsafe (%d so far)", k, a, self.misses[a]
                    )
        return got

    def _integrate(self, k: int, got: dict[str, wire.Control]) -> None:
        """Apply the controls (the failsafe where one is missing) over one interval."""
        inputs = {}
        for late in self.inbox.take_late():  # a late control's plan is still the newest plan
            self.last_plans.accepted(late)
        for a in self.agents:
            if a in got:
                self.last_plans.accepted(got[a])
                inputs[a] = got[a].u
            elif (planned := self.last_plans.planned(a, k)) is not None:
                inputs[a] = planned
            else:
                self.hovered[a] += 1  # no input: the plant flies the vehicle's hold
        truth = self.plant.step(inputs)
        self._pending_truth = [
            (
                a,
                k + 1,
                self.ctx.encode(
                    wire.Truth(a, k + 1, self.plant.t_s, truth[a], self.plant.applied[a], a not in got)
                ),
            )
            for a in self.agents
        ]

    def _publish_truth(self) -> None:
        for a, step, payload in self._pending_truth:
            self.pub_truth[a].put(payload)
            self.sent["truth"].add(a)
            self.history.keep("truth", a, step, payload)
        self._pending_truth = []

    def _announce_end(self, k: int, elapsed_s: float, cpu: CpuMeter) -> None:
        detail = {
            "steps": k,
            "deadline_misses": self.misses,
            "hover_steps": self.hovered,
            "wall_s": elapsed_s,
            "rejected": self.rejects.counts(),
            "step_ms": timing_summary(self.step_s),
            "bus_overhead_ms": timing_summary(self.overhead_s),
            "measurements_dropped": self.link.dropped,
            # this end event included
            "sent": {
                kind: c.snapshot(plus=names.PLANT if kind == "event" else None)
                for kind, c in self.sent.items()
            },
        }
        self.pub_event.put(self.ctx.encode(wire.Event("end", k, detail)))
        rtf = k * self.ctx.scenario.time.dt_s / max(elapsed_s, 1e-9)
        held = (
            "" if self.gate is None else f", {self.held_s:.2f} s of it held at {len(self.gate.steps)} steps"
        )
        self.log.info(
            "end after %d steps in %.2f s (%.1fx real time%s, %s), misses %s",
            k,
            elapsed_s,
            rtf,
            held,
            cpu.summary(k),
            self.misses,
        )

    def abort(self, reason: str, linger_s: float = 1.0, repeats: int = 5) -> None:
        """Tell every process the mission will not fly (an ``abort`` event), ``repeats``
        times over ``linger_s`` (s) before the session closes: on a lossy link one event may
        not arrive, and a process that misses them all waits PlantWatch's start grace."""
        payload = self.ctx.encode(wire.Event("abort", 0, {"reason": reason}))
        for _ in range(repeats):
            self.pub_event.put(payload)
            time.sleep(linger_s / repeats)

    def linger_for(self, name: str, timeout_s: float = LINGER_S) -> None:
        """Keep serving until ``name`` (the logger, writing its files) has left."""
        self.presence.wait_gone(name, timeout_s, self.ctx.stop)


def fly(
    ctx: ProcessContext,
    realtime: bool,
    wait_for_logger: bool,
    wait_for: tuple[str, ...] = (),
    gate: StepGate | None = None,
) -> int:
    """The plant's process body: wait for everyone, fly the mission, announce its end."""
    proc = PlantProcess(ctx, realtime, gate)
    needed = set(ctx.scenario.agents.ids) | ({names.LOGGER} if wait_for_logger else set()) | set(wait_for)
    if not proc.wait_for(needed):
        if ctx.stop.is_set():
            return 0
        missing = sorted(needed - proc.presence.alive())
        reason = f"start timeout: {', '.join(missing)} never joined"
        held = [str(i) for i in proc.named_impostors if i.identity in missing]
        reason += f" ({'; '.join(held)})" if held else ""
        proc.abort(reason)
        raise MissionAborted(reason)
    proc.run()
    if wait_for_logger:
        proc.linger_for(names.LOGGER)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m plant.run``: serve the scenario and fly it once every participant is there."""
    return process_main(
        "plant.run", build_parser(), lambda _a: names.PLANT, _fly_from_args, argv, serves=True, check=_check
    )


def _fly_from_args(ctx: ProcessContext, args: argparse.Namespace) -> int:
    gate = None
    if args.hold_at:
        gate = StepGate(Path(args.hold_dir), args.hold_at, args.hold_timeout_s)
    return fly(ctx, args.realtime, not args.no_logger, tuple(args.wait_for), gate)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m plant.run",
        description="The plant: ground truth, noise, lockstep clock and the scenario server.",
        formatter_class=HelpFormatter,
    )
    add_scenario_arguments(parser)
    add_bus_arguments(parser, listen_default=(DEFAULT_ENDPOINT,))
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
    lab = parser.add_argument_group(
        "holding the flight (the network lab, tests)",
        "before the measurements of each step of --hold-at, write DIR/K.held and wait for "
        "DIR/K.go: an outside party acts at an exact step of the flight (plant/step_gate.py)",
    )
    lab.add_argument(
        "--hold-at", type=steps_arg, metavar="STEPS", help="steps to hold at, e.g. 100,140 or 0-399"
    )
    lab.add_argument("--hold-dir", metavar="DIR", help="where the hold files are (required with --hold-at)")
    lab.add_argument(
        "--hold-timeout-s", type=float, default=300.0, metavar="S", help="fly on after holding this long"
    )
    return parser


def _check(args: argparse.Namespace, _scenario: object) -> None:
    if args.hold_at and not args.hold_dir:
        raise SetupError("--hold-at needs --hold-dir DIR")


if __name__ == "__main__":
    sys.exit(main())
