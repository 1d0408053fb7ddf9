"""One agent's receding-horizon controller: the numerics its process loop calls every step.

Per step: :meth:`AgentController.observe` its sensors' reading (the estimator turns it into
a state estimate, fed with the control it applied), then :meth:`AgentController.step` its
OCP from that estimate and its neighbours' broadcast plans, kept clear of every other
agent's plan (agents/separation.py).  It never sees ground truth.
The same class runs inside ``formation sim`` and inside ``python -m agents.run``, which is
what makes the distributed run reproduce the single-process one bit for bit.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
from dataclasses import dataclass

import numpy as np

from agents import separation
from agents.estimator import Estimate, Estimator, build_estimator
from agents.ocp import AgentOCP, OcpShape, SolveResult
from agents.plan_model import plan_model
from agents.reach import Reach
from common.hold import hold_for
from common.model import hover_rollout
from common.plan import Plan, aged, prior_plan
from common.scenario import Scenario


@dataclass(frozen=True)
class Decision:
    """What an agent publishes for one step."""

    control: np.ndarray
    """(2,) input (N, N m)."""
    plan: Plan
    result: SolveResult


@dataclass(frozen=True)
class Role:
    """What an agent does while ``leader`` leads: its neighbours, slot and OCP."""

    leader: str
    order: tuple[str, ...]
    """The order the agents take the formation's slots in (scenario.formation_order)."""
    neighbours: dict[str, float]
    """Neighbour id -> desired distance (m); empty for the leader."""
    offset: np.ndarray
    """Slot offset from the leader (m)."""
    ocp: AgentOCP


class AgentController:
    """Solves agent ``agent_id``'s OCP each step from its measurement and neighbours' plans.

    The role follows the leader: :meth:`set_leader` switches to the OCP of the agent's role
    under that leader (built the first time it is needed, then kept).
    """

    def __init__(
        self, scenario: Scenario, agent_id: str, warm_start: bool = True, estimator: Estimator | None = None
    ) -> None:
        """``estimator``: an instance to fly with (any :class:`~agents.estimator.Estimator`);
        default the one the scenario names, from the agent's initial state."""
        if agent_id not in scenario.agents.ids:
            raise ValueError(f"agent id {agent_id!r} is not in the scenario {list(scenario.agents.ids)}")
        self.agent = agent_id
        self.scenario = scenario
        self.horizon_steps = scenario.time.horizon_steps
        self.dt_s = scenario.time.dt_s
        self.params = scenario.vehicle.params()
        self.layout = self.params.layout
        """Where the position and the rest sit in the state (common/layout.py)."""
        # Plans are predicted with the nominal model: the agent does not know the noise.
        self.plan_model = plan_model(scenario)
        self.model = self.plan_model.linear
        self._hold = hold_for(self.params, self.dt_s)  # what the plant flies once our plan is used up
        self._reference = scenario.reference.trajectory()
        self._warm = warm_start
        self._roles: dict[str, Role] = {}
        self._others = (
            tuple(a for a in scenario.agents.ids if a != agent_id) if scenario.safety.enabled else ()
        )
        self._agent_rows = min(len(self._others), scenario.safety.nearest_others)
        """Other agents whose separation rows a solve carries (``safety.nearest_others``)."""
        self._role_under(scenario.leader, scenario.formation_order(0.0))
        for change in scenario.formation.changes:  # built now, never in flight
            self._role_under(scenario.leader, change.order)
        self._begin_flight(estimator)

    def for_seed(self, scenario: Scenario, estimator: Estimator | None = None) -> AgentController:
        """This agent's controller for a flight of ``scenario``, which differs from this
        one's only in its seed: the OCPs built here are shared (AgentOCP.for_new_flight),
        everything a flight changes is new, so it flies as one built for ``scenario``
        would (tests/unit/test_closed_loop.py), without building again.  ``estimator`` as
        for a new controller.  Raises ValueError for a scenario that differs in more."""
        if dataclasses.replace(scenario, seed=self.scenario.seed) != self.scenario:
            raise ValueError("for_seed: the scenario differs from the controller's in more than its seed")
        twin = copy.copy(self)
        twin.scenario = scenario
        twin._roles = {k: dataclasses.replace(r, ocp=r.ocp.for_new_flight()) for k, r in self._roles.items()}
        twin._begin_flight(estimator)
        return twin

    def _begin_flight(self, estimator: Estimator | None) -> None:
        """Everything a flight changes, as at its start (``estimator`` as for __init__)."""
        scenario, agent_id = self.scenario, self.agent
        start = {a: x[list(self.layout.position)] for a, x in scenario.initial_states().items()}
        reach_m = scenario.safety.reach_m if scenario.sensors.relative_range_m > 0 else 0.0
        self.reach = Reach(self._others, reach_m, start, start[agent_id])
        """The other agents followed: read near by the relative sensor (agents/reach.py)."""
        self.separation_dropped = 0
        """Others with a posed separation row left out of a solve (beyond the budget), summed."""
        self.nearest_dropped_m = float("inf")
        """The least predicted distance (m) of an other left out of a solve, over the flight."""
        self.role = self._role_under(scenario.leader, scenario.formation_order(0.0))
        self.estimator = (
            build_estimator(scenario, scenario.initial_states()[agent_id]) if estimator is None else estimator
        )
        self.estimate: Estimate | None = None
        self._applied: np.ndarray | None = None
        self._later: np.ndarray | None = None
        self._observed_step: int | None = None
        self._last_plans: dict[str, Plan] = {}
        """The latest plan seen of every other agent (a silent one is still avoided) and our own."""
        self._relative: dict[str, np.ndarray] = {}
        self.watch = self._new_watch()
        """The check of every other agent's broadcast position against the relative sensor."""
        self.new_suspects: list[str] = []
        """The agents that became suspect at the last step (for the process to report)."""

    def _new_watch(self) -> separation.NeighbourWatch:
        others = tuple(a for a in self.scenario.agents.ids if a != self.agent)
        sensor = self.scenario.relative_sensor()
        return separation.NeighbourWatch(others, self.scenario.safety, sensor, self.dt_s)

    def _role_under(self, leader: str, order: tuple[str, ...]) -> Role:
        if (leader, order) not in self._roles:
            at = next((c.at_s for c in self.scenario.formation.changes if c.order == order), 0.0)
            geometry = self.scenario.formation_geometry(leader, at)
            neighbours = {} if leader == self.agent else geometry.neighbours(self.agent)
            rows = self._agent_rows + len(self.scenario.safety.obstacles)
            shape = OcpShape(
                self.horizon_steps,
                len(neighbours),
                leader == self.agent,
                rows,
                self.scenario.solver.move_block,
            )
            ocp = AgentOCP(
                self.model,
                self.params,
                self.scenario.cost,
                shape,
                self.scenario.solver,
                tuple(neighbours.values()),
                warm_start=self._warm,
                compile_missing=not self._roles,  # the first role only: never compile in flight
                safety=self.scenario.safety,
                plan=self.plan_model,
            )
            self._roles[(leader, order)] = Role(leader, order, neighbours, geometry.offset(self.agent), ocp)
        return self._roles[(leader, order)]

    def set_leader(self, leader: str) -> None:
        """Fly under a new leader from the next step on (a handover)."""
        if leader != self.role.leader:
            self.role = self._role_under(leader, self.role.order)
            self.role.ocp.reset()  # its last solution, if any, is from another phase of the flight

    def _follow_formation(self, step: int) -> None:
        """Take the slot the formation gives this agent at ``step`` (formation.changes)."""
        order = self.scenario.formation_order(step * self.dt_s)
        if order != self.role.order:
            before = self.role.ocp
            self.role = self._role_under(self.role.leader, order)
            self.role.ocp.adopt(before)  # a cold start from the new slot's guess can fail here

    @property
    def leader(self) -> str:
        return self.role.leader

    @property
    def is_leader(self) -> bool:
        return self.role.leader == self.agent

    @property
    def neighbours(self) -> dict[str, float]:
        return self.role.neighbours

    @property
    def ocp(self) -> AgentOCP:
        return self.role.ocp

    @property
    def fast_failures(self) -> int:
        """Solves whose fast method (solver.leader_method / follower_method) failed and Ipopt
        took over, over every role flown."""
        return sum(self.fast_failure_statuses.values())

    @property
    def fast_capped(self) -> int:
        """Fast solves stopped short of convergence and flown as they were, Ipopt being too
        slow for the tick (AgentOCP.solve_problem)."""
        return sum(r.ocp.fast_capped for r in self._roles.values())

    @property
    def fast_failure_statuses(self) -> dict[str, int]:
        """Of :attr:`fast_failures`, how many by the fast method's return status."""
        total: collections.Counter[str] = collections.Counter()
        for r in self._roles.values():
            total.update(r.ocp.fast_failure_statuses)
        return dict(total)

    @property
    def plan_sources(self) -> tuple[str, ...]:
        """Agents whose plans this controller needs: its neighbours, for a follower the
        leader, and with separation every other agent it follows (:attr:`reach`)."""
        needed = list(self.neighbours)
        if not self.is_leader and self.leader not in needed:
            needed.append(self.leader)
        needed += [a for a in self.reach.followed() if a not in needed]
        return tuple(needed)

    def warm_up(self) -> None:
        """One throw-away solve from the scenario's initial states, then forget it.

        The first Ipopt call of a process costs several times a normal one; paying it before
        the mission keeps step 0 inside a real-time deadline.  ``reset`` leaves the OCP as if
        it had never solved, so the mission's numbers do not change.
        """
        x0 = self.scenario.initial_states()
        plans = {s: prior_plan(s, 0, x0[s], self.model, self.horizon_steps) for s in self.plan_sources}
        first = self.role
        for role in list(self._roles.values()):  # every phase's OCP (formation.changes) too
            self.role = role
            self._solve(0, x0[self.agent], plans)
            role.ocp.reset()
            self._last_plans.clear()
        self.role = first
        self.watch = self._new_watch()

    def observe(
        self,
        step: int,
        reading: np.ndarray,
        relative: dict[str, np.ndarray] | None = None,
        flown: bool = True,
    ) -> Estimate:
        """Estimate the state at ``step`` from the sensors' ``reading`` (m,) and the control
        applied since the last step observed (over any steps missed in between, what the
        plant flies then: the plan's later inputs, then the vehicle's hold);
        ``relative`` holds the relative sensor's (range m, bearing rad) to each other agent
        it reads at ``step`` (checked against their plans when the step is solved);
        ``flown`` False: the plant says it did not have the last control by its tick."""
        self._relative = dict(relative or {})
        self.reach.update(step, {a: float(r[0]) for a, r in self._relative.items()})
        if self._observed_step is None and step > 0:
            self.estimator.restart(reading)  # joining in flight: no prior but the reading
        gap = 1 if self._observed_step is None else step - self._observed_step
        self.estimate = self.estimator.step(
            reading, self._applied, gap, self._hold, later=self._later, flown=flown
        )
        self._observed_step = step
        return self.estimate

    @property
    def state(self) -> np.ndarray:
        """The state this agent believes it is in (6,): its last estimate."""
        if self.estimate is None:
            raise RuntimeError("observe() a reading before planning")
        return self.estimate.state

    def failed_step(self, step: int, reason: str) -> Decision:
        """What the agent does when its solve fails at ``step``: the OCP's safe control."""
        result = self.ocp.fail(self.state, reason)
        return self._decided(step, result)

    @property
    def position_sigma_m(self) -> float:
        """One standard deviation of this agent's own position estimate (m), sent with its plans."""
        return 0.0 if self.estimate is None else separation.position_sigma(self.estimate.covariance_diag)

    def prior_plan(self, step: int) -> Plan:
        """The plan announced before the first solve (own estimate propagated under hover)."""
        return prior_plan(self.agent, step, self.state, self.model, self.horizon_steps, self.position_sigma_m)

    def step(self, step: int, plans: dict[str, Plan], solve_by: float | None = None) -> Decision:
        """Solve step ``step`` from the last estimate and the latest ``plans`` of the sources,
        the answer needed by ``solve_by`` (monotonic s; AgentOCP.solve_problem).

        A source missing from ``plans`` is flown without: a missing neighbour's distance term
        is switched off, and without the leader's plan a follower holds its own course
        (its state propagated under hover is its reference).
        """
        self._follow_formation(step)
        return self._decided(step, self._solve(step, self.state, plans, self.estimate.disturbance, solve_by))

    def fly(self, step: int, result: SolveResult) -> Decision:
        """Fly and publish ``result``, a solve made elsewhere (fault injection: a rammer's,
        agents/rammer.py): the estimator is then fed the control it applied."""
        return self._decided(step, result)

    def _decided(self, step: int, result: SolveResult) -> Decision:
        self._applied = result.control
        self._later = result.inputs[1:]  # sent with the control: the plant's failsafe
        plan = Plan(self.agent, step, result.states, self.position_sigma_m)
        self._last_plans[self.agent] = plan
        return Decision(control=result.control, plan=plan, result=result)

    def _solve(
        self,
        step: int,
        x: np.ndarray,
        plans: dict[str, Plan],
        disturbance: np.ndarray | None = None,
        solve_by: float | None = None,
    ) -> SolveResult:
        """The OCP of the current role from state ``x`` (6,), planning with the estimated
        ``disturbance`` (6,) held over the horizon when the estimator has one."""
        w = None if disturbance is None else np.tile(disturbance, (self.horizon_steps, 1))
        sep = self._half_planes(step, x, plans)
        if self.is_leader:
            t = (step + np.arange(self.horizon_steps + 1)) * self.dt_s
            ref = self._reference.state(t)
            return self.ocp.solve(
                x, ref, disturbance=w, separation=sep, solve_by=solve_by, last_input=self._applied
            )
        leader_plan = plans.get(self.leader)
        if leader_plan is not None:
            reference = aged(leader_plan, step, self.model).copy()
            reference[:, list(self.layout.position)] += self.role.offset
        else:
            reference = hover_rollout(self.model, x, self.horizon_steps)
        nbr, weights = self.neighbour_tracks(step, plans)
        return self.ocp.solve(
            x,
            reference,
            nbr,
            disturbance=w,
            neighbour_weights=weights,
            separation=sep,
            solve_by=solve_by,
            last_input=self._applied,
        )

    def neighbour_tracks(self, step: int, plans: dict[str, Plan]) -> tuple[np.ndarray, np.ndarray]:
        """Where each neighbour will be over the horizon (n, N+1, dim) (m), and 1 for those
        whose distance term is flown, 0 for those left out.

        Its plan, aged; a suspect's (whose plan is not believed) or a silent one's (its plan
        more than ``separation.STALE_STEPS`` steps too old) sensed track instead, and
        without one its term is left out: a silent neighbour's plan, extended under hover
        from where it ended, is a ghost its vehicle does not fly (the plant holds it,
        common/hold.py), and a follower that keeps its distance to the ghost is led off.
        """
        rows = self.horizon_steps + 1
        nbr = np.zeros((len(self.neighbours), rows, self.layout.dim))
        weights = np.zeros(len(self.neighbours))
        suspects = self.watch.suspects
        for i, name in enumerate(self.neighbours):
            plan = plans.get(name)
            silent = plan is not None and separation.is_silent(plan.step, step)
            held = self.watch.sensed(name, step, rows) if name in suspects or silent else None
            if held is not None:
                nbr[i], weights[i] = held[0], 1.0
            elif plan is not None and not silent:
                nbr[i], weights[i] = aged(plan, step, self.model)[:, list(self.layout.position)], 1.0
        return nbr, weights

    def _half_planes(self, step: int, x: np.ndarray, plans: dict[str, Plan]) -> separation.HalfPlanes | None:
        """The separating half-planes against every other agent (None without separation):
        its latest plan (a silent agent's last one, aged, its uncertainty grown), shifted by
        the relative sensor's filtered correction; a suspect at its sensed position.  They
        are linearised about our own last plan (before the first solve: our state under
        hover).  Checks this step's relative readings first (:attr:`watch`)."""
        for a in self._others:
            if a in plans:
                self._last_plans[a] = plans[a]
        safety, rows, pos = self.scenario.safety, slice(1, self.horizon_steps + 1), list(self.layout.position)
        if not self._others and not safety.obstacles:
            return None
        own_sigma = self.position_sigma_m
        usable = self.reach.usable(step)
        predicted = {
            a: aged(p, step, self.model)
            for a in usable
            if (p := self._last_plans.get(a)) is not None and p.step <= step
        }
        stale = {a: self._aged_sigma(self._last_plans[a], step) for a in predicted}
        silent = {
            a for a in usable if a not in predicted or separation.is_silent(self._last_plans[a].step, step)
        }
        # only what an agent says now is checked: a silent one (a wreck) claims nothing
        self.new_suspects += self.watch.update(
            step,
            x[pos],
            own_sigma,
            {a: (q[0, pos], stale[a]) for a, q in predicted.items() if a not in silent},
            self._relative,
        )
        self._relative = {}
        suspects = self.watch.suspects
        others = np.zeros((len(self._others), self.horizon_steps, self.layout.dim))
        sigma = np.zeros((len(self._others), self.horizon_steps))
        known = np.zeros(len(self._others), dtype=bool)
        in_reach = set(usable)
        for i, a in enumerate(self._others):
            if a not in in_reach:
                continue  # out of reach: nothing to keep clear of
            believed = a not in suspects and a not in silent
            held = None if believed else self.watch.sensed(a, step, self.horizon_steps + 1)
            correction = self.watch.offset(a)
            if held is not None:
                others[i], sigma[i] = held[0][1:], held[1][1:]  # grown step by step
            elif a in predicted and correction is not None:
                # the relative reading measures the two estimates' error: our own cancels
                others[i] = predicted[a][rows][:, pos] + correction[0]
                sigma[i] = np.hypot(correction[1], stale[a] - self._last_plans[a].position_sigma_m)
            elif a in predicted:
                others[i] = predicted[a][rows][:, pos]
                sigma[i] = np.hypot(own_sigma, stale[a])
            else:
                continue  # never heard of, never sensed: nothing to keep clear of
            known[i] = True
        mine = self._last_plans.get(self.agent)
        own = (
            aged(mine, step, self.model)
            if mine is not None and mine.step <= step
            else hover_rollout(self.model, x, self.horizon_steps)
        )
        if safety.guard_sensed:
            self._guard_sensed(step, own[rows][:, pos], others, sigma, known)
        confidence = safety.leader_confidence_sigmas if self.is_leader else safety.confidence_sigmas
        radius = None
        if safety.right_of_way:  # the lower one carries the separation, by its own margin
            believed = [a not in suspects and a not in silent for a in self._others]
            keep_inner = [b and self._outranks(a) for a, b in zip(self._others, believed, strict=True)]
            give_way = [
                b and self._rank(a) < self._rank(self.agent)
                for a, b in zip(self._others, believed, strict=True)
            ]
            radius = np.where(keep_inner, safety.inner_m, np.inf)
            confidence = np.where(give_way, safety.yield_confidence_sigmas, confidence)
        sep = separation.half_planes(own[rows][:, pos], others, sigma, 0.0, safety, confidence, radius)
        if not known.all():
            sep = separation.HalfPlanes(
                np.where(known[:, None, None], sep.normals, 0.0),
                np.where(known[:, None], sep.bounds, separation.INACTIVE_BOUND_M),
            )
        kept = separation.nearest(sep, own[rows][:, pos], others, self._agent_rows)
        self.separation_dropped += kept.dropped
        self.nearest_dropped_m = min(self.nearest_dropped_m, kept.nearest_dropped_m)
        sep = kept.planes
        # obstacles: everyone gives way to them, tightened by its own estimate's sigma
        walls = separation.obstacle_half_planes(
            own[rows][:, pos], own_sigma, safety, safety.confidence_sigmas
        )
        return separation.stacked(sep, walls)

    def _guard_sensed(
        self, step: int, own: np.ndarray, others: np.ndarray, sigma: np.ndarray, known: np.ndarray
    ) -> None:
        """``safety.guard_sensed``: where an agent's sensed track comes closer to our own
        plan ``own`` (N, dim) than its believed prediction in ``others`` (M, N, dim), keep clear
        of the track instead, step by step (in place, with ``sigma`` (M, N)): a liar is
        avoided where it flies before it is proven one."""
        for i, a in enumerate(self._others):
            track = self.watch.sensed(a, step, self.horizon_steps + 1)
            if track is None:
                continue
            where, spread = track[0][1:], track[1][1:]
            closer = ~known[i] | (
                np.linalg.norm(where - own, axis=1) < np.linalg.norm(others[i] - own, axis=1)
            )
            others[i] = np.where(closer[:, None], where, others[i])
            sigma[i] = np.where(closer, spread, sigma[i])
            known[i] = True

    def _rank(self, agent: str) -> int:
        """``agent``'s priority for right of way, lower first: the current leader, then
        (``safety.priority = "succession"``) the succession order (``agents.ids``), or
        (``"leader"``) every follower alike."""
        if agent == self.role.leader:
            return -1
        return self.scenario.agents.ids.index(agent) if self.scenario.safety.priority == "succession" else 0

    def _outranks(self, other: str) -> bool:
        """Whether this agent has priority over ``other`` (:meth:`_rank`)."""
        return self._rank(self.agent) < self._rank(other)

    def take_new_suspects(self) -> list[str]:
        """The agents that became suspect since the last call (each reported once)."""
        found, self.new_suspects = self.new_suspects, []
        return found

    def _aged_sigma(self, plan: Plan, step: int) -> float:
        """``plan``'s position sigma grown with how much older than step k-1 it is (m)."""
        return separation.aged_sigma(
            plan.position_sigma_m, step - plan.step - 1, self.dt_s, self.scenario.safety
        )
