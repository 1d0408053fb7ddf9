"""What a viewer sees of one step: the swarm as a Foxglove 3D scene and its plot channels.

Pure: a step's truth, plans, estimates and solve times in, Foxglove's well-known messages
and JSON plot records out (recorder/live_view.py sends them to a live WebSocket and to the
flight log, the same bytes to both).  The paper's YZ-plane is the scene's y-z plane
(x = 0, z up), a quadrotor a flat box tilted by its roll phi about x; in space (x, y, z)
are the scene's, a quadrotor its X of two arms and four rotors, turned by its Z-Y-X Euler
angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from foxglove import messages as fm

from common.layout import Layout
from common.scenario import Scenario

FRAME = "world"
TRAIL_STEPS = 20
"""Truth positions behind each quadrotor drawn as its trail (1 s of the paper's dt)."""
BODY_M = (0.05, 0.5, 0.08)
"""The drawn body, x (depth), y (arm span), z (height) in m."""
ARM_M = (0.35, 0.03, 0.03)
"""In space: each of the two crossed arms, length, width, height (m; drawn 2.5 times the
Crazyflie's, as the plane's body is, to be seen at the formation's scale)."""
ROTOR_M = (0.14, 0.14, 0.02)
"""In space: each rotor's disc, diameter and thickness (m), at an arm's end."""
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
    """Agent -> true state (nx,) at t_s."""
    leader: str
    failsafe: frozenset[str] = frozenset()
    """Agents flown on the fail-safe over the interval before t_s."""
    departed: frozenset[str] = frozenset()
    plans: dict[str, np.ndarray] = field(default_factory=dict)
    """Agent -> its solved plan of this step, (N+1, nx)."""
    trails: dict[str, np.ndarray] = field(default_factory=dict)
    """Agent -> its last true positions up to t_s, (K, dim) in m."""
    estimates: dict[str, np.ndarray] = field(default_factory=dict)
    """Agent -> its estimated state (nx,) at t_s."""
    controls: dict[str, np.ndarray] = field(default_factory=dict)
    """Agent -> the input (nu,) applied over the interval from t_s (N, N m)."""
    solve_ms: dict[str, float] = field(default_factory=dict)


class SceneBuilder:
    """The scene and plot records of each step of ``scenario``'s flight."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.params = scenario.vehicle.params()
        self.layout: Layout = scenario.layout
        self._pos = list(self.layout.position)
        t = np.linspace(0.0, scenario.time.duration_s, REFERENCE_POINTS)
        self._reference = scenario.reference.trajectory().state(t)[:, self._pos]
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
        ref = self._reference_fn.state(np.array([t]))[0, self._pos]
        lead = view.truth.get(view.leader)
        if lead is not None:
            records["/plot/tracking"] = {
                "t_s": t,
                "error_m": float(np.linalg.norm(lead[self._pos] - ref)),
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
            records[f"/plot/control/{agent}"] = {"t_s": t, **self._control_record(u)}
        for agent, ms in view.solve_ms.items():
            records[f"/plot/solve/{agent}"] = {"t_s": t, "solve_ms": ms}
        names = [self.layout.state_names[i] for i in self._pos]
        for agent, est in view.estimates.items():
            true = view.truth.get(agent)
            if true is not None:
                records[f"/plot/estimate/{agent}"] = {
                    "t_s": t,
                    **{f"{n}_est_m": float(est[i]) for n, i in zip(names, self._pos, strict=True)},
                    **{f"{n}_true_m": float(true[i]) for n, i in zip(names, self._pos, strict=True)},
                }
        return records

    def _control_record(self, u: np.ndarray) -> dict[str, float]:
        """An input against its bounds: the plane's thrust and torque; in space the thrust,
        the three torques and each rotor's thrust against its most (N, N m)."""
        p = self.params
        if self.layout.kind == "planar":
            return {
                "thrust_n": float(u[0]),
                "torque_n_m": float(u[1]),
                "thrust_max_n": p.thrust_max_n,
                "torque_max_n_m": p.torque_max_n_m,
            }
        record = {
            f"{n}_{unit.replace(' ', '_').lower()}": float(v)
            for n, unit, v in zip(self.layout.input_names, self.layout.input_units, u, strict=True)
        }
        record |= {f"rotor{i + 1}_n": float(f) for i, f in enumerate(p.rotor_thrusts(u))}
        return record | {"rotor_max_n": p.rotor_thrust_max_n}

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
        centre = _world(x[self._pos])
        cubes, cylinders = self._body(x, centre, colour)
        state = "departed" if agent in view.departed else "fail-safe" if agent in view.failsafe else ""
        label = f"{agent}{' (leader)' if agent == view.leader else ''}{' ' + state if state else ''}"
        text = fm.TextPrimitive(
            pose=fm.Pose(position=_vector(centre + [0.0, 0.0, 0.35]), orientation=_roll(0.0)),
            billboard=True,
            font_size=14.0,
            scale_invariant=True,
            color=_color(colour),
            text=label,
        )
        lines = []
        plan = view.plans.get(agent)
        if plan is not None:
            lines.append(_strip(plan[:, self._pos], colour, 0.02))
        trail = view.trails.get(agent)
        if trail is not None and len(trail) > 1:
            lines.append(_strip(trail, (*colour[:3], 0.35), 0.03))
        return fm.SceneEntity(
            timestamp=stamp,
            frame_id=FRAME,
            id=f"quad/{agent}",
            cubes=cubes,
            cylinders=cylinders,
            texts=[text],
            lines=lines,
        )

    def _body(
        self, x: np.ndarray, centre: np.ndarray, colour: RGBA
    ) -> tuple[list[fm.CubePrimitive], list[fm.CylinderPrimitive]]:
        """The quadrotor drawn at ``centre``: the plane's flat box rolled by phi; in space
        two crossed arms and four rotors turned by the Z-Y-X Euler angles."""
        if self.layout.kind == "planar":
            body = fm.CubePrimitive(
                pose=fm.Pose(position=_vector(centre), orientation=_roll(float(x[self.layout.tilt[0]]))),
                size=fm.Vector3(x=BODY_M[0], y=BODY_M[1], z=BODY_M[2]),
                color=_color(colour),
            )
            return [body], []
        phi, theta, psi = (float(x[i]) for i in self.layout.attitude[:3])
        turn = _euler_zyx(phi, theta, psi)
        arms = []
        for angle in (math.pi / 4, -math.pi / 4):  # the X configuration
            arms.append(
                fm.CubePrimitive(
                    pose=fm.Pose(
                        position=_vector(centre), orientation=_quaternion(_compose(turn, _yaw(angle)))
                    ),
                    size=fm.Vector3(x=ARM_M[0], y=ARM_M[1], z=ARM_M[2]),
                    color=_color(colour),
                )
            )
        rotation = _matrix(turn)
        rotors = []
        for angle in np.deg2rad([45.0, 135.0, 225.0, 315.0]):
            tip = centre + rotation @ (ARM_M[0] / 2 * np.array([math.cos(angle), math.sin(angle), 0.0]))
            rotors.append(
                fm.CylinderPrimitive(
                    pose=fm.Pose(position=_vector(tip), orientation=_quaternion(turn)),
                    size=fm.Vector3(x=ROTOR_M[0], y=ROTOR_M[1], z=ROTOR_M[2]),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=_color((*colour[:3], 0.6)),
                )
            )
        return arms, rotors

    def _edges(self, view: StepView, stamp: fm.Timestamp) -> fm.SceneEntity:
        lines = []
        for (a, b), err in self._pair_errors(view).items():
            pa, pb = view.truth[a][self._pos], view.truth[b][self._pos]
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
            pa, pb = view.truth[a][self._pos], view.truth[b][self._pos]
            lines.append(_strip(np.vstack([pa, pb]), _TOO_CLOSE, 0.04))
            mid = _world((pa + pb) / 2.0)
            texts.append(
                fm.TextPrimitive(
                    pose=fm.Pose(position=_vector(mid - [0.0, 0.0, 0.12]), orientation=_roll(0.0)),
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
                d = view.truth[a][self._pos] - view.truth[b][self._pos]
                out[(a, b)] = float(np.linalg.norm(d))  # as recorder/metrics.py measures it
        return out

    def _reference_entity(self, stamp: fm.Timestamp) -> fm.SceneEntity:
        return fm.SceneEntity(
            timestamp=stamp,
            frame_id=FRAME,
            id="reference",
            lines=[_strip(self._reference, _REFERENCE, 0.01)],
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
                    d = float(np.linalg.norm(view.truth[a][self._pos] - view.truth[b][self._pos]))
                    errors[pair] = abs(d - desired)
        return errors


def _timestamp(t_s: float) -> fm.Timestamp:
    ns = max(0, round(t_s * 1e9))
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _vector(p: np.ndarray) -> fm.Vector3:
    return fm.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _roll(phi: float) -> fm.Quaternion:
    """A rotation by ``phi`` (rad) about x: the quadrotor's roll in the YZ-plane."""
    return fm.Quaternion(x=math.sin(phi / 2), y=0.0, z=0.0, w=math.cos(phi / 2))


def _yaw(psi: float) -> np.ndarray:
    """A rotation by ``psi`` (rad) about z, as (x, y, z, w)."""
    return np.array([0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2)])


def _euler_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi) (common/spatial_model.py's attitude) as a quaternion
    (x, y, z, w)."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation ``a`` then, in its frame, ``b``: the product a b of (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _quaternion(q: np.ndarray) -> fm.Quaternion:
    return fm.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix (3, 3) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _color(rgba: RGBA) -> fm.Color:
    return fm.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _world(positions: np.ndarray) -> np.ndarray:
    """Positions (..., dim) in the scene's (x, y, z) (m): the plane's (y, z) at x = 0."""
    if positions.shape[-1] == 3:
        return positions
    return np.concatenate([np.zeros((*positions.shape[:-1], 1)), positions], axis=-1)


def _strip(points: np.ndarray, colour: RGBA, thickness_m: float) -> fm.LinePrimitive:
    """A line through ``points`` (K, dim) in m: (y, z) in the plane (at x = 0), (x, y, z)
    in space."""
    world = _world(np.asarray(points, dtype=float))
    return fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineStrip,
        pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=_roll(0.0)),
        thickness=thickness_m,
        scale_invariant=False,
        points=[fm.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in world],
        color=_color(colour),
    )


def _error_colour(error_m: float) -> RGBA:
    """Green at 0, red from 0.5 m of distance error."""
    s = min(1.0, error_m / 0.5)
    return (s, 1.0 - s, 0.1, 1.0)
