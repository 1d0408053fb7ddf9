"""The logger as its own OS process: ``python -m recorder.logger``.

Subscribes to everything of a run, writes every valid message to ``<out>/<run>/flight.mcap``
as it arrives (fsynced every simulated second), scores ground truth online and, when the
plant announces the end, writes ``metrics.json`` (the metrics document of docs/protocol.md) and
``trajectories.npz`` (true states per agent), publishes the metrics and prints the RMSE
table.  SIGINT/SIGTERM finalise the flight log with its summary.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh

from common import names
from common import scenario as scn
from common.configuration import flown_configuration
from common.errors import MissionAborted
from common.scenario_cli import HelpFormatter, add_scenario_arguments
from recorder.flight_log import FILE_NAME as FLIGHT_LOG
from recorder.flight_log import FlightLog, claim_run_dir, json_safe, write_run
from recorder.lead_record import LeadRecord
from recorder.live_view import DEFAULT_PORT, LiveView
from recorder.metrics import FlightRecord, flight_metrics
from recorder.scene import TRAIL_STEPS, StepView
from recorder.tables import rmse_table
from runtime import wire
from runtime.bus import PulledSubscriber, add_bus_arguments
from runtime.history import format_steps, steps_arg
from runtime.lifecycle import CpuMeter
from runtime.liveliness import LiveSet
from runtime.presence import PlantWatch, Presence
from runtime.process import ProcessContext, process_main
from runtime.receiver import Receiver

KEPT = ("truth", "measurement", "plan", "control", "estimate")
"""The kinds whose senders keep what they put, by step, and answer for it (runtime/history.py)."""
RECOVER_TIMEOUT_S = 2.0
"""How long the logger waits for the senders' answers about what it missed (s)."""


PUMP_S = 0.02
"""The logger's main loop reads its subscribers every this many seconds (wall clock)."""


class Recorder:
    """What the logger has seen: messages recorded by its main loop (:meth:`pump`),
    presence and leadership by Zenoh's threads."""

    def __init__(
        self,
        scenario: scn.Scenario,
        log: logging.Logger,
        flight: FlightLog | None = None,
        run_nonce: str = "",
        watch: PlantWatch | None = None,
    ) -> None:
        """``run_nonce``: the flight whose messages are recorded (others are rejected);
        ``watch``: what tells it the mission is lost (fed by :meth:`on_presence`)."""
        self.scenario = scenario
        self.log = log
        self.flight = flight
        self._steps_per_sync = max(1, round(1.0 / scenario.time.dt_s))  # fsync every simulated second
        self._synced_step = 0
        self.lock = threading.Lock()
        self.expect = wire.Expect(
            frozenset(scenario.agents.ids), scenario.time.horizon_steps + 1, run=run_nonce
        )
        self.rejects = wire.RejectCounter(log)
        self.received = 0
        self.got: dict[str, Counter[str]] = defaultdict(Counter)
        """Kind -> source (the agent of the stream; the plant for events) -> messages recorded."""
        self.seen: dict[tuple[str, str], set[int]] = defaultdict(set)
        """(kind, agent) -> the steps recorded of each stream a sender keeps (runtime/history.py)."""
        self.recovered: dict[str, Counter[str]] = defaultdict(Counter)
        """Kind -> agent -> messages recorded from the senders' histories, asked for at the end."""
        self._agent_sent: dict[str, dict[str, int]] = {}  # agent -> kind -> sent, its newest estimate's
        self._sent_step: dict[str, int] = {}
        """Messages recorded so far (the end waits for them to stop coming)."""
        # each agent message once, at any step of the flight: the logger's reading of the
        # plant's link (its clock) may lag its reading of the agents' by many steps
        steps = scenario.time.steps
        self.gate = wire.StepWindow(lambda: -1, behind=steps, ahead=steps)
        nx, nu = scenario.layout.nx, scenario.layout.nu
        self.states = {a: np.full((steps + 1, nx), np.nan) for a in scenario.agents.ids}
        for a, x0 in scenario.initial_states().items():
            self.states[a][0] = x0
        self.controls = {a: np.full((steps, nu), np.nan) for a in scenario.agents.ids}
        self.failsafe = {a: np.zeros(steps, dtype=bool) for a in scenario.agents.ids}
        self.solve_s: dict[str, dict[int, float]] = {a: {} for a in scenario.agents.ids}
        self.fallbacks: dict[str, set[int]] = {a: set() for a in scenario.agents.ids}
        self.estimates = {a: np.full((steps + 1, nx), np.nan) for a in scenario.agents.ids}
        self.suspects: dict[str, dict[str, int]] = {a: {} for a in scenario.agents.ids}
        """Per agent, the others it reported suspect and the first step it did."""
        self.transitions: dict[str, list[tuple[int, bool]]] = {a: [] for a in scenario.agents.ids}
        """Agent -> (step reached, arrived) at each presence change during the flight."""
        self.plans: dict[str, dict[int, np.ndarray]] = {a: {} for a in scenario.agents.ids}
        """Solved plans by step, until the scene feed has drawn their step."""
        self.end: wire.Event | None = None
        self.ended = threading.Event()
        self.aborted: str | None = None
        self.watch = watch or PlantWatch(scenario.runtime.start_timeout_s)
        self._last_truth_step = 0
        self.presence: Presence | None = None
        """Who is alive, to check leadership claims against: the Presence that calls
        :meth:`on_presence`, made once this recorder exists."""
        self.pulled: list[PulledSubscriber] = []
        """The subscribers whose messages :meth:`pump` hands to :meth:`record`."""
        self.lead = LeadRecord(
            scenario,
            log,
            self.rejects,
            step_now=lambda: self._last_truth_step,
            alive=lambda: self.presence.alive() if self.presence is not None else frozenset(),
            ended=lambda: self.end is not None,
            flight=flight,
        )
        """Who led: the handovers the leadership tokens tell of."""

    def pump(self) -> int:
        """Record every message waiting on the subscribers :attr:`pulled`; how many came."""
        return sum(p.drain() for p in self.pulled)

    def record(self, msg: wire.Message) -> None:
        """An admitted message: stored for the metrics, and logged."""
        self._store(msg)
        if self.flight is not None:
            self.flight.write_message(msg, self.scenario.time.dt_s)

    def _store(self, msg: wire.Message) -> None:
        steps = self.scenario.time.steps
        kind = wire.KINDS.of(type(msg)).name
        with self.lock:
            self.received += 1
            self.got[kind][getattr(msg, "agent", names.PLANT)] += 1
            if kind in KEPT and not getattr(msg, "prior", False):
                self.seen[(kind, msg.agent)].add(msg.step)
            if isinstance(msg, wire.Truth):
                self._last_truth_step = max(self._last_truth_step, msg.step)
            if isinstance(msg, wire.Truth) and 1 <= msg.step <= steps:
                self.states[msg.agent][msg.step] = msg.state
                self.controls[msg.agent][msg.step - 1] = msg.control
                self.failsafe[msg.agent][msg.step - 1] = msg.failsafe
            elif isinstance(msg, wire.Control) and 0 <= msg.step < steps:
                if msg.solve_s > 0:  # an injected failure never ran the solver
                    self.solve_s[msg.agent][msg.step] = msg.solve_s
                if not msg.success:
                    self.fallbacks[msg.agent].add(msg.step)
            elif isinstance(msg, wire.PlanBroadcast) and not msg.prior and 0 <= msg.step <= steps:
                self.plans[msg.agent][msg.step] = msg.states
            elif isinstance(msg, wire.EstimateReport) and 0 <= msg.step <= steps:
                self.estimates[msg.agent][msg.step] = msg.state
                if msg.step >= self._sent_step.get(msg.agent, -1):  # the latest report of the counts
                    self._sent_step[msg.agent] = msg.step
                    self._agent_sent[msg.agent] = dict(msg.sent)
                for suspect in msg.suspects:
                    self.suspects[msg.agent].setdefault(suspect, msg.step)
            elif isinstance(msg, wire.Event) and msg.event == "end":
                self.end = msg
                self.ended.set()
            elif isinstance(msg, wire.Event):
                self.watch.event(msg)
                self.abort_if_lost()

    def on_presence(self, name: str, arrived: bool) -> None:
        """Presence changed (Zenoh's thread): tell the watch, and note an agent's departures
        and returns by the step the flight had reached, for the scene to draw."""
        self.watch.changed(name, arrived)
        with self.lock:
            if name in self.transitions and not self.ended.is_set():
                self.transitions[name].append((self._last_truth_step, arrived))

    def departed_at(self, agent: str, step: int) -> bool:
        """Whether ``agent`` had left (and not come back) by ``step``; call under the lock."""
        gone = False
        for at, arrived in self.transitions[agent]:
            if at <= step:
                gone = not arrived
        return gone

    def abort_if_lost(self) -> None:
        """End the recording if the mission is lost (the plant aborted, or left for good)."""
        reason = self.watch.lost()
        if reason is not None and self.end is None and self.aborted is None:
            self.aborted = reason
            self.ended.set()

    def _message_record(self) -> dict[str, Any]:
        """``messages`` {kind: {source: {sent, recorded}}}: what each sender says it sent (the
        plant in its end event, an agent in its newest estimate) against what this logger
        recorded; ``lost_messages`` {kind: {source: n}}: the shortfall, where there is one;
        ``recovered_messages`` {kind: {source: n}}: of those recorded, what the senders'
        histories answered with at the end (runtime/history.py).  Call with the lock held."""
        sent: dict[str, dict[str, int]] = defaultdict(dict)
        if self.end is not None:
            plant_sent = self.end.detail.get("sent", {})
            if isinstance(plant_sent, dict):
                for kind, by in plant_sent.items():
                    if isinstance(by, dict):
                        sent[kind].update({str(k): int(v) for k, v in by.items() if isinstance(v, int)})
        for agent, counts in self._agent_sent.items():
            for kind, n in counts.items():
                sent[kind][agent] = n
        messages: dict[str, dict[str, dict[str, int]]] = {}
        lost: dict[str, dict[str, int]] = {}
        for kind in sorted(set(sent) | set(self.got)):
            sources = sorted(set(sent.get(kind, {})) | set(self.got.get(kind, {})))
            messages[kind] = {}
            for source in sources:
                n_sent, n_got = sent.get(kind, {}).get(source), self.got[kind][source]
                messages[kind][source] = {"sent": n_sent, "recorded": n_got}
                if n_sent is not None and n_sent > n_got:
                    lost.setdefault(kind, {})[source] = n_sent - n_got
        recovered = {k: dict(sorted(by.items())) for k, by in sorted(self.recovered.items())}
        return {"messages": messages, "lost_messages": lost, "recovered_messages": recovered}

    def sync_if_due(self) -> None:
        """Flush and fsync the flight log once per simulated second of truth received.

        Called from the main loop: an fsync on Zenoh's receiving thread would stall it."""
        with self.lock:
            due = self._last_truth_step // self._steps_per_sync * self._steps_per_sync
            if due <= self._synced_step:
                return
            self._synced_step = due
        if self.flight is not None:
            self.flight.sync()

    def _complete_steps(self) -> int:
        """How many steps from 1 on have truth for every agent (caller holds the lock)."""
        have = np.all([~np.isnan(s[1:, 0]) for s in self.states.values()], axis=0)
        return int(np.argmin(have)) if not have.all() else int(have.size)

    def truth_complete(self, steps: int) -> bool:
        with self.lock:
            return all(not np.isnan(s[1 : steps + 1]).any() for s in self.states.values())

    def drain(self, steps: int, quiet_s: float = 0.05, timeout_s: float = 2.0) -> None:
        """After the end event: wait until the truth of the ``steps`` flown is in and no
        message has come for ``quiet_s`` (s), at most ``timeout_s``.  Each sender's link is
        read on a thread of its own, so an agent's last plans and controls may come in well
        after the plant's end event when the logger has fallen behind (a shared machine).
        Reads the subscribers meanwhile (:meth:`pump`)."""
        deadline = time.monotonic() + timeout_s
        seen = -1
        while time.monotonic() < deadline:
            self.pump()
            if self.received == seen and self.truth_complete(steps):
                return
            seen = self.received
            time.sleep(quiet_s)

    def missing(self, steps: int) -> dict[tuple[str, str], list[int]]:
        """(kind, agent) -> the steps of a ``steps``-step flight not recorded, of each stream
        its sender keeps: truth 1..steps, the rest 0..steps-1 (an agent that never sent a
        step, having joined late or gone, simply has nothing to answer)."""
        out: dict[tuple[str, str], list[int]] = {}
        with self.lock:
            for kind in KEPT:
                first = 1 if kind == "truth" else 0
                for agent in self.scenario.agents.ids:
                    have = self.seen.get((kind, agent), set())
                    gaps = [k for k in range(first, steps + first) if k not in have]
                    if gaps:
                        out[(kind, agent)] = gaps
        return out

    def record_recovered(self, msg: wire.Message) -> None:
        """A message a sender's history answered with (Zenoh's thread): recorded, and counted."""
        self.record(msg)
        with self.lock:
            self.recovered[wire.KINDS.of(type(msg)).name][getattr(msg, "agent", names.PLANT)] += 1

    def metrics(self, run: str) -> dict[str, Any]:
        """The metrics document of what was recorded (docs/protocol.md)."""
        return flight_metrics(self.scenario, run, self.snapshot())

    def snapshot(self) -> FlightRecord:
        """What was recorded, taken at once under the lock."""
        steps = self.scenario.time.steps
        with self.lock:
            announced = self.end.step if self.end is not None else steps
            return FlightRecord(
                states={a: s.copy() for a, s in self.states.items()},
                failsafe={a: f.copy() for a, f in self.failsafe.items()},
                solve_s={a: [v for _, v in sorted(d.items())] for a, d in self.solve_s.items()},
                fallbacks={a: len(f) for a, f in self.fallbacks.items()},
                end=dict(self.end.detail) if self.end is not None else None,
                announced=int(announced),
                complete=min(int(announced), self._complete_steps()),
                messages=self._message_record(),
                handovers=self.lead.handovers,
                leader=self.lead.leader.agent,
                suspects={a: dict(found) for a, found in self.suspects.items()},
                ignored_claims=self.lead.ignored_claims,
                rejected=self.rejects.counts(),
            )


SCENE_LAG_STEPS = 1200
"""Without a live view the scene is drawn after the flight, off the mission's CPU, but no
more than this many steps behind it (60 s at the paper's dt): a long flight draws it as it
flies from then on, a step a step, so that the plans kept for it stay bounded."""


class SceneFeed:
    """Draws each step of the flight, in order, once the truth of the step after it is in
    (its plans, controls and solve times are in by then), and every step left at the end."""

    def __init__(self, rec: Recorder, view: LiveView) -> None:
        self.rec = rec
        self.view = view
        self.next_step = 0

    def pump(self, final: bool = False, lag: int = 0) -> None:
        """Draw every step ready to draw, all of them when ``final``, else only those
        ``lag`` steps behind the last complete one."""
        steps = self.rec.scenario.time.steps
        while self.next_step <= steps and (final or self._complete(self.next_step + 1 + lag)):
            view = self._view_of(self.next_step)
            if view.truth:
                self.view.publish(view)
            self.next_step += 1

    def _complete(self, step: int) -> bool:
        with self.rec.lock:
            return step <= self.rec.scenario.time.steps and all(
                not np.isnan(x[step, 0]) for x in self.rec.states.values()
            )

    def _view_of(self, k: int) -> StepView:
        rec = self.rec
        steps = rec.scenario.time.steps
        with rec.lock:
            truth = {a: x[k].copy() for a, x in rec.states.items() if not np.isnan(x[k, 0])}
            interval = k < steps
            view = StepView(
                step=k,
                t_s=k * rec.scenario.time.dt_s,
                truth=truth,
                leader=rec.lead.leader_at(k),
                failsafe=frozenset(a for a in truth if interval and rec.failsafe[a][k]),
                departed=frozenset(a for a in truth if rec.departed_at(a, k)),
                plans={a: p for a in truth if (p := rec.plans[a].pop(k, None)) is not None},
                trails={
                    a: rec.states[a][max(0, k - TRAIL_STEPS) : k + 1][:, list(rec.scenario.layout.position)]
                    for a in truth
                },
                estimates={
                    a: rec.estimates[a][k].copy() for a in truth if not np.isnan(rec.estimates[a][k, 0])
                },
                controls={
                    a: rec.controls[a][k].copy()
                    for a in truth
                    if interval and not np.isnan(rec.controls[a][k, 0])
                },
                solve_ms={a: rec.solve_s[a][k] * 1e3 for a in truth if k in rec.solve_s[a]},
            )
            for book in rec.plans.values():  # anything older can no longer be drawn
                for old in [s for s in book if s < k]:
                    del book[old]
        return view


def write_outputs(out_dir: Path, doc: dict[str, Any], recorder: Recorder) -> None:
    with recorder.lock:
        write_run(out_dir, doc, recorder.states, recorder.controls, recorder.failsafe)


def main(argv: list[str] | None = None) -> int:
    """``python -m recorder.logger``: record the run until the plant announces the end; write
    and print the metrics."""
    return process_main(
        "recorder.logger",
        build_parser(),
        lambda _a: names.LOGGER,
        lambda ctx, a: record_run(
            ctx, Path(a.out), a.live_port if a.live else None, a.live_host, a.live_wait_s, a.miss_steps
        ),
        argv,
    )


def record_run(
    ctx: ProcessContext,
    out: Path,
    live_port: int | None = None,
    live_host: str = "127.0.0.1",
    live_wait_s: float = 0.0,
    miss_steps: frozenset[int] = frozenset(),
) -> int:
    """The logger's process body: record until the end, then score and write the outputs;
    with ``live_port``, serve the flight to Foxglove as it flies (recorder/live_view.py), after
    waiting up to ``live_wait_s`` (s) for a viewer to subscribe before saying it is here
    (the plant starts once it is); ``miss_steps``: steps whose messages are lost on their
    way in (fault injection, ``--miss-steps``)."""
    scenario, keys, log, run = ctx.scenario, ctx.keys, ctx.log, ctx.bus.run
    run_dir = claim_run_dir(out, run)
    if run_dir != out / run:
        log.warning("%s holds a flight already: recording this one into %s", out / run, run_dir)
    flight = FlightLog(
        run_dir / FLIGHT_LOG,
        scenario.agents.ids,
        scn.to_dict(scenario),
        configuration=flown_configuration(scenario),
        registry=ctx.registry,
    )
    ctx.on_close(flight.close)
    view = LiveView(scenario, flight, live_port, live_host)
    ctx.on_close(view.close)
    if live_wait_s > 0 and view.port is not None:
        log.info("waiting up to %.0f s for a viewer on ws://%s:%d", live_wait_s, live_host, view.port)
        if not view.watched.wait(live_wait_s):
            log.info("no viewer after %.0f s; recording without", live_wait_s)
    if view.port is not None:
        log.info(
            "live view on ws://%s:%d (Foxglove: open connection, Foxglove WebSocket)", live_host, view.port
        )
    rec = Recorder(scenario, log, flight, ctx.run_nonce, PlantWatch(scenario.runtime.start_timeout_s))
    rec.presence = Presence(ctx.session, keys, on_change=rec.on_presence)
    ctx.on_close(rec.presence.undeclare)
    feed = SceneFeed(rec, view)
    receiver = ctx.receiver(rec.expect, rec.rejects)
    # the main loop reads the flight's messages in batches, not Zenoh's threads one by one:
    # the logger takes every message of the flight (docs/decisions.md "The many messages pulled")
    for kind in ctx.registry:
        key = keys.every(kind.cls) if kind.from_agent else keys.event
        on_sample = receiver.callback(kind.cls, rec.record, rec.gate if kind.from_agent else None)
        rec.pulled.append(
            ctx.subscribe_pulled(key, on_sample if not miss_steps else _missing(on_sample, miss_steps))
        )
    votes = LiveSet(
        ctx.session,
        keys.votes,
        lambda key, alive: rec.lead.on_vote(key, alive, keys),
        log=log,
        scopes=lambda: keys.vote_scopes(rec.lead.term()),
    )
    ctx.on_close(votes.close)
    # with the history: a claim declared before this subscriber (a forged one, before the start) counts too
    claims = LiveSet(
        ctx.session,
        keys.leaders,
        lambda key, alive: rec.lead.on_leader(key, alive, keys),
        log=log,
        scopes=lambda: keys.claim_scopes(rec.lead.term()),
    )
    ctx.on_close(claims.close)
    pub_metrics = ctx.publisher(keys.metrics)
    ctx.token(keys.alive(names.LOGGER))
    log.info("recording run %s into %s", run, run_dir)
    cpu = CpuMeter()
    cpu.start()  # the logger idles until step 0: its CPU is the mission's
    while not ctx.stop.is_set():
        rec.pump()
        if rec.ended.is_set():
            break
        # drawn as it flies for a viewer; else after the end, off the mission's CPU
        feed.pump(lag=0 if view.port is not None else SCENE_LAG_STEPS)
        rec.sync_if_due()
        rec.abort_if_lost()
        ctx.stop.wait(PUMP_S)
    if rec.aborted is not None:
        raise MissionAborted(rec.aborted)  # nothing flown: no metrics to write
    steps = rec.end.step if rec.end else 0
    in_flight, flown_s = cpu.summary(steps), time.process_time()  # the mission's share, before the files
    if rec.end is not None:
        rec.drain(rec.end.step)  # the last steps' messages may still be in flight behind the end
        recover(ctx, rec, receiver, rec.end.step)
    feed.pump(final=True)
    doc = rec.metrics(run)
    write_outputs(run_dir, doc, rec)
    pub_metrics.put(wire.encode_document("metrics", doc, run=ctx.run_nonce))
    if rec.end is not None:
        flight.write("metrics", None, rec.end.step * scenario.time.dt_s, json_safe(doc))
    print(rmse_table(doc, title=f"run {run}: scenario {scenario.name}, noise {scenario.noise.kind}"))
    log.info(
        "wrote %s (in flight %s; %.2f s of CPU after it for the scene and files)",
        run_dir / "metrics.json",
        in_flight,
        time.process_time() - flown_s,
    )
    return 0 if rec.end is not None else 1


def recover(ctx: ProcessContext, rec: Recorder, receiver: Receiver, steps: int) -> None:
    """Ask each sender for the steps of its streams the record is missing (runtime/history.py),
    all at once, and record the answers through the same checks as a broadcast."""
    gaps = rec.missing(steps)
    if not gaps:
        return
    asked = sum(len(v) for v in gaps.values())
    pending = []
    for (kind, agent), missed in gaps.items():
        cls = wire.KINDS.named(kind).cls
        selector = f"{ctx.keys.history(cls, agent)}?steps={format_steps(missed)}"
        # every reply comes on the one key asked: Zenoh's default consolidation keeps one
        replies = ctx.session.get(
            selector, consolidation=zenoh.ConsolidationMode.NONE, timeout=RECOVER_TIMEOUT_S
        )
        pending.append((cls, replies))
    # an answer whose broadcast came in meanwhile (a late one) is refused as a duplicate, as
    # it should be, but it is no bad message: only the answers' other refusals are counted
    answers = _AnswerRejects(rec.rejects)
    taker = Receiver(receiver.keys, receiver.expect, answers, receiver.registry)
    for cls, replies in pending:
        for reply in replies:
            if reply.ok is not None and (msg := taker.take(reply.ok, cls, rec.gate)) is not None:
                rec.record_recovered(msg)
    got = sum(sum(by.values()) for by in rec.recovered.values())
    ctx.log.info("asked the senders again for %d messages the record missed: %d came", asked, got)


class _AnswerRejects:
    """The logger's RejectCounter for the senders' answers, less their duplicates."""

    def __init__(self, rejects: wire.RejectCounter) -> None:
        self._rejects = rejects

    def reject(self, where: str, error: wire.WireError) -> None:
        if error.reason != "duplicate":
            self._rejects.reject(where, error)


def _missing(
    on_sample: Callable[[zenoh.Sample], None], steps: frozenset[int]
) -> Callable[[zenoh.Sample], None]:
    """``on_sample``, except that every message of ``steps`` is lost on its way in (fault
    injection: what recovery from the senders' histories is tested against)."""

    def lossy(sample: zenoh.Sample) -> None:
        body = msgpack.unpackb(sample.payload.to_bytes())
        if not (isinstance(body, dict) and body.get("step") in steps):
            on_sample(sample)

    return lossy


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m recorder.logger",
        description="The logger: records a run, scores it on ground truth, writes metrics.json.",
        formatter_class=HelpFormatter,
    )
    add_scenario_arguments(parser, file_default=False)
    add_bus_arguments(parser)
    parser.add_argument("--out", default="runs", help="output directory; files go to OUT/<run>/")
    parser.add_argument("--live", action="store_true", help="serve the flight to Foxglove as it flies")
    parser.add_argument(
        "--live-port", type=int, default=DEFAULT_PORT, help="the live view's port (0: any free)"
    )
    parser.add_argument(
        "--live-host", default="127.0.0.1", help="the live view's address (0.0.0.0: every one)"
    )
    parser.add_argument(
        "--live-wait-s",
        type=float,
        default=0.0,
        help="with --live: wait this long (s) for a viewer before the mission may start",
    )
    parser.add_argument(
        "--miss-steps",
        type=steps_arg,
        default=frozenset(),
        metavar="STEPS",
        help="fault injection: lose every message of these steps on its way in (45-47,111)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return parser


if __name__ == "__main__":
    sys.exit(main())
