"""What a viewer sees of one step: the swarm as a Foxglove 3D scene and its plot channels.

Pure: a step's truth, plans, estimates and solve times in, Foxglove's well-known messages
and JSON plot records out (recorder/live_view.py sends them to a live WebSocket and to the
flight log, the same bytes to both).  The paper's YZ-plane is the scene's y-z plane
(x = 0, z up); a quadrotor is a flat box tilted by its roll phi about x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from foxglove import messages as fm

from common.model import PHI, POSITION
from common.scenario import Scenario

FRAME = "world"
TRAIL_STEPS = 20
"""Truth positions behind each quadrotor drawn as its trail (1 s of the paper's dt)."""
BODY_M = (0.05, 0.5, 0.08)
"""The drawn body, x (depth), y (arm span), z (height) in m."""
REFERENCE_POINTS = 100
REFERENCE_EVERY = 20
"""Steps between two drawings of the whole reference curve (it does not move; a viewer
that connects late has it within a second of simulated time)."""

RGBA = tuple[float, float, float, float]
_LEADER: RGBA = (0.95, 0.7, 0.1, 1.0)
_FOLLOWER: RGBA = (0.2, 0.5, 0.95, 1.0)
_FAILSAFE: RGBA = (0.9, 0.1, 0.1, 1.0)
_DEPARTED: RGBA = (0.5, 0.5, 0.5, 0.5)
_REFERENCE: RGBA = (0.3, 0.3, 0.3, 0.8)
_TOO_CLOSE: RGBA = (0.9, 0.1, 0.8, 1.0)
"""A pair closer than the safety distance (magenta: apart from the fail-safe red)."""


@dataclass(frozen=True)
class StepView:
    """What is known of one step (SI units, common.model's state order)."""

    step: int
    t_s: float
    truth: dict[str, np.ndarray]
    """Agent -> true state (6,) at t_s."""
    leader: str
    failsafe: frozenset[str] = frozenset()
    """Agents flown on the fail-safe over the interval before t_s."""
    departed: frozenset[str] = frozenset()
    plans: dict[str, np.ndarray] = field(default_factory=dict)
    """Agent -> its solved plan of this step, (N+1, 6)."""
    trails: dict[str, np.ndarray] = field(default_factory=dict)
    """Agent -> its last true positions up to t_s, (K, 2) in m."""
    estimates: dict[str, np.ndarray] = field(default_factory=dict)
    """Agent -> its estimated state (6,) at t_s."""
    controls: dict[str, np.ndarray] = field(default_factory=dict)
    """Agent -> the input (2,) applied over the interval from t_s (N, N m)."""
    solve_ms: dict[str, float] = field(default_factory=dict)


class SceneBuilder:
    """The scene and plot records of each step of ``scenario``'s flight."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.params = scenario.vehicle.params()
        t = np.linspace(0.0, scenario.time.duration_s, REFERENCE_POINTS)
        self._reference = scenario.reference.trajectory().state(t)[:, list(POSITION)]
        self._reference_fn = scenario.reference.trajectory()

    def scene(self, view: StepView) -> fm.SceneUpdate:
        """Every agent's body, label, plan and trail, the formation's edges, and every
        REFERENCE_EVERY steps the reference (an entity stays until replaced)."""
        stamp = _timestamp(view.t_s)
        entities = [self._reference_entity(stamp)] if view.step % REFERENCE_EVERY == 0 else []
        for agent, x in view.truth.items():
            entities.append(self._quad(agent, x, view, stamp))
        entities.append(self._edges(view, stamp))
        entities.append(self._too_close(view, stamp))
        return fm.SceneUpdate(entities=entities)

    def plots(self, view: StepView) -> dict[str, dict]:
        """Topic -> JSON record: tracking error, pair distance errors, controls against their
        bounds, solve times, estimates against the truth."""
        t = view.t_s
        records: dict[str, dict] = {}
        ref = self._reference_fn.state(np.array([t]))[0, list(POSITION)]
        lead = view.truth.get(view.leader)
        if lead is not None:
            records["/plot/tracking"] = {
                "t_s": t,
                "error_m": float(np.linalg.norm(lead[list(POSITION)] - ref)),
            }
        pairs = {f"{a}-{b}": err for (a, b), err in self._pair_errors(view).items()}
        records["/plot/pairs"] = {"t_s": t, **pairs}
        distances = {f"{a}-{b}": d for (a, b), d in self._separations(view).items()}
        records["/plot/separation"] = {
            "t_s": t,
            **distances,
            "min_m": min(distances.values(), default=float("nan")),
            "limit_m": self.scenario.safety.separation_m,
        }
        for agent, u in view.controls.items():
            records[f"/plot/control/{agent}"] = {
                "t_s": t,
                "thrust_n": float(u[0]),
                "torque_n_m": float(u[1]),
                "thrust_max_n": self.params.thrust_max_n,
                "torque_max_n_m": self.params.torque_max_n_m,
            }
        for agent, ms in view.solve_ms.items():
            records[f"/plot/solve/{agent}"] = {"t_s": t, "solve_ms": ms}
        for agent, est in view.estimates.items():
            true = view.truth.get(agent)
            if true is not None:
                records[f"/plot/estimate/{agent}"] = {
                    "t_s": t,
                    "y_est_m": float(est[POSITION[0]]),
                    "z_est_m": float(est[POSITION[1]]),
                    "y_true_m": float(true[POSITION[0]]),
                    "z_true_m": float(true[POSITION[1]]),
                }
        return records

    # -- entities -------------------------------------------------------------------------
    def _quad(self, agent: str, x: np.ndarray, view: StepView, stamp: fm.Timestamp) -> fm.SceneEntity:
        colour = (
            _DEPARTED
            if agent in view.departed
            else _FAILSAFE
            if agent in view.failsafe
            else _LEADER
            if agent == view.leader
            else _FOLLOWER
        )
        y, z = (float(x[i]) for i in POSITION)
        phi = float(x[PHI])
        body = fm.CubePrimitive(
            pose=fm.Pose(position=_point(y, z), orientation=_roll(phi)),
            size=fm.Vector3(x=BODY_M[0], y=BODY_M[1], z=BODY_M[2]),
            color=_color(colour),
        )
        state = "departed" if agent in view.departed else "fail-safe" if agent in view.failsafe else ""
        label = f"{agent}{' (leader)' if agent == view.leader else ''}{' ' + state if state else ''}"
        text = fm.TextPrimitive(
            pose=fm.Pose(position=_point(y, z + 0.35), orientation=_roll(0.0)),
            billboard=True,
            font_size=14.0,
            scale_invariant=True,
            color=_color(colour),
            text=label,
        )
        lines = []
        plan = view.plans.get(agent)
        if plan is not None:
            lines.append(_strip(plan[:, list(POSITION)], colour, 0.02))
        trail = view.trails.get(agent)
        if trail is not None and len(trail) > 1:
            lines.append(_strip(trail, (*colour[:3], 0.35), 0.03))
        return fm.SceneEntity(
            timestamp=stamp, frame_id=FRAME, id=f"quad/{agent}", cubes=[body], texts=[text], lines=lines
        )

    def _edges(self, view: StepView, stamp: fm.Timestamp) -> fm.SceneEntity:
        lines = []
        for (a, b), err in self._pair_errors(view).items():
            pa, pb = view.truth[a][list(POSITION)], view.truth[b][list(POSITION)]
            lines.append(_strip(np.vstack([pa, pb]), _error_colour(err), 0.015))
        return fm.SceneEntity(timestamp=stamp, frame_id=FRAME, id="formation", lines=lines)

    def _too_close(self, view: StepView, stamp: fm.Timestamp) -> fm.SceneEntity:
        """Every pair closer than ``safety.separation_m``: a thick line between them,
        labelled with its distance (an empty entity when none is)."""
        limit = self.scenario.safety.separation_m
        lines, texts = [], []
        for (a, b), d in self._separations(view).items():
            if d >= limit:
                continue
            pa, pb = view.truth[a][list(POSITION)], view.truth[b][list(POSITION)]
            lines.append(_strip(np.vstack([pa, pb]), _TOO_CLOSE, 0.04))
            mid = (pa + pb) / 2.0
            texts.append(
                fm.TextPrimitive(
                    pose=fm.Pose(
                        position=_point(float(mid[0]), float(mid[1]) - 0.12), orientation=_roll(0.0)
                    ),
                    billboard=True,
                    font_size=13.0,
                    scale_invariant=True,
                    color=_color(_TOO_CLOSE),
                    text=f"{a}-{b} {d:.2f} m < {limit:.2f} m",
                )
            )
        return fm.SceneEntity(timestamp=stamp, frame_id=FRAME, id="too_close", lines=lines, texts=texts)

    def _separations(self, view: StepView) -> dict[tuple[str, str], float]:
        """Every pair of agents (in the scenario's order) -> their true distance (m)."""
        ids = [a for a in self.scenario.agents.ids if a in view.truth]
        out = {}
        for i, a in enumerate(ids):
            for b in ids[i + 1 :]:
                d = view.truth[a][list(POSITION)] - view.truth[b][list(POSITION)]
                out[(a, b)] = float(np.hypot(d[0], d[1]))
        return out

    def _reference_entity(self, stamp: fm.Timestamp) -> fm.SceneEntity:
        return fm.SceneEntity(
            timestamp=stamp, frame_id=FRAME, id="reference", lines=[_strip(self._reference, _REFERENCE, 0.01)]
        )

    def _pair_errors(self, view: StepView) -> dict[tuple[str, str], float]:
        """Each formation pair under the current leader -> |distance - desired| (m)."""
        geometry = self.scenario.formation_geometry(view.leader)
        order = {a: i for i, a in enumerate(self.scenario.agents.ids)}
        errors = {}
        for a in view.truth:
            if a == view.leader:
                continue
            for b, desired in geometry.neighbours(a).items():
                pair = (a, b) if order[a] < order[b] else (b, a)  # named in the scenario's order
                if b in view.truth and pair not in errors:
                    d = float(np.linalg.norm(view.truth[a][list(POSITION)] - view.truth[b][list(POSITION)]))
                    errors[pair] = abs(d - desired)
        return errors


def _timestamp(t_s: float) -> fm.Timestamp:
    ns = max(0, round(t_s * 1e9))
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _point(y: float, z: float) -> fm.Vector3:
    return fm.Vector3(x=0.0, y=y, z=z)


def _roll(phi: float) -> fm.Quaternion:
    """A rotation by ``phi`` (rad) about x: the quadrotor's roll in the YZ-plane."""
    return fm.Quaternion(x=math.sin(phi / 2), y=0.0, z=0.0, w=math.cos(phi / 2))


def _color(rgba: RGBA) -> fm.Color:
    return fm.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _strip(points: np.ndarray, colour: RGBA, thickness_m: float) -> fm.LinePrimitive:
    """A line through ``points`` (K, 2) of (y, z) in m."""
    return fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineStrip,
        pose=fm.Pose(position=_point(0.0, 0.0), orientation=_roll(0.0)),
        thickness=thickness_m,
        scale_invariant=False,
        points=[fm.Point3(x=0.0, y=float(p[0]), z=float(p[1])) for p in points],
        color=_color(colour),
    )


def _error_colour(error_m: float) -> RGBA:
    """Green at 0, red from 0.5 m of distance error."""
    s = min(1.0, error_m / 0.5)
    return (s, 1.0 - s, 0.1, 1.0)
