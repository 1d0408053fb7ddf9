"""Each agent's own finite-horizon optimal control problem (paper, eqs. J_i and its
augmented Lagrangian), built once with CasADi and solved with Ipopt every step.

Transcription: multiple shooting on the exact ZOH model, so the dynamics are linear
equality constraints (constant Jacobian).  Decision variables are the states
``X`` (N+1, 6) and the inputs, scaled by their bounds so Ipopt sees O(1) numbers (the
torque bound is about 2e-6 N m).  Parameters, written per solve and never rebuilt:

- ``x0`` (nx,): the agent's measured state (6 in the plane, 12 in space: common/layout.py);
- ``ref`` (N+1, 6): the leader's reference states, or a follower's slot states (the
  leader's predicted states shifted by the slot offset);
- ``nbr`` (n, N+1, 2): the neighbours' predicted positions (m), followers only;
- ``w`` (N, 6): a disturbance preview (zero in closed loop; the paper's w when the noise
  is known to the plan);
- ``nbw`` (n,): 1 per neighbour whose plan is known, 0 to leave a missing one out;
- ``sepn`` (M, N, 2) and ``sepb`` (M, N): the separating half-planes against the M other
  agents' plans (agents/separation.py), ``sepn[j, k] . Gamma_k + s_j >= sepb[j, k]`` with
  one slack ``s_j >= 0`` per other agent (a decision variable, penalised exactly);
- ``u_last`` (nu,): the input applied over the step before (N, N m), for cost terms.

The transcription itself (symbols, cost, rows, bounds) is agents/transcription.py; this
module builds the solvers on it and runs the receding horizon's warm starts and fallbacks.

Cost (running terms integrated with dt, as the paper's integral)::

    sum_k dt [ (u_k - u_h)' R (u_k - u_h)
             + (Gamma_k - Gamma_r,k)' Q (Gamma_k - Gamma_r,k)           (leader)
             + beta sum_j (d_j - ||Gamma_k - Gamma_j,k||)^2             (follower)
             + s ||Gamma_k - slot_k||^2 ]                              (follower, s >= 0)
    + (x_N - ref_N)' P (x_N - ref_N)       (P: Table II's, or the LQR cost-to-go)
    + w_sep sum_j (s_j + s_j^2)                                        (separation slack)
    + w_stop sum_i (s_i + s_i^2)     (|x_N - ref_N| <= box + s on vy, vz, phi, phi')

the terminal weight and the stoppable box from agents/terminal.py.

with the hover input u_h = (m g, 0).  The choices behind it are in docs/architecture.md.
"""

from __future__ import annotations

import collections
import copy
import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from agents import problem
from agents.compiled import CompileError, compiled_nlpsol
from agents.ipopt_options import ipopt_options
from agents.methods import Solve, fast_solver
from agents.plan_model import PlanModel
from agents.separation import HalfPlanes
from agents.separation import none as no_half_planes
from agents.solver_call import SolverCall
from agents.transcription import Transcription, transcribe
from common.model import DiscreteModel
from common.scenario import CostSpec, SafetySpec, SolverSpec
from common.vehicle import InputMap, Vehicle

STOPPED_SHORT = ("Maximum_Iterations_Exceeded", "Line_Search_Failed")
"""A fast method's statuses whose iterate, when feasible, is the warm start improved."""
TAKEOVER_WINDOW = 20
"""Ipopt takeovers whose times (s) are kept: the slowest is what one is expected to cost."""


@dataclass(frozen=True)
class SolveResult:
    """One OCP solve."""

    control: np.ndarray
    """First input to apply, (nu,) in (N, N m)."""
    states: np.ndarray
    """Predicted states, (N+1, 6), row 0 is the initial state."""
    inputs: np.ndarray
    """Predicted inputs, (N, 2) in (N, N m)."""
    status: str
    """Ipopt's return status, or the reason for the fallback."""
    success: bool
    """True when Ipopt converged; False when ``control`` is the safe fallback."""
    iterations: int
    solve_s: float
    """Wall time of the Ipopt call (s)."""
    cost: float


@dataclass(frozen=True)
class OcpShape:
    """What the problem is built for (fixed for the problem's lifetime)."""

    horizon_steps: int
    n_neighbours: int
    leader: bool
    n_others: int = 0
    """Other agents kept clear of by separating half-planes (0: no separation rows)."""
    move_block: int = 1
    """Intervals each free move is held over (``solver.move_block``; 1: a move per interval)."""

    def __post_init__(self) -> None:
        if self.horizon_steps < 1:
            raise ValueError(f"horizon_steps: must be >= 1, got {self.horizon_steps}")
        if not 1 <= self.move_block <= self.horizon_steps:
            raise ValueError(f"move_block: must be in [1, {self.horizon_steps}], got {self.move_block}")
        if self.n_others < 0:
            raise ValueError(f"n_others: must be >= 0, got {self.n_others}")
        if self.n_neighbours < 0 or (self.leader and self.n_neighbours):
            raise ValueError("n_neighbours: the leader has none; a follower has >= 0")

    @property
    def moves(self) -> int:
        """Free moves over the window."""
        return problem.moves(self.horizon_steps, self.move_block)


class AgentOCP:
    """The parameterised OCP of one agent; ``solve`` warm-starts from the last solution."""

    def __init__(
        self,
        model: DiscreteModel,
        params: Vehicle,
        cost: CostSpec,
        shape: OcpShape,
        solver: SolverSpec,
        neighbour_distances_m: tuple[float, ...] = (),
        warm_start: bool = True,
        compile_missing: bool = True,
        safety: SafetySpec | None = None,
        plan: PlanModel | None = None,
    ) -> None:
        """``plan``: the model the problem plans on (default the linear ``model``,
        agents/plan_model.py).  ``safety``: the separation's penalty (needed when
        ``shape.n_others`` > 0).
        ``compile_missing``: with ``solver.compiled``, compile a problem not yet in the cache
        (seconds); False uses the VM for it instead (an OCP built in flight, at a handover)."""
        if len(neighbour_distances_m) != shape.n_neighbours:
            raise ValueError(
                f"neighbour_distances_m: expected {shape.n_neighbours}, got {len(neighbour_distances_m)}"
            )
        self.shape = shape
        self.params = params
        self._model = model
        self.plan = PlanModel(model, params) if plan is None else plan
        """The model the problem plans on (agents/plan_model.py)."""
        if self.plan.linear is not model:
            raise ValueError("plan: must be built on the OCP's own linear model")
        self._warm = warm_start
        self._layout = params.layout
        self._inputs = InputMap.of(params.input_map)
        self._hover = params.hover_input
        if shape.n_others and safety is None:
            raise ValueError("n_others > 0 needs the safety spec (its penalty)")
        self._safety = safety
        dist = np.asarray(neighbour_distances_m, dtype=float)
        self._build(model, cost, shape, solver, dist, compile_missing)
        self._ipopt_cap_s = solver.max_wall_time_s
        self._begin_flight()

    def _begin_flight(self) -> None:
        """What a flight changes: the last solution, the counts, the takeovers timed."""
        self._last: dict[str, np.ndarray] | None = None
        self._fallback_age = 0
        self.fast_failure_statuses: collections.Counter[str] = collections.Counter()
        """Solves the fast method failed and Ipopt took over, by the fast method's status."""
        self.fast_capped = 0
        """Fast solves stopped short of convergence and flown as they were (solve_by)."""
        self._takeover_s: collections.deque[float] = collections.deque(maxlen=TAKEOVER_WINDOW)
        """Ipopt's recent takeover times (s)."""
        self.record: list[dict[str, np.ndarray]] | None = None
        """When a list: every solve's arguments are appended (bench/ocp.py --record)."""

    def for_new_flight(self) -> AgentOCP:
        """This OCP for another flight, as if just built: the problem and its solvers shared
        (they keep nothing of a solve but scratch space and its statistics, and what a fast
        method's ``begin_flight`` forgets), the last solution, counts and timings new.  Not
        to be solved at the same time as this one."""
        twin = copy.copy(self)
        twin._begin_flight()
        begin = getattr(self._fast, "begin_flight", None)
        if begin is not None:
            begin()
        return twin

    # -- construction -------------------------------------------------------------------
    def _build(
        self,
        model: DiscreteModel,
        cost: CostSpec,
        shape: OcpShape,
        solver: SolverSpec,
        dist: np.ndarray,
        compile_missing: bool,
    ) -> None:
        """Transcribe the problem (agents/transcription.py), then build its solvers on it."""
        self.method = solver.leader_method if shape.leader else solver.follower_method
        t = transcribe(
            model,
            self.plan,
            self.params,
            cost,
            horizon_steps=shape.horizon_steps,
            leader=shape.leader,
            distances_m=dist,
            n_others=shape.n_others,
            move_block=shape.move_block,
            method=self.method,
            safety=self._safety,
        )
        self.transcription = t
        """The problem as its solvers see it (agents/transcription.py): its expressions,
        bounds and layout."""
        self._build_solvers(t, solver, compile_missing)

    def _build_solvers(self, t: Transcription, solver: SolverSpec, compile_missing: bool) -> None:
        """Ipopt warm (compiled where asked), Ipopt cold and the fast method, on ``t``."""
        opts = ipopt_options(
            linear_constraints=self.plan.is_linear,
            max_iter=solver.max_iter,
            tol=solver.tol,
            max_wall_time_s=solver.max_wall_time_s,
            linear_solver=solver.linear_solver,
            quadratic=t.quadratic,
            warm_start=self._warm,
        )
        self.ipopt_options = opts
        nlp = ca.nlpsol("ocp", "ipopt", t.problem, opts)
        if solver.compiled:
            try:
                nlp = compiled_nlpsol(nlp, opts, compile_missing=compile_missing)
            except CompileError as exc:  # the VM gives the same solutions, only no faster
                logging.getLogger(__name__).warning("%s; solving on CasADi's VM instead", exc)
        self._call = SolverCall(nlp)
        cold = {**opts, "ipopt": {**opts["ipopt"], "max_iter": solver.cold_max_iter}}
        self._cold_call = SolverCall(ca.nlpsol("ocp_cold", "ipopt", t.problem, cold))
        """Ipopt with ``solver.cold_max_iter``: for a solve with no shifted plan to start from."""
        self._fast = (
            None
            if self.method == "ipopt"
            else fast_solver(
                self.method, t.problem, solver, t.n_dyn, t.least_squares, leader=self.shape.leader
            )
        )

    @property
    def problem_dict(self) -> dict[str, ca.SX]:
        """The problem as CasADi expressions (for building other solvers of it: bench/ocp.py)."""
        return self.transcription.problem

    @property
    def least_squares(self) -> dict[str, ca.SX] | None:
        """``f`` split as ``quadratic + sumsqr(residuals)``, or None (agents/transcription.py)."""
        return self.transcription.least_squares

    @property
    def terminal_weight(self) -> np.ndarray:
        """P (6, 6) of the terminal cost (agents/terminal.py)."""
        return self.transcription.terminal_weight

    @property
    def stop_limits(self) -> np.ndarray | None:
        """The stoppable terminal box's half-widths on (vy m/s, vz m/s, phi rad, phi' rad/s),
        or None (agents/terminal.py)."""
        return self.transcription.stop_limits

    # -- solving ------------------------------------------------------------------------
    def solve(
        self,
        x0: np.ndarray,
        reference: np.ndarray,
        neighbours: np.ndarray | None = None,
        disturbance: np.ndarray | None = None,
        neighbour_weights: np.ndarray | None = None,
        separation: HalfPlanes | None = None,
        solve_by: float | None = None,
        last_input: np.ndarray | None = None,
    ) -> SolveResult:
        """Solve from state ``x0`` (nx,) against ``reference`` (N+1, nx).

        ``neighbours`` (n, N+1, dim) are the neighbours' predicted positions (m), and
        ``neighbour_weights`` (n,) scale their distance terms (0 for an unknown neighbour);
        ``disturbance`` (N, nx) a known w; ``separation`` the half-planes against the other
        agents (M, N) (None: none posed); ``last_input`` (nu,) the input applied over the
        step before, (N, N m) (None: hover), what a cost term may weigh; ``solve_by``
        (monotonic s) when the answer is needed (:meth:`solve_problem`).  Never raises on a
        solver failure: the result then carries the safe control (shifted previous plan,
        else hover) and ``success=False``.
        """
        n, nb = self.shape.horizon_steps, self.shape.n_neighbours
        nx, nu, dim = self._layout.nx, self._layout.nu, self._layout.dim
        x0 = np.asarray(x0, dtype=float)
        reference = np.asarray(reference, dtype=float)
        if reference.shape != (n + 1, nx):
            raise ValueError(f"reference: expected shape {(n + 1, nx)}, got {reference.shape}")
        nbr = np.zeros((nb, n + 1, dim)) if neighbours is None else np.asarray(neighbours, dtype=float)
        if nbr.shape != (nb, n + 1, dim):
            raise ValueError(f"neighbours: expected shape {(nb, n + 1, dim)}, got {nbr.shape}")
        w = np.zeros((n, nx)) if disturbance is None else np.asarray(disturbance, dtype=float)
        if w.shape != (n, nx):
            raise ValueError(f"disturbance: expected shape {(n, nx)}, got {w.shape}")
        # CasADi matrices are column-major: a (nx, n+1) symbol is the row-major (n+1, nx) array.
        nbw = np.ones(nb) if neighbour_weights is None else np.asarray(neighbour_weights, dtype=float)
        if nbw.shape != (nb,):
            raise ValueError(f"neighbour_weights: expected shape {(nb,)}, got {nbw.shape}")
        no = self.shape.n_others
        sep = no_half_planes(no, n, dim) if separation is None else separation
        if sep.bounds.shape != (no, n) or sep.normals.shape != (no, n, dim):
            raise ValueError(
                f"separation: expected {(no, n)} rows in {dim} dimensions, got {sep.normals.shape}"
            )
        last = self._hover if last_input is None else np.asarray(last_input, dtype=float)
        if last.shape != (nu,):
            raise ValueError(f"last_input: expected shape {(nu,)}, got {last.shape}")
        p = np.concatenate(
            [
                x0,
                reference.ravel(),
                nbr.transpose(1, 0, 2).reshape(-1),
                w.ravel(),
                nbw,
                sep.normals.reshape(-1),
                sep.bounds.ravel(),
                last,
            ]
        )
        guess = self._initial_guess(x0, reference)
        args = {
            "x0": guess["x"],
            "p": p,
            "lbx": self.transcription.lbx,
            "ubx": self.transcription.ubx,
            "lbg": self.transcription.lbg,
            "ubg": self.transcription.ubg,
            "lam_x0": guess["lam_x"],
            "lam_g0": guess["lam_g"],
        }
        if self.record is not None:
            self.record.append({k: v.copy() for k, v in args.items()})
        return self.solve_problem(args, solve_by)

    def solve_problem(self, args: dict[str, np.ndarray], solve_by: float | None = None) -> SolveResult:
        """Solve the problem given as the solver's arguments (``x0`` the initial guess,
        ``p`` the parameters, bounds and multipliers: what :meth:`solve` builds, and
        :attr:`record` keeps) by this OCP's method, Ipopt when the fast method fails.

        With ``solve_by`` (monotonic s), a fast method stopped short of convergence (at its
        iteration cap, or its line search finding no further decrease) whose iterate is
        feasible is flown as it is when Ipopt would not be done by then (its slowest recent
        takeover, as measured; before any, its wall-time cap): each iteration it kept
        lowered the merit from the warm start, as a real-time iteration does, and the tick
        is kept; counted in :attr:`fast_capped`."""
        ipopt = self._call if self._last is not None else self._cold_call
        first = self._fast
        if first is not None and self._last is None and getattr(first, "warm_only", False):
            first = None  # a real-time iteration needs a plan to iterate on: Ipopt converges the first
        sol, stats, elapsed = self._run(first or ipopt, args)
        status = str(stats.get("return_status", "unknown"))
        if first is not None and not _succeeded(stats, sol):
            if self._fly_capped(stats, sol, solve_by):
                self.fast_capped += 1
                stats = {**stats, "success": True}
                status = f"{self.method}: {status}, flown (Ipopt could not make the tick)"
            else:
                self.fast_failure_statuses[status] += 1
                sol, stats, more = self._run(ipopt, args)
                elapsed += more
                self._takeover_s.append(more)
                status = f"{self.method} failed ({status}); ipopt: {stats.get('return_status', 'unknown')}"
        iterations = int(stats.get("iter_count", -1))
        z = sol["x"]
        if not _succeeded(stats, sol):
            return self._fallback(args["p"][: self._layout.nx], status, iterations, elapsed)
        self._last = {"x": z, "lam_x": sol["lam_x"], "lam_g": sol["lam_g"]}
        self._fallback_age = 0
        states, inputs = self._unpack(z)
        return SolveResult(
            control=inputs[0].copy(),
            states=states,
            inputs=inputs,
            status=status,
            success=True,
            iterations=iterations,
            solve_s=elapsed,
            cost=float(sol["f"][0]),
        )

    @staticmethod
    def _run(call: Solve, args: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict, float]:
        """The solution, the solver's statistics and the call's wall time (s)."""
        start = time.perf_counter()
        sol = call(**args)
        elapsed = time.perf_counter() - start
        return sol, call.stats(), elapsed

    @property
    def fast_failures(self) -> int:
        """Solves the fast method failed and Ipopt took over."""
        return sum(self.fast_failure_statuses.values())

    def _fly_capped(self, stats: dict, sol: dict[str, np.ndarray], solve_by: float | None) -> bool:
        """Whether a fast solve that failed is flown as it is (:meth:`solve_problem`)."""
        if solve_by is None or stats.get("return_status") not in STOPPED_SHORT:
            return False
        if not (stats.get("feasible", False) and np.all(np.isfinite(sol["x"]))):
            return False
        expected = max(self._takeover_s, default=self._ipopt_cap_s)
        return time.monotonic() + expected > solve_by

    def tight_reference(self) -> SolverCall:
        """Ipopt on this problem at tol 1e-12 with ``bound_relax_factor`` 0 and a cold start:
        the optimum the fast methods are measured against (bench/ocp.py --record, tests)."""
        opts = {
            k: v
            for k, v in self.ipopt_options["ipopt"].items()
            if not k.startswith(("warm_start", "mu_init"))
        }
        opts |= {"tol": 1e-12, "acceptable_tol": 1e-12, "bound_relax_factor": 0.0, "max_iter": 3000}
        opts |= {"max_wall_time": 10.0}
        return SolverCall(
            ca.nlpsol("reference", "ipopt", self.problem_dict, {**self.ipopt_options, "ipopt": opts})
        )

    def first_input_scaled(self, z: np.ndarray) -> np.ndarray:
        """The first input of a solution ``z`` as the solver sees it (nu,): in the plane a
        fraction of its bound, in space the rotors' fractions of their most."""
        return z[self.transcription.n_dyn : self.transcription.n_dyn + self._layout.nu].copy()

    def fail(self, x0: np.ndarray, reason: str) -> SolveResult:
        """The result of a solve that failed for ``reason`` without calling Ipopt: the same
        safe control as a real failure (fault injection, and callers that must skip a solve)."""
        return self._fallback(np.asarray(x0, dtype=float), reason, 0, 0.0)

    def adopt(self, other: AgentOCP) -> None:
        """Start from ``other``'s last solution (a problem of the same shape: the same agent
        taking another slot), not cold: its plan is where the agent is headed."""
        if other.shape != self.shape or other._last is None:
            self.reset()
            return
        self._last = {k: v.copy() for k, v in other._last.items()}
        self._fallback_age = other._fallback_age

    def reset(self) -> None:
        """Forget the previous solution (next solve starts cold)."""
        self._last = None
        self._fallback_age = 0

    def _unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N+1, nx) and inputs (N, nu) in (N, N m) of a solution ``z``."""
        n, m = self.shape.horizon_steps, self.shape.moves
        nx, nu = self._layout.nx, self._layout.nu
        states = z[: self.transcription.n_dyn].reshape(n + 1, nx)
        scaled = z[self.transcription.n_dyn : self.transcription.n_dyn + nu * m].reshape(m, nu)
        return states, problem.expand_moves(self._inputs.inputs(scaled), n, self.shape.move_block)

    def _pack(self, states: np.ndarray, inputs: np.ndarray, slack: np.ndarray | None = None) -> np.ndarray:
        """The decision vector of ``states`` and per-interval ``inputs`` (each move the
        first input of its block)."""
        t = self.transcription
        slack = np.zeros(t.n_roll + t.n_sep + t.n_stop) if slack is None else slack
        moves = inputs[:: self.shape.move_block]
        return np.concatenate([states.ravel(), self._inputs.scaled(moves).ravel(), slack])

    def _initial_guess(self, x0: np.ndarray, reference: np.ndarray) -> dict[str, np.ndarray]:
        n = self.shape.horizon_steps
        if not self._warm or self._last is None:
            states = reference.copy()
            states[0] = x0
            inputs = np.tile(self._hover, (n, 1))
            return {
                "x": self._pack(states, inputs),
                "lam_x": np.zeros(self.transcription.n_dec),
                "lam_g": np.zeros(self.transcription.n_g),
            }
        ns, no = self.transcription.n_roll, self.transcription.n_sep
        nx, nu, tilt = self._layout.nx, self._layout.nu, len(self._layout.tilt)
        states, inputs = self._unpack(self._last["x"])
        states = _shift_rows(states)
        states[-1] = self.plan.step(states[-2], inputs[-1])
        states[0] = x0
        inputs = _shift_rows(inputs)
        nxs, nus = self.transcription.n_dyn, self.transcription.n_dyn + nu * self.shape.moves
        last = self._last["x"]
        slack = np.concatenate([_shift_steps(last[nus : nus + ns], tilt), last[nus + ns :]])
        lam_x = self._last["lam_x"]
        lam_x = np.concatenate(
            [
                _shift_rows(lam_x[:nxs].reshape(n + 1, nx)).ravel(),
                self._shift_moves(lam_x[nxs:nus].reshape(-1, nu)).ravel(),
                _shift_steps(lam_x[nus : nus + ns], tilt),
                lam_x[nus + ns :],
            ]
        )
        lam_g = self._last["lam_g"]
        roll_end = nxs + 2 * ns
        sep_end = roll_end + no * n
        lam_g = np.concatenate(
            [
                _shift_rows(lam_g[:nxs].reshape(n + 1, nx)).ravel(),
                _shift_steps(lam_g[nxs:roll_end], 2 * tilt),
                _shift_rows(lam_g[roll_end:sep_end].reshape(no, n).T).T.ravel() if no else np.zeros(0),
                lam_g[sep_end:],  # the terminal box's: the window's end stays its end
            ]
        )
        return {"x": self._pack(states, inputs, slack), "lam_x": lam_x, "lam_g": lam_g}

    def _shift_moves(self, moves: np.ndarray) -> np.ndarray:
        """Per-move rows shifted by one interval (each move then the first of its block's)."""
        b = self.shape.move_block
        if b == 1:
            return _shift_rows(moves)
        n = self.shape.horizon_steps
        return _shift_rows(problem.expand_moves(moves, n, b))[::b]

    def _fallback(self, x0: np.ndarray, status: str, iterations: int, elapsed: float) -> SolveResult:
        """Safe control after a failed solve: the previous good plan, shifted, else hover."""
        n = self.shape.horizon_steps
        self._fallback_age += 1
        if self._last is not None and self._fallback_age < n:
            _, planned = self._unpack(self._last["x"])
            inputs = np.vstack([planned[self._fallback_age :], np.tile(self._hover, (self._fallback_age, 1))])
            reason = f"{status}: shifted previous plan (age {self._fallback_age})"
        else:
            inputs = np.tile(self._hover, (n, 1))
            reason = f"{status}: hover failsafe"
        return SolveResult(
            control=inputs[0].copy(),
            states=self.plan.rollout(x0, inputs),
            inputs=inputs,
            status=reason,
            success=False,
            iterations=iterations,
            solve_s=elapsed,
            cost=float("nan"),
        )


def _succeeded(stats: dict, sol: dict[str, np.ndarray]) -> bool:
    return bool(stats.get("success", False)) and bool(np.all(np.isfinite(sol["x"])))


def _shift_rows(a: np.ndarray) -> np.ndarray:
    """Drop the first row, repeat the last: the receding-horizon shift."""
    return np.concatenate([a[1:], a[-1:]], axis=0)


def _shift_steps(a: np.ndarray, per_step: int) -> np.ndarray:
    """:func:`_shift_rows` of a flat vector of ``per_step`` entries a step (empty: empty)."""
    return _shift_rows(a.reshape(-1, per_step)).ravel() if a.size else a[:0]
