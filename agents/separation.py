"""Separation from the other agents: a half-plane per horizon step and per other agent.

Each agent keeps ``safety.separation_m`` from every other agent's *predicted* position (its
broadcast plan, aged as the formation terms age it).  The constraint ``||p_k - q_k|| >= r``
is not convex; linearised about the agent's own previous plan ``o_k`` it becomes the
separating half-plane (the linear safe corridor of Park et al., the on-demand avoidance of
Luis and Schoellig)::

    n_k . p_k >= n_k . q_k + r_k,      n_k = (o_k - q_k) / ||o_k - q_k||

which is linear in the planned position, so the QP paths stay QPs.  Whatever unit ``n_k``
is, every position the half-plane admits has a projection on ``n_k`` of at least ``r_k``
from ``q_k``, so it keeps at least ``r_k`` from ``q_k`` (conservative, never optimistic).
``n_k`` is turned by ``safety.rotation_rad`` from the line between the agents, the same
way round for everyone, so that two agents meeting head on pass each other (a right-hand
rule) instead of stopping face to face.

``r_k`` is the separation tightened by ``confidence_sigmas`` standard deviations of the
two agents' combined position uncertainty (each filter's covariance; the other's travels
with its plan, and grows with the plan's age): a chance constraint on Gaussian errors.  A
step whose predicted distance is farther than ``r_k + activation_m`` is not posed (its
row becomes ``0 . p >= -1``, always met), so distant agents cost nothing.

The rows are soft in the OCP: one slack per other agent, ``s_j >= 0``, added to each of
its rows and penalised ``w (s + s^2)`` (an exact penalty), so a problem is never
infeasible.  This module is the pure numerics; agents/ocp.py poses the rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.layout import of_states
from common.scenario import SafetySpec
from common.sensors import RelativeSensor, SpatialRelativeSensor

INACTIVE_BOUND_M = -1.0
"""The bound of a row not posed: ``0 . p + s >= -1`` holds at s = 0 for every p."""
TRACK_ALPHA, TRACK_BETA = 0.4, 0.02
"""Gains of the alpha-beta filter of a neighbour's sensed track (position, velocity)."""
STALE_STEPS = 2
"""A plan this many steps older than the Jacobi scheme's k-1 marks its agent silent: it is
then avoided where the relative sensor sees it, when it does."""
COINCIDENT_M = 1e-6
"""Below this linearisation distance (m) the normal is taken along +z (any unit vector is
a valid separating direction; +z is deterministic)."""


@dataclass(frozen=True)
class HalfPlanes:
    """The separation rows of one solve: ``normals[j, k] . p_k + s_j >= bounds[j, k]``."""

    normals: np.ndarray
    """(M, N, dim) unit normals ((y, z) in the plane, (x, y, z) in space), or zeros for a
    row not posed."""
    bounds: np.ndarray
    """(M, N) right-hand sides (m)."""

    @property
    def active_rows(self) -> int:
        """How many rows are posed (not left out as far away)."""
        return int(np.count_nonzero(np.any(self.normals != 0.0, axis=-1)))


def is_silent(plan_step: int, step: int) -> bool:
    """Whether an agent whose newest plan is of ``plan_step`` is silent at ``step``: that
    plan is more than STALE_STEPS older than the Jacobi scheme's k-1 (its link is out, or
    it is gone, though its lease may still run)."""
    return step - 1 - plan_step > STALE_STEPS


def none(others: int, steps: int, dim: int = 2) -> HalfPlanes:
    """Every row left out: ``others`` agents over ``steps`` horizon steps, in ``dim``
    dimensions (2 in the plane, 3 in space)."""
    return HalfPlanes(np.zeros((others, steps, dim)), np.full((others, steps), INACTIVE_BOUND_M))


def half_planes(
    own: np.ndarray,
    others: np.ndarray,
    other_sigma_m: np.ndarray,
    own_sigma_m: float,
    safety: SafetySpec,
    confidence_sigmas: float | None = None,
    radius_m: np.ndarray | None = None,
) -> HalfPlanes:
    """The half-planes keeping ``own`` plan's positions clear of the ``others``'.

    ``own`` (N, d): the linearisation point, the agent's own previous plan (m) at the
    horizon steps 1..N (d = 2 in the plane, 3 in space); ``others`` (M, N, d): the other
    agents' predicted positions at the
    same steps (m); ``other_sigma_m`` (M,) or (M, N): each one's position standard
    deviation (m), or its deviation at each horizon step (a sensed track's grows);
    ``own_sigma_m``: the agent's own (m); ``confidence_sigmas`` the tightening, one or one
    per other agent (M,) (default ``safety.confidence_sigmas``; the leader's is
    ``safety.leader_confidence_sigmas``, a yielding agent's ``yield_confidence_sigmas``);
    ``radius_m`` (M,): where given (finite), the distance kept from that other agent
    instead of the tightened separation (right of way: ``safety.inner_m``).
    """
    own = np.asarray(own, dtype=float)
    others = np.asarray(others, dtype=float)
    m, n = others.shape[:2]
    d = own.shape[-1]
    if own.shape != (n, d) or others.shape != (m, n, d) or d not in (2, 3):
        raise ValueError(
            f"own {own.shape} and others {others.shape}: expected (N, d) and (M, N, d), d 2 or 3"
        )
    other_sigma = np.asarray(other_sigma_m, dtype=float)
    other_sigma = other_sigma[:, None] if other_sigma.ndim == 1 else other_sigma
    if other_sigma.shape not in ((m, 1), (m, n)):
        raise ValueError(f"other_sigma_m {other_sigma.shape}: expected (M,) or (M, N)")
    sigma = np.sqrt(own_sigma_m**2 + other_sigma**2)  # (M, 1) or (M, N)
    c = np.asarray(safety.confidence_sigmas if confidence_sigmas is None else confidence_sigmas, dtype=float)
    radius = safety.separation_m + (c[:, None] if c.ndim else c) * sigma
    if radius_m is not None:
        given = np.asarray(radius_m, dtype=float)[:, None]
        radius = np.where(np.isfinite(given), given, radius)
    return _planes(own, others, radius, safety)


@dataclass(frozen=True)
class Nearest:
    """The separation rows kept within a budget (:func:`nearest`)."""

    planes: HalfPlanes
    """(K, N): the kept others' rows in their order among the M, then inactive ones."""
    kept: np.ndarray
    """Which of the M others each of the first rows is (indices, ascending)."""
    dropped: int
    """Others with a posed row left out."""
    nearest_dropped_m: float
    """The least predicted distance (m) over the horizon of those left out (inf: none)."""


def nearest(planes: HalfPlanes, own: np.ndarray, others: np.ndarray, budget: int) -> Nearest:
    """The rows of at most ``budget`` of the M others: of those with a posed row, the ones
    nearest ``own`` plan (N, d) over the horizon (``others`` (M, N, d), m), kept in their
    order (a row's warm start stays with its agent while the set holds); padded to
    ``budget`` rows with inactive ones.  With M <= ``budget`` the rows are ``planes``
    itself."""
    m, n = planes.bounds.shape
    if m <= budget:
        return Nearest(planes, np.arange(m), 0, float("inf"))
    posed = np.any(planes.normals != 0.0, axis=(1, 2))
    closest = np.min(np.linalg.norm(own[None] - others, axis=-1), axis=1)  # (M,)
    key = np.where(posed, closest, np.inf)
    ranked = np.argsort(key, kind="stable")
    kept = np.sort(ranked[:budget][posed[ranked[:budget]]])
    out = posed.copy()
    out[kept] = False
    left = np.flatnonzero(out)
    pad = none(budget - kept.size, n, planes.normals.shape[-1])
    rows = HalfPlanes(
        np.concatenate([planes.normals[kept], pad.normals]), np.concatenate([planes.bounds[kept], pad.bounds])
    )
    return Nearest(rows, kept, int(left.size), float(closest[left].min()) if left.size else float("inf"))


def obstacle_half_planes(
    own: np.ndarray, own_sigma_m: float, safety: SafetySpec, confidence_sigmas: float
) -> HalfPlanes:
    """The half-planes keeping ``own`` plan's positions (N, d) clear of every obstacle of
    ``safety``: its radius plus ``obstacle_clearance_m`` plus ``confidence_sigmas`` of our own
    position sigma (m) (the obstacle is where the map says; we are only where our filter says).
    In the plane an obstacle is a disc about (y, z); in space a sphere about (x, y, z), or a
    vertical cylinder about the line through (x, y), kept clear of at each step from its
    axis's point at the plan's own height (a horizontal normal)."""
    own = np.asarray(own, dtype=float)
    n, d = own.shape
    if not safety.obstacles:
        return none(0, n, d)
    others = np.stack([o.centres(own) for o in safety.obstacles])  # (M, N, d)
    radius = np.array([o.radius_m for o in safety.obstacles])
    return _planes(
        own, others, radius + safety.obstacle_clearance_m + confidence_sigmas * own_sigma_m, safety
    )


def stacked(*planes: HalfPlanes) -> HalfPlanes:
    """Several sets of rows as one, in order (the agents', then the obstacles')."""
    return HalfPlanes(
        np.concatenate([p.normals for p in planes], axis=0),
        np.concatenate([p.bounds for p in planes], axis=0),
    )


def _planes(own: np.ndarray, others: np.ndarray, radius_m: np.ndarray, safety: SafetySpec) -> HalfPlanes:
    """Rows keeping ``own`` (N, d) at least ``radius_m[j]`` (per step where (M, N)) from
    ``others[j]`` (M, N, d), by ``safety``'s activation and, in the plane, its turn."""
    return half_spaces(own, others, radius_m, safety.activation_m, safety.rotation_rad)


def half_spaces(
    own: np.ndarray, others: np.ndarray, radius_m: np.ndarray, activation_m: float, rotation_rad: float = 0.0
) -> HalfPlanes:
    """The separating half-spaces in the plane (d = 2) or in space (d = 3): rows keeping
    ``own`` (N, d) at least ``radius_m[j]`` (per step where (M, N)) from ``others[j]``
    (M, N, d), posed where the predicted distance is within the radius plus
    ``activation_m``; normals (M, N, d), along the last axis (up) where the two coincide,
    in the plane each turned counter-clockwise by ``rotation_rad`` (a right-hand rule; in
    space it must be 0)."""
    own, others = np.asarray(own, dtype=float), np.asarray(others, dtype=float)
    radius = np.asarray(radius_m, dtype=float)
    radius = radius[:, None] if radius.ndim == 1 else radius  # (M, 1) or (M, N)
    rel = own[None] - others  # (M, N, d)
    dist = np.linalg.norm(rel, axis=-1)  # (M, N)
    up = np.zeros(rel.shape[-1])
    up[-1] = 1.0
    normals = np.where(dist[..., None] > COINCIDENT_M, rel / np.maximum(dist, COINCIDENT_M)[..., None], up)
    if rel.shape[-1] == 2:
        c, s = np.cos(rotation_rad), np.sin(rotation_rad)
        normals = normals @ np.array([[c, s], [-s, c]])
    elif rotation_rad:
        raise ValueError("rotation_rad: the normals are turned in the plane only")
    bounds = np.sum(normals * others, axis=-1) + radius
    posed = dist <= radius + activation_m
    return HalfPlanes(
        normals=np.where(posed[..., None], normals, 0.0), bounds=np.where(posed, bounds, INACTIVE_BOUND_M)
    )


def position_sigma(covariance_diag: np.ndarray) -> float:
    """One standard deviation of a position estimate (m) from a state covariance diagonal
    (nx,): the largest of its position axes' (y's and z's in the plane, x's, y's and z's in
    space), so the disc or ball covers the ellipsoid's long axis."""
    c = np.asarray(covariance_diag, dtype=float)
    return float(np.sqrt(max(*c[list(of_states(c.size).position)], 0.0)))


def aged_sigma(sigma_m: float, age_steps: int, dt_s: float, safety: SafetySpec) -> float:
    """A plan's position uncertainty once it is ``age_steps`` old (m): silent agents are
    avoided ever more widely."""
    grown = sigma_m + safety.silent_growth_m_s * max(age_steps, 0) * dt_s
    return float(min(grown, max(sigma_m, safety.silent_sigma_max_m)))


@dataclass
class _Watched:
    """What the relative sensor has told one agent about one other."""

    offset: np.ndarray | None = None
    """Filtered (sensed - broadcast) position at row 0 (m), (dim,)."""
    failures: int = 0
    """Consecutive readings that failed the gate."""
    suspect_since: int | None = None
    sensed: np.ndarray | None = None
    """The last sensed position (m), (dim,), and its step and one-axis sigma (m)."""
    sensed_step: int = -1
    sensed_sigma_m: float = 0.0
    velocity: np.ndarray | None = None
    """The sensed track's velocity (m/s), (dim,): an alpha-beta filter of the sensed positions."""


class NeighbourWatch:
    """Checks each other agent's broadcast position against the relative sensor.

    Per reading: the sensed position ``s`` (own estimate plus range and bearing) against the
    broadcast one ``q`` (its plan's row 0 for this step): ``nu = s - q`` with covariance
    ``(sigma_rel^2 + sigma_own^2 + sigma_other^2) I``; a chi-square (2 dof in the plane, 3
    in space) above the ``gate_probability`` quantile fails.  ``suspect_after`` consecutive failures make the
    other suspect for the rest of the flight.  An honest other's plan is shifted by the
    filtered ``nu`` (the two estimates' error, which the plans alone cannot see); a suspect is
    held at its sensed position instead.
    """

    def __init__(
        self,
        others: tuple[str, ...],
        safety: SafetySpec,
        sensor: RelativeSensor | SpatialRelativeSensor,
        dt_s: float,
    ) -> None:
        self.safety = safety
        self.sensor = sensor
        self.dt_s = dt_s
        self.gate = chi_square_quantile(safety.gate_probability, sensor.dim)
        self._watched = {a: _Watched() for a in others}

    @property
    def suspects(self) -> dict[str, int]:
        """Suspect agents and the step each became one."""
        return {a: w.suspect_since for a, w in self._watched.items() if w.suspect_since is not None}

    def update(
        self,
        step: int,
        own: np.ndarray,
        own_sigma_m: float,
        broadcast: dict[str, tuple[np.ndarray, float]],
        readings: dict[str, np.ndarray],
    ) -> list[str]:
        """Check this step's ``readings`` (other -> (range, bearing)) from our estimated
        position ``own`` (dim,) against each other's ``broadcast`` (other -> (position (dim,),
        sigma m)); the agents that became suspect at this step."""
        newly = []
        for other, reading in readings.items():
            w = self._watched.get(other)
            if w is None:
                continue
            sensed = self.sensor.position(own, reading)
            self._track(w, sensed, step)
            w.sensed_sigma_m = self.sensor.position_sigma(float(reading[0]))
            if other not in broadcast:
                continue
            q, sigma = broadcast[other]
            nu = sensed - q
            variance = w.sensed_sigma_m**2 + own_sigma_m**2 + sigma**2
            if float(nu @ nu) > self.gate * max(variance, 1e-12):
                w.failures += 1
            else:
                w.failures = 0
            if w.suspect_since is None and w.failures >= self.safety.suspect_after:
                w.suspect_since = step
                newly.append(other)
            gain = self.safety.relative_gain
            w.offset = nu.copy() if w.offset is None else w.offset + gain * (nu - w.offset)
        return newly

    def _track(self, w: _Watched, sensed: np.ndarray, step: int) -> None:
        """Fold a sensed position into the other's alpha-beta track."""
        if w.sensed is None or w.velocity is None:
            w.sensed, w.velocity = sensed, np.zeros(sensed.size)
        else:
            elapsed = max(step - w.sensed_step, 1) * self.dt_s
            predicted = w.sensed + w.velocity * elapsed
            residual = sensed - predicted
            w.sensed = predicted + TRACK_ALPHA * residual
            w.velocity = w.velocity + (TRACK_BETA / elapsed) * residual
        w.sensed_step = step

    def offset(self, other: str) -> tuple[np.ndarray, float] | None:
        """The filtered correction of ``other``'s plan (m, (dim,)) and its one-axis sigma (m),
        or None without a reading yet."""
        w = self._watched.get(other)
        if w is None or w.offset is None:
            return None
        gain = self.safety.relative_gain
        return w.offset, w.sensed_sigma_m * float(np.sqrt(gain / (2.0 - gain)))

    def sensed(self, other: str, step: int, rows: int) -> tuple[np.ndarray, float] | None:
        """Where the sensed track puts ``other`` at steps ``step`` .. ``step + rows - 1``
        (m, (rows, dim)): its filtered position carried on at its filtered velocity, and its
        sigma at each of those steps (m, (rows,)): grown with the last reading's age
        (``safety.silent_growth_m_s``), then by ``safety.track_growth_m_s`` per second
        ahead (the farther ahead, the less a track that may turn is known), up to
        ``silent_sigma_max_m``; None when never sensed."""
        w = self._watched.get(other)
        if w is None or w.sensed is None or w.velocity is None:
            return None
        age = step - w.sensed_step
        ahead = (age + np.arange(rows)) * self.dt_s
        track = w.sensed[None] + ahead[:, None] * w.velocity[None]
        safety = self.safety
        sigma = aged_sigma(w.sensed_sigma_m, age, self.dt_s, safety)
        grown = sigma + safety.track_growth_m_s * np.arange(rows) * self.dt_s
        return track, np.minimum(grown, max(sigma, safety.silent_sigma_max_m))


def chi_square_quantile(probability: float, dof: int) -> float:
    """The ``probability`` quantile of the chi-square distribution of ``dof`` (2 or 3)
    degrees of freedom: in closed form for 2, ``-2 ln(1 - p)``; for 3 by bisection of its
    CDF ``erf(sqrt(x / 2)) - sqrt(2 x / pi) exp(-x / 2)`` (to 1e-12 of x)."""
    if dof == 2:
        return float(-2.0 * np.log(1.0 - probability))
    if dof != 3:
        raise ValueError(f"dof: 2 or 3, got {dof}")
    lo, hi = 0.0, 200.0
    while hi - lo > 1e-12 * hi:
        mid = 0.5 * (lo + hi)
        cdf = math.erf(math.sqrt(mid / 2)) - math.sqrt(2 * mid / math.pi) * math.exp(-mid / 2)
        lo, hi = (mid, hi) if cdf < probability else (lo, mid)
    return 0.5 * (lo + hi)
