"""Who led, as the logger saw it: the claims and votes of the leadership tokens judged by
the rule of common/succession.py, each handover stamped with the last truth step seen."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from common import scenario as scn
from common import wire
from common.bus import Keys
from common.succession import Claim, ClaimBook, screened, stands
from common.throttle import LogThrottle, held_note
from recorder.flight_log import FlightLog


class LeadRecord:
    """The handovers of one flight, fed by the leadership tokens' mirrors (Zenoh's threads).

    ``step_now()``: the last truth step seen (a handover's stamp); ``alive()``: who is
    alive, to check a claim's quorum against; ``ended()``: after the end no claim is taken.
    """

    def __init__(
        self,
        scenario: scn.Scenario,
        log: logging.Logger,
        rejects: wire.RejectCounter,
        *,
        step_now: Callable[[], int],
        alive: Callable[[], frozenset[str]],
        ended: Callable[[], bool],
        flight: FlightLog | None = None,
    ) -> None:
        self.scenario = scenario
        self.log = log
        self.rejects = rejects
        self.flight = flight
        self._step_now, self._alive, self._ended = step_now, alive, ended
        self._lock = threading.Lock()
        self._leader = Claim(0, scenario.leader)
        self._handovers: list[dict[str, Any]] = []
        self._book = ClaimBook(scenario.succession())
        self._throttle = LogThrottle()
        self.ignored_claims = 0
        """Claims that did not stand by the rule, each counted once."""

    @property
    def handovers(self) -> list[dict[str, Any]]:
        """{step, t_s, leader, term} of every handover so far, in order."""
        with self._lock:
            return [dict(h) for h in self._handovers]

    @property
    def leader(self) -> Claim:
        with self._lock:
            return self._leader

    def term(self) -> int:
        """The term of the leader held now (what the mirrors ask about)."""
        return self.leader.term

    def leader_at(self, step: int) -> str:
        """Who led at ``step``: the last handover at or before it."""
        leader = self.scenario.leader
        for h in self.handovers:
            if h["step"] <= step:
                leader = h["leader"]
        return leader

    def on_leader(self, key: str, alive: bool, keys: Keys) -> None:
        """A claim to lead came (``alive``) or went: record a handover (with its term) when it
        stands by the rule of common/succession.py; ignore and count one that does not (each
        once).  (A claim going is no handover: the successor's claim is.)"""
        agents, reject = self.scenario.agents.ids, self.rejects.reject
        claim = screened(keys.claim_of(key), key, alive, agents, reject, "leader")
        if claim is None:
            return
        with self._lock:
            consider = self._book.claim_changed(claim, alive)
        if consider:
            self._consider(claim)

    def on_vote(self, key: str, alive: bool, keys: Keys) -> None:
        """A vacancy vote came or went: a claim that came before its votes may stand now."""
        vote = screened(keys.vote_of(key), key, alive, self.scenario.agents.ids, self.rejects.reject, "vote")
        if vote is None:
            return
        with self._lock:
            waiting = self._book.vote_changed(vote, alive, self._leader)
        for claim in waiting:
            if self._consider(claim):
                break

    def _consider(self, claim: Claim) -> bool:
        alive = self._alive()
        with self._lock:
            if claim == self._leader or claim not in self._book.live:
                return claim == self._leader
            succession = self.scenario.succession()
            taken = not self._ended() and stands(claim, self._leader, succession, alive, self._book.votes)
            first_ignored = not taken and self._book.ignore(claim)
            if taken:
                self._leader = claim
                step = self._step_now()
                record = {"step": step, "t_s": step * self.scenario.time.dt_s, "leader": claim.agent}
                self._handovers.append(record | {"term": claim.term})
            elif first_ignored:
                self.ignored_claims += 1
            current = self._leader
        if not taken:
            if first_ignored and (held := self._throttle.due(claim.agent)) is not None:
                self.log.warning(
                    "ignoring %s's claim to lead (term %d): %s leads (term %d)%s",
                    claim.agent,
                    claim.term,
                    current.agent,
                    current.term,
                    held_note(held),
                )
            return False
        self.log.info("handover at step %d: %s leads (term %d)", step, claim.agent, claim.term)
        if self.flight is not None:
            event = wire.Event("handover", step, {"leader": claim.agent, "term": claim.term})
            self.flight.write_message(event, self.scenario.time.dt_s)
        return True
