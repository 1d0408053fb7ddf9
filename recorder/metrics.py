"""The paper's Table III figures, made precise (docs/protocol.md, "Metrics document"), on ground truth.

- Leader tracking RMSE: sqrt(mean_k ||Gamma_L(t_k) - Gamma_r(t_k)||^2).
- Follower formation RMSE: sqrt(mean over k and over the follower's neighbours j of
  (||Gamma_f(t_k) - Gamma_j(t_k)|| - d_fj)^2).
- Pair distance RMSE: the same, for each edge of the distance graph.
- Separation: the least centre-to-centre distance of every pair of agents (not only the
  graph's edges) over the scored samples, and the least of them all.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.configuration import flown_configuration
from common.formation import Formation
from common.scenario import Scenario
from common.timing import timing_summary


def tracking_rmse(leader_positions: np.ndarray, reference_positions: np.ndarray) -> float:
    """RMSE (m) of the leader's positions (K, 2) against the reference (K, 2)."""
    err = np.asarray(leader_positions) - np.asarray(reference_positions)
    return float(np.sqrt(np.mean(np.sum(err * err, axis=-1))))


def pair_name(a: str, b: str, order: Sequence[str]) -> str:
    """A pair's key, ``"a-b"`` with a before b in ``order`` (the scenario's agents): the same
    pair gets the same key whoever leads the formation it is an edge of."""
    first, second = sorted((a, b), key=list(order).index)
    return f"{first}-{second}"


def distance_errors(positions: dict[str, np.ndarray], formation: Formation) -> dict[str, np.ndarray]:
    """Per edge (:func:`pair_name` in ``positions``' order), ``||Gamma_a - Gamma_b|| - d_ab``
    at each sample (m), shape (K,)."""
    return {
        pair_name(e.a, e.b, list(positions)): np.linalg.norm(positions[e.a] - positions[e.b], axis=-1)
        - e.distance_m
        for e in formation.edges
    }


def pair_distance_rmse(positions: dict[str, np.ndarray], formation: Formation) -> dict[str, float]:
    """RMSE (m) of each edge's distance error."""
    return {k: float(np.sqrt(np.mean(v * v))) for k, v in distance_errors(positions, formation).items()}


def formation_rmse(
    positions: dict[str, np.ndarray], formation: Formation, followers: tuple[str, ...]
) -> dict[str, float]:
    """Per follower, RMSE (m) of its distance errors to all its neighbours over all samples."""
    errors = distance_errors(positions, formation)
    out = {}
    for f in followers:
        mine = [errors[pair_name(e.a, e.b, list(positions))] for e in formation.edges if f in (e.a, e.b)]
        stacked = np.concatenate(mine) if mine else np.zeros(1)
        out[f] = float(np.sqrt(np.mean(stacked * stacked)))
    return out


def pair_min_separation(positions: dict[str, np.ndarray]) -> dict[str, float]:
    """Per unordered pair ``"a-b"`` (a before b in ``positions``' order), the least distance
    between their positions (K, 2) over the samples (m)."""
    ids = list(positions)
    out = {}
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            d = np.linalg.norm(np.asarray(positions[a]) - np.asarray(positions[b]), axis=-1)
            d = d[np.isfinite(d)]  # a sample whose truth never arrived is not scored
            out[f"{a}-{b}"] = float(np.min(d)) if d.size else float("nan")
    return out


def metrics_document(
    *,
    scenario_name: str,
    run: str,
    dt_s: float,
    leader: str,
    followers: tuple[str, ...],
    formation: Formation,
    positions: dict[str, np.ndarray],
    reference_positions: np.ndarray,
    solve_s: dict[str, list[float]],
    deadline_misses: dict[str, int],
    rejected_messages: dict[str, int],
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The one metrics document (docs/protocol.md) every producer writes.

    ``positions`` are true positions (K, 2) per agent at the scored samples, and
    ``reference_positions`` (K, 2) Gamma_r at the same samples.
    """
    doc: dict[str, Any] = {
        "scenario": scenario_name,
        "run": run,
        "steps": int(reference_positions.shape[0]),
        "dt_s": float(dt_s),
        "leader": leader,
        "tracking_rmse_m": tracking_rmse(positions[leader], reference_positions),
        "formation_rmse_m": formation_rmse(positions, formation, followers),
        "pair_distance_rmse_m": pair_distance_rmse(positions, formation),
        **separation_figures(positions),
        "solve_ms": {a: timing_summary(s) for a, s in solve_s.items()},
        "deadline_misses": dict(deadline_misses),
        "rejected_messages": dict(rejected_messages),
    }
    if extra:
        doc.update(extra)
    return doc


def separation_figures(positions: dict[str, np.ndarray]) -> dict[str, Any]:
    """``min_separation_m`` (the least over every pair) and ``pair_min_separation_m``."""
    pairs = pair_min_separation(positions)
    return {
        "min_separation_m": float(np.nanmin(list(pairs.values()))) if pairs else float("nan"),
        "pair_min_separation_m": pairs,
    }


def obstacle_clearance(positions: dict[str, np.ndarray], scenario: Scenario) -> dict[str, float]:
    """Per agent, the least distance from its positions (K, dim) to any obstacle's surface
    (m) (negative: inside it); empty without obstacles."""
    obstacles = scenario.safety.obstacles
    if not obstacles:
        return {}
    out = {}
    for agent, pos in positions.items():
        gaps = [o.clearance_m(pos) for o in obstacles]
        every = np.concatenate(gaps)
        every = every[np.isfinite(every)]
        out[agent] = float(np.min(every)) if every.size else float("nan")
    return out


def score_scenario(
    scenario: Scenario,
    *,
    run: str,
    states: dict[str, np.ndarray],
    solve_s: dict[str, list[float]],
    deadline_misses: dict[str, int] | None = None,
    rejected_messages: dict[str, int] | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The metrics document of a flown ``scenario``.

    ``states`` are true states per agent, (K + 1, nx), rows t_0 .. t_K; the document scores
    t_1 .. t_K, the states the controllers produced (t_0 is given, not achieved).
    """
    steps = next(iter(states.values())).shape[0] - 1
    t = np.arange(1, steps + 1) * scenario.time.dt_s
    position = list(scenario.layout.position)
    clearance = obstacle_clearance({a: s[1:, position] for a, s in states.items()}, scenario)
    extra = {"configuration": flown_configuration(scenario), **(extra or {})}
    if clearance:
        extra["obstacle_clearance_m"] = clearance
    return metrics_document(
        scenario_name=scenario.name,
        run=run,
        dt_s=scenario.time.dt_s,
        leader=scenario.leader,
        followers=scenario.followers,
        formation=scenario.formation_geometry(),
        positions={a: s[1:, position] for a, s in states.items()},
        reference_positions=scenario.reference.trajectory().position(t),
        solve_s=solve_s,
        deadline_misses=deadline_misses or dict.fromkeys(scenario.agents.ids, 0),
        rejected_messages=rejected_messages or {},
        extra=extra,
    )


def score_with_handovers(
    scenario: Scenario,
    states: dict[str, np.ndarray],
    leader_at: list[str],
    excluded: dict[str, np.ndarray],
) -> dict[str, Any]:
    """Tracking and formation RMSE when the lead changed hands during the flight.

    ``leader_at[k]`` leads over sample k + 1 (states rows 1..K); an agent ``excluded`` at a
    sample (flown on the failsafe: gone) is left out of it, and so is every pair it is in:
    a pair is scored only on the steps both agents flew (``pair_steps_scored`` counts them).
    Tracking is scored on whoever led; formation on each follower's edges under the
    geometry of its leader at the time.
    """
    steps = len(leader_at)
    t = np.arange(1, steps + 1) * scenario.time.dt_s
    ref = scenario.reference.trajectory().position(t)
    pos = {a: s[1 : steps + 1][:, list(scenario.layout.position)] for a, s in states.items()}
    lead_err = [pos[lead][k] - ref[k] for k, lead in enumerate(leader_at) if not excluded[lead][k]]
    sq: dict[str, list[float]] = {a: [] for a in scenario.agents.ids}
    pairs: dict[str, list[float]] = {}
    for k, lead in enumerate(leader_at):
        for e in scenario.formation_geometry(lead).edges:
            if excluded[e.a][k] or excluded[e.b][k]:
                continue
            err = float(np.linalg.norm(pos[e.a][k] - pos[e.b][k]) - e.distance_m)
            pairs.setdefault(pair_name(e.a, e.b, scenario.agents.ids), []).append(err * err)
            for agent in (e.a, e.b):
                if agent != lead:
                    sq[agent].append(err * err)
    e2 = np.sum(np.square(lead_err), axis=1) if lead_err else np.array([np.nan])
    every_pair = {
        pair_name(e.a, e.b, scenario.agents.ids)
        for lead in set(leader_at)
        for e in scenario.formation_geometry(lead).edges
    }
    return {
        "tracking_rmse_m": float(np.sqrt(np.mean(e2))),
        "formation_rmse_m": {a: float(np.sqrt(np.mean(v))) for a, v in sq.items() if v},
        "pair_distance_rmse_m": {k: float(np.sqrt(np.mean(v))) for k, v in pairs.items()},
        "pair_steps_scored": {k: len(pairs.get(k, ())) for k in sorted(every_pair)},
    }


def leader_at(handovers: list[dict[str, Any]], first: str, step: int) -> str:
    """Who led at ``step``: ``first``, or the agent of the last of ``handovers`` ({step,
    leader, ...}, in order) at or before it."""
    leader = first
    for h in handovers:
        if h["step"] <= step:
            leader = h["leader"]
    return leader


@dataclass(frozen=True)
class FlightRecord:
    """What a logger recorded of one flight (recorder.logger.Recorder.snapshot)."""

    states: dict[str, np.ndarray]
    """Per agent, true states (K + 1, 6), rows t_0 .. t_K; NaN where no truth came."""
    failsafe: dict[str, np.ndarray]
    """Per agent, (K,) bool: the interval flown on the failsafe."""
    solve_s: dict[str, list[float]]
    """Per agent, each step's solve wall time (s), in step order."""
    fallbacks: dict[str, int]
    """Per agent, solves that failed (the safe fallback flown)."""
    end: dict[str, Any] | None
    """The plant's end event's detail; None when none came."""
    announced: int
    """Steps the plant announced flown (K without an end event)."""
    complete: int
    """Steps from 1 on with every agent's truth in (at most ``announced``)."""
    messages: dict[str, Any]
    """``messages`` and ``lost_messages`` (what senders say they sent against the record)."""
    handovers: list[dict[str, Any]]
    """{step, t_s, leader, term} of each handover, in order."""
    leader: str
    """Who led at the end."""
    suspects: dict[str, dict[str, int]]
    ignored_claims: int
    rejected: dict[str, int]
    """The logger's rejected messages, ``kind:reason`` -> count."""


def flight_metrics(scenario: Scenario, run: str, rec: FlightRecord) -> dict[str, Any]:
    """The logger's metrics document (docs/protocol.md): the scores of the ``rec.complete``
    steps fully recorded, tracking scored on whoever led and each pair on the steps both its
    agents flew (an agent on the failsafe is gone), and the record's own figures."""
    announced, done = rec.announced, rec.complete
    extra: dict[str, Any] = {
        "noise": scenario.noise.kind,
        "seed": scenario.seed,
        "steps_completed": announced,
        "steps_scored": done,
        "solver_fallbacks": dict(rec.fallbacks),
        "failsafe_steps": {a: int(f[:announced].sum()) for a, f in rec.failsafe.items()},
        "missing_truth": {a: int(np.isnan(s[1 : announced + 1, 0]).sum()) for a, s in rec.states.items()},
    }
    if rec.end is not None:
        extra["wall_s"] = rec.end.get("wall_s")
        extra["plant_rejected_messages"] = rec.end.get("rejected", {})
        extra["step_ms"] = rec.end.get("step_ms", {})
        extra["bus_overhead_ms"] = rec.end.get("bus_overhead_ms", {})
        # of the failsafe steps, those flown as hover (the agent's last plan used up)
        extra["hover_steps"] = rec.end.get("hover_steps", {})
    extra.update(rec.messages)
    extra["handovers"] = [dict(h) for h in rec.handovers]
    extra["suspects"] = {a: dict(found) for a, found in rec.suspects.items()}
    extra["ignored_leader_claims"] = rec.ignored_claims
    states = {a: s[: done + 1] for a, s in rec.states.items()}
    doc = score_scenario(
        scenario,
        run=run,
        states=states,
        solve_s=rec.solve_s,
        deadline_misses={a: int(f[:announced].sum()) for a, f in rec.failsafe.items()},
        rejected_messages=rec.rejected,
        extra=extra,
    )
    if done:
        leaders = [leader_at(rec.handovers, scenario.leader, k) for k in range(done)]
        excluded = {a: f[:done] for a, f in rec.failsafe.items()}
        doc.update(score_with_handovers(scenario, states, leaders, excluded))
    doc["leader"] = rec.leader
    return doc
