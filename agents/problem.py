"""What every agent's problem is made of, built in one place: its trajectory over the
horizon as CasADi symbols, the dynamics rows, the input bounds, and the cost terms added
from outside (``cost.terms``, common/plugins.py ``quad_formation.cost_terms``).

agents/ocp.py (each agent's own OCP, for every solve method) and agents/centralised.py
(the joint problem) build from these, so a term added here reaches both, and through the
OCP every method that can take it: a term whose cost is quadratic in the decision
variables goes to every method; one given as least squares of the states (``residuals``)
to every method but the leader's QP ones (piqp, daqp); any other to Ipopt and ``sqp`` only.
A method that cannot take a term says so when the OCP is built, in one line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np

from agents.plan_model import PlanModel
from common.plugins import COST_TERMS
from common.scenario import CostTermSpec, ScenarioError
from common.vehicle import Vehicle


@dataclass(frozen=True)
class Trajectory:
    """One agent's decision variables over ``n`` intervals."""

    x: ca.SX
    """States (nx, n + 1) in the vehicle's layout (common/layout.py; in the plane: y m,
    vy m/s, z m, vz m/s, phi rad, phi' rad/s), column k at t_k."""
    v: ca.SX
    """Free moves (nu, moves) the vehicle's ``input_map`` takes to inputs, what the solver
    sees (O(1) numbers): one per interval, or one per block of intervals with move blocking."""
    u: ca.SX
    """Inputs (nu, n) over [t_k, t_k+1) (in the plane: thrust u1 N, torque u2 N m)."""
    last_input: ca.SX
    """The input applied over the step before t_0 (NU,) in (N, N m): a parameter of the
    problem, written every solve (the hover input before the first), so a term can weigh
    the first move's change (an input-rate term)."""
    params: Vehicle
    """The vehicle's parameters: mass (kg), inertia (kg m^2), input bounds (N, N m)."""

    @property
    def n(self) -> int:
        return int(self.u.shape[1])


def moves(n: int, move_block: int = 1) -> int:
    """The free moves of ``n`` intervals whose inputs are held ``move_block`` at a time."""
    return -(-n // move_block)


def expand_moves(blocks: np.ndarray, n: int, move_block: int = 1) -> np.ndarray:
    """Per-interval rows (n, ...) of per-move rows (moves, ...): each held ``move_block``."""
    return blocks if move_block == 1 else np.repeat(blocks, move_block, axis=0)[:n]


def trajectory(name: str, n: int, params: Vehicle, move_block: int = 1) -> Trajectory:
    """Fresh symbols ``x<name>``, ``v<name>`` and ``u_last<name>`` for ``n`` intervals, the inputs held
    ``move_block`` intervals at a time (move blocking: a longer window for the same number
    of free moves)."""
    nx, nu = params.layout.nx, params.layout.nu
    x = ca.SX.sym(f"x{name}", nx, n + 1)
    v = ca.SX.sym(f"v{name}", nu, moves(n, move_block))
    held = v if move_block == 1 else ca.horzcat(*[v[:, k // move_block] for k in range(n)])
    last = ca.SX.sym(f"u_last{name}", nu)
    return Trajectory(x, v, ca.sparsify(ca.DM(params.input_map)) @ held, last, params)


def dynamics(traj: Trajectory, x0: ca.SX, plan: PlanModel, w: ca.SX | None = None) -> list[ca.SX]:
    """The equality rows (each = 0): the start at ``x0``, then the planning model step by
    step (agents/plan_model.py), ``x_k+1 = F(x_k, u_k, w_k)`` with ``w`` a disturbance
    preview (nx, n): on the linear model ``Ad x_k + Bd u_k + cd + Ed w_k``."""
    x, u = traj.x, traj.u
    rows = [x[:, 0] - x0]
    return rows + [
        x[:, k + 1] - plan.step_expr(x[:, k], u[:, k], None if w is None else w[:, k]) for k in range(traj.n)
    ]


def scaled_input_bounds(params: Vehicle, n: int, agents: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of ``agents`` trajectories' scaled inputs, interval by interval: the
    vehicle's box (in the plane thrust in [0, 1] of u1_max, rotors cannot pull, and torque
    in [-1, 1] of u2_max; in space each rotor in [0, 1] of its most)."""
    lower, upper = params.scaled_bounds
    return np.tile(lower, n * agents), np.tile(upper, n * agents)


# -- cost terms from outside ----------------------------------------------------------------
@dataclass(frozen=True)
class TermValue:
    """A cost term's contribution: ``value``, and where it has one its least-squares form
    (``value == sumsqr(residuals)``, the residuals of the states and parameters alone), which
    Gauss-Newton needs of a term that is not quadratic."""

    value: ca.SX
    residuals: ca.SX | None = None


class CostTerm(Protocol):
    """A running or terminal cost on one agent's trajectory.  ``reference`` (nx, n + 1) is
    what the agent steers to: the leader's reference states, a follower's slot states."""

    def __call__(self, trajectory: Trajectory, reference: ca.SX, dt_s: float) -> TermValue: ...


class CostTermFactory(Protocol):
    """A ``quad_formation.cost_terms`` entry: the term a ``[[cost.terms]]`` table asks for."""

    def __call__(self, spec: CostTermSpec) -> CostTerm: ...


@dataclass(frozen=True)
class ExtraTerm:
    """A term of ``cost.terms`` built for one agent: where it came from and what it gives."""

    path: str
    """Its scenario path, ``cost.terms[i]`` (what an error names)."""
    kind: str
    value: TermValue


def extra_terms(
    specs: tuple[CostTermSpec, ...], leader: bool, traj: Trajectory, reference: ca.SX, dt_s: float
) -> list[ExtraTerm]:
    """The ``cost.terms`` that apply to this role (``roles``: all, leader, followers), built."""
    out = []
    for i, spec in enumerate(specs):
        if spec.roles == ("followers" if leader else "leader"):
            continue
        factory: CostTermFactory = COST_TERMS.load(spec.kind)
        out.append(ExtraTerm(f"cost.terms[{i}]", spec.kind, factory(spec)(traj, reference, dt_s)))
    return out


QP_METHODS = frozenset({"piqp", "daqp"})
"""The leader's methods that solve QPs only: every term must be quadratic."""
GENERAL_METHODS = frozenset({"ipopt", "sqp"})
"""The methods that take any smooth cost (a plug-in method's needs are its own)."""


def form(term: ExtraTerm, decision: ca.SX, inputs: ca.SX, method: str) -> str:
    """``"quadratic"`` (constant Hessian in ``decision``), ``"least_squares"`` (residuals of
    the states and parameters alone, not of ``inputs``) or ``"general"``; a ScenarioError,
    one line, if ``method`` cannot take a term of that form."""
    value, residuals = term.value.value, term.value.residuals
    if not ca.depends_on(ca.hessian(value, decision)[0], decision):
        return "quadratic"
    if method in QP_METHODS:
        raise _refuse(term, method, "is not quadratic")
    if residuals is not None and not ca.depends_on(residuals, inputs):
        return "least_squares"
    if method not in GENERAL_METHODS:
        raise _refuse(term, method, "is neither quadratic nor least squares of the states")
    return "general"


def _refuse(term: ExtraTerm, method: str, why: str) -> ScenarioError:
    return ScenarioError(
        term.path, f"cost term {term.kind!r} {why}: method {method!r} cannot take it (use 'ipopt')"
    )
