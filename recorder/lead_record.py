"""Who led, as the logger saw it: the claims and votes of the leadership tokens judged by
the rule of runtime/succession.py, each handover stamped with the last truth step seen."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from common import scenario as scn
from recorder.flight_log import FlightLog
from recorder.metrics import leader_at
from runtime import wire
from runtime.bus import Keys
from runtime.succession import Claim, ClaimBook, TokenJudge, log_ignored, stands
from runtime.throttle import LogThrottle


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
        self._judge = TokenJudge(
            self._book, self._lock, scenario.agents.ids, rejects.reject, lambda: self._leader, self._consider
        )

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
        return leader_at(self.handovers, self.scenario.leader, step)

    def on_leader(self, key: str, alive: bool, keys: Keys) -> None:
        """A claim to lead came (``alive``) or went: record a handover (with its term) when it
        stands by the rule of runtime/succession.py; ignore and count one that does not (each
        once).  (A claim going is no handover: the successor's claim is.)"""
        self._judge.claim_changed(keys.claim_of(key), key, alive)

    def on_vote(self, key: str, alive: bool, keys: Keys) -> None:
        """A vacancy vote came or went: a claim that came before its votes may stand now."""
        self._judge.vote_changed(keys.vote_of(key), key, alive)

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
            if first_ignored:
                log_ignored(self.log, self._throttle, claim, current)
            return False
        self.log.info("handover at step %d: %s leads (term %d)", step, claim.agent, claim.term)
        if self.flight is not None:
            event = wire.Event("handover", step, {"leader": claim.agent, "term": claim.term})
            self.flight.write_message(event, self.scenario.time.dt_s)
        return True
