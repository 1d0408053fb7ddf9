"""One agent's OCP transcribed once into what every solver takes: decision variables,
parameters, cost and constraint rows as CasADi expressions, with their bounds.

The description (a frozen :class:`Transcription`) is built from the scenario's parts in
named pieces, its cost (:func:`cost`), its soft rows (:func:`roll_rows`,
:func:`separation_rows`, :func:`stop_rows`) and its bounds, then handed to the solvers
(agents/ocp.py builds Ipopt and the fast method on it), as acados hands an ``AcadosOcp``
description to its solver.  Layout of the decision vector ``x`` and the rows ``g``::

    x = [X (nx, N+1) | V (nu, moves) | s_roll (T N) | s_sep (M) | s_stop (S)]
    g = [dynamics (nx (N+1)) | tilt (2 T N) | separation (M N) | stop box (2 S)]

(nx, nu from the vehicle's layout, common/layout.py; T its tilt angles, S its stop states:
in the plane 6, 2, 1 and 4)
    p = [x0 | ref | nbr | w | nbw | sepn | sepb | u_last]

each soft part present only when the scenario asks for it (its size 0 otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from agents import cost_terms as terms
from agents import problem
from agents.plan_model import PlanModel
from agents.terminal import stoppable_limits, terminal_weight
from common.layout import Layout
from common.model import DiscreteModel
from common.scenario import CostSpec, SafetySpec
from common.vehicle import Vehicle


@dataclass(frozen=True)
class Parameters:
    """The problem's parameter symbols, written per solve (agents/ocp.py ``solve``)."""

    x0: ca.SX
    """The measured state (nx,)."""
    ref: ca.SX
    """The reference (or slot) states (nx, N+1)."""
    nbr: ca.SX
    """The neighbours' predicted positions (dim n, N+1) (m)."""
    w: ca.SX
    """A disturbance preview (nx, N)."""
    nbw: ca.SX
    """1 per neighbour whose plan is known, 0 to drop its distance term (n,)."""
    sepn: ca.SX
    """The separating half-spaces' normals (dim, M N): column j N + k is row (j, k + 1)'s."""
    sepb: ca.SX
    """Their bounds (M N,) (m)."""

    @staticmethod
    def symbols(n: int, n_neighbours: int, n_others: int, layout: Layout) -> Parameters:
        nx, dim = layout.nx, layout.dim
        return Parameters(
            ca.SX.sym("x0", nx),
            ca.SX.sym("ref", nx, n + 1),
            ca.SX.sym("nbr", dim * n_neighbours, n + 1),
            ca.SX.sym("w", nx, n),
            ca.SX.sym("nbw", n_neighbours),
            ca.SX.sym("sepn", dim, n_others * n),
            ca.SX.sym("sepb", n_others * n),
        )


@dataclass(frozen=True)
class Cost:
    """The objective and its split for the fast methods."""

    value: ca.SX
    """The whole objective."""
    quadratic: ca.SX
    """Its part with a constant Hessian (every term but the distances and least squares)."""
    residuals: list[ca.SX]
    """The rest as least squares (``value == quadratic + sumsqr(residuals)`` when
    ``forms`` has no ``"general"``)."""
    forms: frozenset[str]
    """The forms of the terms from outside (agents/problem.py ``form``)."""


@dataclass(frozen=True)
class SoftRows:
    """Constraint rows softened by a slack ``s >= 0`` penalised exactly in the cost."""

    slack: ca.SX
    rows: list[ca.SX]
    lower: np.ndarray
    upper: np.ndarray
    penalty: ca.SX | float = 0.0
    """The slack's penalty, added to the cost (and to its quadratic split)."""
    quadratic_penalty: bool = True
    """Whether the penalty joins the quadratic split (the roll bound's does not)."""

    @property
    def size(self) -> int:
        return int(self.slack.numel())


@dataclass(frozen=True)
class Transcription:
    """The OCP as its solvers see it, built once: only its parameters change per solve."""

    problem: dict[str, ca.SX]
    """CasADi's ``x``, ``p``, ``f``, ``g``."""
    least_squares: dict[str, ca.SX] | None
    """``f`` split as ``quadratic + sumsqr(residuals)`` (without the roll bound's slack, with
    the separation's); None when a term from outside has no such form."""
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    n_dyn: int
    """State variables (and dynamics rows), first in ``x`` and ``g``."""
    n_roll: int
    """The roll bound's slacks (one per interval, or 0)."""
    n_sep: int
    """The separation's slacks (one per other agent)."""
    n_stop: int
    """The stoppable terminal box's slacks (4, or 0)."""
    terminal_weight: np.ndarray = field(repr=False)
    """P (nx, nx) of the terminal cost (agents/terminal.py)."""
    stop_limits: np.ndarray | None = None
    """The stoppable box's half-widths on the layout's ``stop`` states (in the plane vy m/s,
    vz m/s, phi rad, phi' rad/s), or None."""
    quadratic: bool = False
    """Whether the problem is a QP with linear rows (Ipopt then takes its Hessian as constant)."""

    @property
    def n_dec(self) -> int:
        return int(self.problem["x"].numel())

    @property
    def n_g(self) -> int:
        return int(self.problem["g"].numel())


def cost(
    traj: problem.Trajectory,
    par: Parameters,
    spec: CostSpec,
    leader: bool,
    distances_m: np.ndarray,
    weight: np.ndarray,
    params: Vehicle,
    method: str,
    dt_s: float,
) -> Cost:
    """The paper's running and terminal costs (agents/ocp.py's module docstring), the
    neighbour distances as least squares and the scenario's own terms (``cost.terms``)."""
    x, v, u = traj.x, traj.v, traj.u
    n, layout = traj.n, params.layout
    j = terms.control(u, params.hover_input, spec.r_diag, dt_s)
    attitude = x[list(layout.attitude), 1:]
    if spec.attitude_about == "reference":
        attitude = attitude - par.ref[list(layout.attitude), 1:]
    j += terms.attitude(attitude, spec.attitude_diag, dt_s)
    pos = x[list(layout.position), 1:]
    pos_ref = par.ref[list(layout.position), 1:]
    if leader:
        j += terms.tracking(pos, pos_ref, spec.q_diag, dt_s)
    else:
        j += terms.slot(pos, pos_ref, spec.slot_weight, dt_s)
    j_quadratic = j
    residuals = []
    dim = layout.dim
    for i, d in enumerate(distances_m):
        other, beta = par.nbr[dim * i : dim * (i + 1), 1:], spec.beta * par.nbw[i]
        j += terms.distance(pos, other, d, beta, dt_s)
        residuals.append(terms.distance_residuals(pos, other, d, beta, dt_s))
    terminal = terms.terminal(x[:, n], par.ref[:, n], weight)
    j += terminal
    j_quadratic += terminal
    forms = set()
    for term in problem.extra_terms(spec.terms, leader, traj, par.ref, dt_s):
        j += term.value.value
        kind = problem.form(term, ca.veccat(x, v), v, method)
        forms.add(kind)
        if kind == "quadratic":
            j_quadratic += term.value.value
        elif kind == "least_squares":
            residuals.append(term.value.residuals)
    return Cost(j, j_quadratic, residuals, frozenset(forms))


def roll_rows(traj: problem.Trajectory, spec: CostSpec, dt_s: float) -> SoftRows:
    """The soft tilt bound ``|angle_k| <= roll_bound + s_k`` on each tilt angle (in the
    plane the roll; in space roll and pitch) (attitude-bound scenario)."""
    tilt = traj.params.layout.tilt
    size = traj.n * len(tilt) if spec.roll_bound_rad > 0 else 0
    s = ca.SX.sym("s", size)
    if not size:
        return SoftRows(s, [], np.zeros(0), np.zeros(0))
    angles = ca.vec(traj.x[list(tilt), 1:])  # step by step, each step's angles together
    rows = [ca.vertcat(angles[k] - s[k], -angles[k] - s[k]) for k in range(size)]
    penalty = terms.slack(s, spec.roll_slack_weight, dt_s)
    return SoftRows(
        s,
        rows,
        np.full(2 * size, -np.inf),
        np.full(2 * size, spec.roll_bound_rad),
        penalty,
        quadratic_penalty=False,
    )


def separation_rows(
    traj: problem.Trajectory, par: Parameters, n_others: int, safety: SafetySpec | None
) -> SoftRows:
    """One row per other agent and step, linear in the positions:
    ``sepn[j, k] . Gamma_k + s_j >= sepb[j, k]`` (agents/separation.py)."""
    n = traj.n
    s = ca.SX.sym("s_sep", n_others)
    if not n_others:
        return SoftRows(s, [], np.zeros(0), np.zeros(0))
    if safety is None:
        raise ValueError("n_others > 0 needs the safety spec (its penalty)")
    pos = traj.x[list(traj.params.layout.position), 1:]
    rows = []
    for i in range(n_others):
        cols = slice(i * n, (i + 1) * n)
        rows.append((ca.sum1(par.sepn[:, cols] * pos) + s[i] - par.sepb[cols].T).T)
    penalty = terms.slack(s, safety.penalty, 1.0)
    return SoftRows(s, rows, np.zeros(n_others * n), np.full(n_others * n, np.inf), penalty)


def stop_rows(
    traj: problem.Trajectory, par: Parameters, spec: CostSpec, limits: np.ndarray | None
) -> SoftRows:
    """The stoppable terminal box ``|x_N - ref_N| <= limit + s`` on the layout's ``stop``
    states (in the plane vy, vz, phi, phi') (agents/terminal.py)."""
    stop = list(traj.params.layout.stop)
    size = 0 if limits is None else len(stop)
    s = ca.SX.sym("s_stop", size)
    if not size:
        return SoftRows(s, [], np.zeros(0), np.zeros(0))
    n = traj.n
    e = traj.x[stop, n] - par.ref[stop, n]
    penalty = terms.slack(s, spec.terminal_stop_weight, 1.0)
    return SoftRows(s, [e - s, -e - s], np.full(2 * size, -np.inf), np.tile(limits, 2), penalty)


def transcribe(
    model: DiscreteModel,
    plan: PlanModel,
    params: Vehicle,
    spec: CostSpec,
    *,
    horizon_steps: int,
    leader: bool,
    distances_m: np.ndarray,
    n_others: int,
    move_block: int,
    method: str,
    safety: SafetySpec | None,
) -> Transcription:
    """The whole problem of one agent: its trajectory and dynamics on ``plan``, its cost,
    its soft rows and the bounds of both."""
    n, nb = horizon_steps, len(distances_m)
    traj = problem.trajectory("", n, params, move_block)
    par = Parameters.symbols(n, nb, n_others, params.layout)
    dynamics = problem.dynamics(traj, par.x0, plan, par.w)
    weight = terminal_weight(spec, model, leader, nb, params)
    objective = cost(traj, par, spec, leader, distances_m, weight, params, method, model.dt_s)
    limits = stoppable_limits(spec, model, params, leader, nb)
    roll = roll_rows(traj, spec, model.dt_s)
    sep = separation_rows(traj, par, n_others, safety)
    stop = stop_rows(traj, par, spec, limits)
    soft = (roll, sep, stop)
    j = objective.value
    j_quadratic = objective.quadratic
    for part in soft:
        if part.size:
            j += part.penalty
            if part.quadratic_penalty:
                j_quadratic += part.penalty
    x = ca.veccat(traj.x, traj.v, *(part.slack for part in soft))
    p = ca.veccat(par.x0, par.ref, par.nbr, par.w, par.nbw, par.sepn, par.sepb, traj.last_input)
    g = ca.vertcat(*dynamics, *roll.rows, *sep.rows, *stop.rows)
    n_dyn = params.layout.nx * (n + 1)
    lbv, ubv = problem.scaled_input_bounds(params, problem.moves(n, move_block))
    n_soft = sum(part.size for part in soft)
    inf = np.full(n_dyn, np.inf)
    general = "general" in objective.forms
    return Transcription(
        problem={"x": x, "p": p, "f": j, "g": g},
        least_squares=None
        if general
        else {"quadratic": j_quadratic, "residuals": ca.vertcat(*objective.residuals)},
        lbx=np.concatenate([-inf, lbv, np.zeros(n_soft)]),
        ubx=np.concatenate([inf, ubv, np.full(n_soft, np.inf)]),
        lbg=np.concatenate([np.zeros(n_dyn), *(part.lower for part in soft)]),
        ubg=np.concatenate([np.zeros(n_dyn), *(part.upper for part in soft)]),
        n_dyn=n_dyn,
        n_roll=roll.size,
        n_sep=sep.size,
        n_stop=stop.size,
        terminal_weight=weight,
        stop_limits=limits,
        quadratic=leader and objective.forms <= {"quadratic"} and plan.is_linear,
    )
