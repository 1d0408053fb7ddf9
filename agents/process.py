"""One quadrotor's process glue between its AgentController and the bus.

Per step (:meth:`AgentProcess.run`): measure (its own sensors' reading from the plant),
estimate (its Kalman filter), gather the step k-1 plans of its live plan sources (the
lockstep Jacobi scheme; at its first step, their prior plans), decide (solve its OCP from
the estimate), publish plan then control (then the estimate, for the flight log).  It
never reads ground truth.  Constructing one declares its keys and returns;
:meth:`AgentProcess.start` warms the solver and waits for its links (it blocks), and
:meth:`AgentProcess.run` flies.  What it may be told to get wrong is not here:
agents/faulty_process.py wraps it for fault injection.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from agents import separation
from agents.controller import AgentController, Decision
from agents.leadership import Leadership
from agents.plan_book import KEEP_STEPS, PlanBook
from agents.step_budget import StepBudget
from common.plan import Plan
from runtime import wire
from runtime.bus import PulledSubscriber
from runtime.counters import Counters
from runtime.history import SentHistory
from runtime.lifecycle import CpuMeter
from runtime.links import LossyLink
from runtime.presence import PlantWatch, Presence
from runtime.process import ProcessContext

MEASUREMENT_QUEUE = 64
ASK_TIMEOUT_S = 1.0
"""How long an answer to a plan asked for again is awaited (s)."""
ON_THE_STEP = zenoh.CongestionControl.DROP
"""How a query for plans, and its answer, meet a full transmission queue: dropped after
the transport's wait_before_drop (1 ms).  Zenoh sends queries and replies with Block by
default, which waits up to wait_before_close (5 s) for room: the question is asked on the
step's own thread, so a queue filled towards a neighbour gone silent would hold the step.
A dropped question is a plan flown without, as one lost on the way."""
PLANS_HELD = 4 * KEEP_STEPS
"""Plans of one source waiting to be read (its solved and prior ones) before the oldest is
dropped: more than the book keeps, so a drop only ever loses a plan it would discard."""
PLANS_AHEAD = MEASUREMENT_QUEUE
"""Steps a neighbour's plan may be ahead of our newest measurement: one in lockstep, more
in real time when our reading of the plant's link lags (a stall), never more than the
measurements we queue."""


class AgentProcess:
    """The glue between one AgentController and the bus; :meth:`run` is the scheme."""

    def __init__(self, ctx: ProcessContext, agent: str, controller: AgentController | None = None) -> None:
        """Declare everything on ``ctx`` (subscriptions, publishers, queryables, presence);
        it does not block: :meth:`start` gets ready for step 0.  ``controller``: the
        numerics to fly (default: the scenario's, for ``agent``)."""
        scenario = ctx.scenario
        self.ctx = ctx
        self.log = ctx.log
        self.agent = agent
        if controller is not None and controller.agent != agent:
            raise ValueError(f"the controller given flies {controller.agent}, not {agent}")
        self.ctl = AgentController(scenario, agent) if controller is None else controller
        self.expect = wire.Expect(
            frozenset(scenario.agents.ids),
            scenario.time.horizon_steps + 1,
            scenario.sensor_model().observed,  # what the plant measures, whatever estimates from it
            ctx.run_nonce,
        )
        self.rejects = wire.RejectCounter(ctx.log)
        self.receiver = ctx.receiver(self.expect, self.rejects)
        # plans near the step the plant has reached (the newest measurement), each once
        self._newest_measured = -1  # a stale one in the queue must not end a wait for plans
        self.gate = wire.StepWindow(lambda: self._newest_measured, behind=KEEP_STEPS, ahead=PLANS_AHEAD)
        self.book = PlanBook()
        self.measurements: queue.Queue[tuple[float, wire.Measurement]] = queue.Queue(
            maxsize=MEASUREMENT_QUEUE
        )
        # wait for plans at most half the plant's deadline, so a lost plan still leaves
        # time to solve and deliver the control before the plant gives up on us; in real
        # time the tick is shorter still, and the budget (the measured round trip) binds
        self.plan_wait_s = 0.5 * scenario.runtime.step_deadline_s
        self.budget = StepBudget()
        self.ended = threading.Event()
        self.aborted: str | None = None
        """Why the mission ended without the plant's end (the plant aborted or left)."""
        self.watch = PlantWatch(scenario.runtime.start_timeout_s)
        self.leadership: Leadership | None = None  # presence's history may arrive before it
        self.presence = Presence(ctx.session, ctx.keys, on_change=self._presence_changed)
        ctx.on_close(self.presence.undeclare)
        self.leadership = Leadership(
            ctx.session, ctx.keys, agent, scenario.succession(), self.presence, ctx.log, self.rejects.reject
        )
        ctx.on_close(self.leadership.close)
        ctx.subscribe(
            ctx.keys.of(wire.Measurement, agent),
            self.receiver.callback(wire.Measurement, self._on_measurement),
        )
        ctx.subscribe(ctx.keys.event, self.receiver.callback(wire.Event, self._on_event))
        self.sent = Counters()
        """Messages put, by kind: every estimate reports them (the logger's check of its record)."""
        self.pub_plan = ctx.publisher(ctx.keys.of(wire.PlanBroadcast, agent))
        # what we broadcast, kept to be asked for again: (step, prior) -> payload
        self._sent: dict[tuple[int, bool], bytes] = {}
        self._sent_lock = threading.Lock()
        ctx.hold(ctx.session.declare_queryable(ctx.keys.plans_held(agent), self._on_plan_query))
        self.pub_control = ctx.publisher(ctx.keys.of(wire.Control, agent))
        self.pub_estimate = ctx.publisher(ctx.keys.of(wire.EstimateReport, agent))
        self.history = SentHistory()
        """What we put, for the recorder to ask again for what it missed (runtime/history.py)."""
        for kind in (wire.PlanBroadcast, wire.Control, wire.EstimateReport):
            ctx.serve_history(self.history, kind, agent)
        lk = scenario.links
        self.link = LossyLink(lk.drop_probability, lk.delay_ms, scenario.seed, agent)
        ctx.on_close(self.link.close)
        # Plans only from the agents this one needs (zenoh then sends it no others); a
        # handover adds subscriptions, and a source heard since step s is waited for from
        # step s + 2 on, when its step s plan is sure to have been sent after we subscribed.
        self._heard_since: dict[str, int] = {}
        self._plan_subs: dict[str, PulledSubscriber] = {}
        ctx.on_close(self._close_plan_subscriptions)
        self.counts = Counters()
        """steps, fallbacks, stale_plans, plans_asked, plans_recovered (Zenoh's threads too)."""
        self.cpu = CpuMeter()
        self._last_step = -1

    def start(self) -> None:
        """Get ready for step 0: the warm solve, the leader settled, the plan sources
        listened to and linked, then our liveliness token (the plant may then start).
        Blocks: seconds for the solver's first solves, up to 2 s for the links."""
        self.ctl.warm_up()
        self.leadership.settle()
        self.ctl.set_leader(self.leadership.current())
        self._listen_to_plans(step=-2)  # before step 0: awaited from the start
        self._wait_for_links()
        self.ctx.token(self.ctx.keys.alive(self.agent))

    def _wait_for_links(self, timeout_s: float = 2.0) -> None:
        """Before we say we are here (and the plant may start): a direct link to each plan
        source, so that its first plan, a prior sent once, cannot go out before the mesh
        has the link that carries it to us (seen once: a follower waited its whole plan
        wait at step 0 and flew without a neighbour's plan).  Peers with bound session ids
        only (TLS); through a router every message takes the router's link anyway.  A source
        not up within ``timeout_s`` (s) is not waited for longer: it may never come."""
        tls = self.ctx.bus.tls
        if tls is None or self.ctx.bus.mode != "peer":
            return
        bound = dict(tls.session_ids)
        wanted = {bound[s] for s in self.ctl.plan_sources if s in bound}
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if wanted <= {str(z) for z in self.ctx.session.info.peers_zid()}:
                return
            time.sleep(0.01)
        self.log.info("no direct link to every plan source after %.0f s; going on without", timeout_s)

    # -- the scheme -----------------------------------------------------------------------
    def run(self) -> None:
        """measure -> estimate -> gather plans -> decide -> publish, once per step, until the end."""
        while (got := self._measure()) is not None:
            arrived, m = got
            self._before_step(m.step)
            self.cpu.start()
            cutoff = self.budget.cutoff(m.step, arrived, m.deadline_s, m.held_s)
            self.ctl.observe(m.step, m.values, m.relative, flown=m.held_s >= 0)
            if m.step != self._last_step + 1 or self._last_step < 0:
                self._announce_prior(m)
            wait_s = min(self._plan_wait(m.step), max(0.0, cutoff - time.monotonic()))
            plans = self._gather_plans(m.step, wait_s)
            gathered = time.monotonic()
            self._follow_leader(m.step)
            decision = self._decide(m, plans, self.budget.publish_by(arrived, m.deadline_s))
            self._publish(m.step, decision)
            published = time.monotonic()
            self.budget.published(m.step, published, published - gathered)
            self._last_step = m.step

    def _measure(self) -> tuple[float, wire.Measurement] | None:
        """The next measurement after the last step flown (the freshest of a backlog) with
        when it arrived (monotonic s), or None at the end of the mission or on a signal."""
        while not (self.ctx.stop.is_set() or self.ended.is_set()):
            try:
                got = self.measurements.get(timeout=0.1)
            except queue.Empty:
                self._read_plans()  # a mission paused: the book (and in-band leadership) kept current
                self._abort_if_lost()
                continue
            if got[1].step > self._last_step:
                return self._freshest(got)
            self.rejects.reject("measurement", wire.WireError("stale_step", str(got[1].step)))
        return None

    def _freshest(self, got: tuple[float, wire.Measurement]) -> tuple[float, wire.Measurement]:
        """A backlog after a stall: fly from the freshest localisation."""
        while not self.measurements.empty():
            newer = self.measurements.get_nowait()
            got = newer if newer[1].step > got[1].step else got
        return got

    def _gather_plans(self, step: int, wait_s: float) -> dict[str, Plan]:
        # Lockstep: the next measurement cannot come before our control, so this waits for
        # every live source.  Real time: a newer measurement means we are late; go on.
        chosen = self.book.gather(
            self.ctl.plan_sources,
            step,
            awaited=lambda s: self._awaited(s, step),
            alive=lambda s: step == 0 or self.presence.is_alive(s),  # as _awaited
            give_up=lambda: self._newest_measured > step,
            timeout_s=wait_s,
            ask=lambda missing: self._ask(missing, step),
            pump=self._read_plans,
        )
        # a plan older than step k-1 (lost or late): flown aged, and counted
        self.counts.add("stale_plans", sum(1 for m in chosen.values() if m.step < step - 1))
        return {s: Plan(m.agent, m.step, m.states, m.position_sigma_m) for s, m in chosen.items()}

    def _before_step(self, step: int) -> None:
        """Called with each measurement, before its step is flown (a hook for the fault
        injector, agents/faulty_process.py)."""

    def _decide(self, m: wire.Measurement, plans: dict[str, Plan], solve_by: float) -> Decision:
        return self.ctl.step(m.step, plans, solve_by)

    def _told(self, step: int, plan: Plan) -> Plan:
        """What the others are told of our ``plan`` at ``step``: the plan itself."""
        return plan

    def _publish(self, step: int, decision: Decision) -> None:
        res = decision.result
        told = self._told(step, decision.plan)
        self._broadcast(step, told.states, prior=False, sigma_m=told.position_sigma_m)
        # the plan's later inputs: what the plant flies if our next control is late
        ahead = res.inputs[1:]
        control = wire.Control(
            self.agent, step, decision.control, res.solve_s, res.iterations, res.success, ahead
        )
        put = self.history.keeping(
            "control", self.agent, step, self.sent.counting("control", self.pub_control.put)
        )
        self.link.put(put, self.ctx.encode(control))
        est = self.ctl.estimate
        t_s = step * self.ctx.scenario.time.dt_s
        for suspect in self.ctl.take_new_suspects():
            self.log.warning(
                "step %d: %s is suspect: its broadcast position keeps failing the check against our "
                "relative sensor; kept clear of where it is sensed, not where it says it is",
                step,
                suspect,
            )
        suspects = tuple(sorted(self.ctl.watch.suspects))
        sent = self.sent.snapshot(plus="estimate")
        report = wire.EstimateReport(
            self.agent, step, t_s, est.state, est.covariance_diag, est.innovation, suspects, sent
        )
        # for the record only: not on any critical path
        put = self.sent.counting("estimate", self.pub_estimate.put)
        self.history.keeping("estimate", self.agent, step, put)(self.ctx.encode(report))
        if not res.success:
            self.counts.add("fallbacks")
            self.log.warning("step %d: %s", step, res.status)
        self.counts.add("steps")

    def _broadcast(self, step: int, states: np.ndarray, *, prior: bool, sigma_m: float = 0.0) -> None:
        """Publish a plan (with our position's standard deviation ``sigma_m``, m), and keep it
        a few steps for a neighbour that asks again."""
        claim = self.leadership.claim() if self.leadership is not None else None
        follows = None if claim is None else (claim.term, claim.agent)
        payload = self.ctx.encode(wire.PlanBroadcast(self.agent, step, states, prior, sigma_m, follows))
        with self._sent_lock:
            self._sent[(step, prior)] = payload
            for old in [k for k in self._sent if k[0] < step - KEEP_STEPS]:
                del self._sent[old]
        put = self.sent.counting("plan", self.pub_plan.put)
        self.link.put(put if prior else self.history.keeping("plan", self.agent, step, put), payload)

    # -- joining, resuming, handover ------------------------------------------------------
    def _announce_prior(self, m: wire.Measurement) -> None:
        """First step or a gap (joining, resuming after a stall): announce the hover plan
        the neighbours fly with until our first solved one arrives."""
        prior = self.ctl.prior_plan(m.step)
        self._broadcast(m.step, prior.states, prior=True, sigma_m=prior.position_sigma_m)
        if self._last_step >= 0:
            self.log.info("resuming at step %d after step %d", m.step, self._last_step)
        elif m.step > 0:
            self.log.info("joined the mission at step %d", m.step)

    def _plan_wait(self, step: int) -> float:
        """Joining a mission under way: the step k-1 plans went out before we subscribed,
        so the first step flies with what has arrived instead of waiting for them."""
        return 0.0 if self._last_step < 0 and step > 0 else self.plan_wait_s

    def _follow_leader(self, step: int) -> None:
        """A handover: fly under the current leader, listening to its plans from now on."""
        self.ctl.set_leader(self.leadership.current())
        self._listen_to_plans(step)

    def _listen_to_plans(self, step: int) -> None:
        """Subscribe to the plans of the sources not yet heard, and let go of those no
        longer needed (an agent gone out of reach, agents/reach.py: Zenoh then stops
        sending us its plans)."""
        sources = self.ctl.plan_sources
        for src in sources:
            if src not in self._heard_since:
                key = self.ctx.keys.of(wire.PlanBroadcast, src)
                self._plan_subs[src] = PulledSubscriber.declare(
                    self.ctx.session, key, self._on_plan, PLANS_HELD
                )
                self._heard_since[src] = step
        for src in [s for s in self._plan_subs if s not in sources]:
            self._plan_subs.pop(src).subscriber.undeclare()
            del self._heard_since[src]
            self.book.forget(src)
            self.counts.add("sources_let_go")

    def _close_plan_subscriptions(self) -> None:
        for sub in self._plan_subs.values():
            sub.subscriber.undeclare()
        self._plan_subs.clear()

    def _read_plans(self) -> int:
        """Add the plans waiting on the sources' subscribers to the book (this thread reads
        them, not Zenoh's: runtime/bus.py PulledSubscriber); how many came."""
        return sum(sub.drain() for sub in self._plan_subs.values())

    def _awaited(self, source: str, step: int) -> bool:
        """Whether the loop waits for ``source``'s plan at ``step``: live, heard long enough,
        and not silent (its newest plan more than ``separation.STALE_STEPS`` older than
        step k-1: its link is out, though its lease still runs; waiting for it each step
        would leave no time for a slow solve).  Its plans are used when they come.
        At step 0 every source is: the plant started only once it saw every agent, though
        our own link to one may still be coming up (seen over lossy links, where a TLS
        handshake takes seconds: its prior plan is then waited for, not flown without)."""
        if step == 0:
            return True
        newest = self.book.newest_step(source)
        if newest is not None and separation.is_silent(newest, step):
            return False
        return self._heard_since.get(source, step) < step - 1 and self.presence.is_alive(source)

    # -- callbacks (Zenoh's threads; a plan's on the loop's, when it reads them) -----------
    def _presence_changed(self, name: str, arrived: bool) -> None:
        self.watch.changed(name, arrived)
        if name in self.ctl.plan_sources:
            self.log.info("%s %s", name, "joined" if arrived else "left")
        if self.leadership is not None:
            if arrived:
                self.leadership.arrived(name)
            else:
                self.leadership.departed(name)
        self.book.wake()

    def _on_measurement(self, msg: wire.Measurement) -> None:
        self.watch.started()
        self._newest_measured = max(self._newest_measured, msg.step)
        try:
            self.measurements.put_nowait((time.monotonic(), msg))
        except queue.Full:
            self.rejects.reject("measurement", wire.WireError("queue_full"))
        self.book.wake()  # a newer step has begun: stop waiting for old plans

    def _on_plan(self, sample: zenoh.Sample) -> bool:
        """Check a plan and add it to the book; whether it was admitted."""
        msg = self.receiver.take(sample, wire.PlanBroadcast, self.gate)
        if msg is not None:
            self.book.add(msg)
            if self.leadership is not None:
                self.leadership.heard(msg.agent, msg.follows)
        return msg is not None

    def _ask(self, missing: tuple[str, ...], step: int) -> None:
        """Ask each source still ``missing`` at ``step`` for its plans again (the answers
        come to :meth:`_on_plan_reply`, through the same checks as a broadcast one)."""
        for source in missing:
            self.counts.add("plans_asked")
            key = self.ctx.keys.plans_held(source)
            # both plans come on the one key: Zenoh's default consolidation would keep one
            self.ctx.session.get(
                f"{key}?step={step}",
                self._on_plan_reply,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=ASK_TIMEOUT_S,
                congestion_control=ON_THE_STEP,
            )

    def _on_plan_query(self, query: zenoh.Query) -> None:
        """A neighbour asks for what it needs at ``step``: our solved plan of step - 1 and
        any prior plan of ``step`` (what PlanBook.ready takes)."""
        self.counts.add("plan_queries")
        try:
            step = int(query.parameters.get("step") or "")
        except ValueError:
            return
        with self._sent_lock:
            payloads = [self._sent.get((step - 1, False)), self._sent.get((step, True))]
        for payload in filter(None, payloads):
            query.reply(query.key_expr, payload, congestion_control=ON_THE_STEP)

    def _on_plan_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is not None and self._on_plan(reply.ok):
            self.counts.add("plans_recovered")

    def _on_event(self, msg: wire.Event) -> None:
        if msg.event == "end":
            self.leadership.freeze()
            self.ended.set()
        else:
            self.watch.event(msg)
            self._abort_if_lost()

    def _abort_if_lost(self) -> None:
        reason = self.watch.lost()
        if reason is not None and not self.ended.is_set():
            self.aborted = reason
            self.ended.set()

    def stats(self) -> AgentStats:
        """What this agent has counted so far."""
        c = self.counts.snapshot()
        steps = c.get("steps", 0)
        return AgentStats(
            steps=steps,
            cpu=self.cpu.summary(steps),
            fallbacks=c.get("fallbacks", 0),
            stale_plans=c.get("stale_plans", 0),
            plans_asked=c.get("plans_asked", 0),
            plans_recovered=c.get("plans_recovered", 0),
            plan_queries=c.get("plan_queries", 0),
            lost=self.link.dropped,
            fast_failure_statuses=self.ctl.fast_failure_statuses,
            fast_capped=self.ctl.fast_capped,
            rejected=self.rejects.counts(),
            sent=self.sent.snapshot(),
            separation_dropped=self.ctl.separation_dropped,
            nearest_dropped_m=self.ctl.nearest_dropped_m,
        )


@dataclass(frozen=True)
class AgentStats:
    """An agent's counts over its flight: what its last log line says."""

    steps: int
    cpu: str
    """CPU time per step, as CpuMeter.summary puts it."""
    fallbacks: int
    """Solves that failed: the safe control flown."""
    stale_plans: int
    """Plans flown older than the step before (lost or late, aged by their delay)."""
    plans_asked: int
    plans_recovered: int
    """Plans asked for again, and those the answers brought."""
    plan_queries: int
    """Queries of the plans we hold that reached us (runtime/query_limits.py bounds them per source)."""
    lost: int
    """Messages the lossy link dropped (links.drop_probability)."""
    fast_failure_statuses: dict[str, int]
    """Fast-method solves taken over by Ipopt, by the fast method's return status."""
    fast_capped: int
    """Fast solves stopped short of convergence and flown, Ipopt too slow for the tick."""
    rejected: dict[str, int]
    sent: dict[str, int]
    separation_dropped: int = 0
    """Others with a posed separation row left out of a solve (``safety.nearest_others``)."""
    nearest_dropped_m: float = float("inf")
    """The least predicted distance (m) of an other left out of a solve."""

    @property
    def fast_failures(self) -> int:
        return sum(self.fast_failure_statuses.values())

    def __str__(self) -> str:
        return (
            f"{self.steps} steps ({self.cpu}), {self.fallbacks} solver fallbacks, {self.stale_plans} "
            f"stale plans, {self.plans_asked} plans asked for again ({self.plans_recovered} recovered), "
            f"{self.plan_queries} queries of our plans heard, "
            f"{self.lost} messages lost, {self.fast_failures} fast-method solves taken over by Ipopt"
            f"{f' {self.fast_failure_statuses}' if self.fast_failure_statuses else ''}, "
            f"{self.fast_capped} flown short of convergence (Ipopt too slow for the tick), "
            f"rejected {self.rejected or 'none'}, sent {self.sent}, "
            f"{self.separation_dropped} separation rows beyond the nearest left out"
            f"{f' (nearest {self.nearest_dropped_m:.2f} m)' if self.separation_dropped else ''}"
        )
