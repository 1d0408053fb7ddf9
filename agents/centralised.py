"""The centralised baseline: one OCP for the whole swarm per step (``formation sim --centralised``).

The same costs as the agents' own problems, summed: every agent's control cost, the
leader's tracking and terminal cost, each follower's distance terms (an edge between two
followers appears in both their costs, so here twice) and terminal slot cost, the slots now
relative to the leader's *planned* terminal state, a decision variable instead of a
broadcast plan.  It is the quality and speed reference for the distributed scheme.

Separation: with ``safety.separation_m`` > 0, every pair of agents keeps it at every
horizon step, ``||Gamma_a,k - Gamma_b,k|| + s_abk >= separation_m`` (the exact distance: both
positions are decision variables here, so nothing needs linearising), one slack
``s_abk >= 0`` per pair and step penalised ``safety.penalty`` (s + s^2): a row the dynamics
cannot meet (two agents closer than that at the start) relaxes only itself.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from agents import cost_terms as terms
from agents import problem
from agents.ipopt_options import ipopt_options
from agents.plan_model import plan_model
from agents.solver_call import SolverCall
from agents.terminal import terminal_weight
from common.scenario import Scenario, ScenarioError
from common.vehicle import InputMap


@dataclass(frozen=True)
class JointSolve:
    """One solve of the joint problem."""

    controls: dict[str, np.ndarray]
    states: dict[str, np.ndarray]
    success: bool
    status: str
    iterations: int
    solve_s: float


class CentralisedOCP:
    """Built once for the scenario's agents; ``solve`` warm-starts from the last solution."""

    def __init__(self, scenario: Scenario, warm_start: bool = True) -> None:
        if scenario.solver.move_block != 1:
            raise ScenarioError(
                "solver.move_block", "the centralised baseline plans a move per interval: set it to 1"
            )
        if scenario.cost.roll_bound_rad > 0:
            raise ScenarioError(
                "cost.roll_bound_rad",
                "the centralised baseline does not pose the soft roll bound: set it to 0",
            )
        self.scenario = scenario
        self.ids = scenario.agents.ids
        p = scenario.vehicle.params()
        self.params = p
        self.plan = plan_model(scenario)
        self.model = self.plan.linear
        self.n = scenario.time.horizon_steps
        self._warm = warm_start
        self._layout = p.layout
        self._inputs = InputMap.of(p.input_map)
        self._hover = p.hover_input
        self._reference = scenario.reference.trajectory()
        self._build()
        self._last: dict[str, np.ndarray] | None = None
        self._applied = {a: self._hover.copy() for a in self.ids}
        """Each agent's input over the last step (N, N m): the cost terms' ``last_input``."""

    def _build(self) -> None:
        sc, n, m = self.scenario, self.n, self.model
        geometry = sc.formation_geometry()
        cost = sc.cost
        dt = m.dt_s
        layout = self._layout
        nx, position = layout.nx, list(layout.position)
        trajs = {a: problem.trajectory(f"_{a}", n, self.params) for a in self.ids}
        xs = {a: t.x for a, t in trajs.items()}
        vs = {a: t.v for a, t in trajs.items()}
        x0 = {a: ca.SX.sym(f"x0_{a}", nx) for a in self.ids}
        ref = ca.SX.sym("ref", nx, n + 1)
        g, j = [], 0
        lead = xs[sc.leader]
        attitude = list(layout.attitude)
        for a in self.ids:
            x, u = xs[a], trajs[a].u
            g += problem.dynamics(trajs[a], x0[a], self.plan)
            j += terms.control(u, self._hover, cost.r_diag, dt)
            att = x[attitude, 1:]
            if cost.attitude_about == "reference":  # the leader's reference, a slot's: the leader's
                att = att - (ref if a == sc.leader else lead)[attitude, 1:]
            j += terms.attitude(att, cost.attitude_diag, dt)
        j += terms.tracking(lead[position, 1:], ref[position, 1:], cost.q_diag, dt)
        j += terms.terminal(lead[:, n], ref[:, n], terminal_weight(cost, m, True, 0, self.params))
        for term in problem.extra_terms(cost.terms, True, trajs[sc.leader], ref, dt):
            j += term.value.value
        for f in sc.followers:
            off = np.zeros(nx)
            off[position] = geometry.offset(f)
            slot = lead + ca.sparsify(ca.DM(off)) @ ca.DM.ones(1, n + 1)  # the leader's states, moved
            pos_f = xs[f][position, :]
            j += terms.slot(pos_f[:, 1:], slot[position, 1:], cost.slot_weight, dt)
            p_f = terminal_weight(cost, m, False, len(geometry.neighbours(f)), self.params)
            j += terms.terminal(xs[f][:, n], slot[:, n], p_f)
            for term in problem.extra_terms(cost.terms, False, trajs[f], slot, dt):
                j += term.value.value
            for nbr, d in geometry.neighbours(f).items():
                j += terms.distance(pos_f[:, 1:], xs[nbr][position, 1:], d, cost.beta, dt)
        pairs = [(a, b) for i, a in enumerate(self.ids) for b in self.ids[i + 1 :]]
        safety = sc.safety
        s_sep = ca.SX.sym("s_sep", len(pairs) * n if safety.enabled else 0)
        g_sep = []
        if safety.enabled:
            j += terms.slack(s_sep, safety.penalty, 1.0)
            for i, (a, b) in enumerate(pairs):
                rel = xs[a][position, 1:] - xs[b][position, 1:]
                dist = ca.sqrt(ca.sum1(rel * rel) + terms.DIST_EPS_M2)
                g_sep.append((dist + s_sep[i * n : (i + 1) * n].T - safety.separation_m).T)
        self._n_sep = s_sep.numel()
        dec = ca.veccat(*[xs[a] for a in self.ids], *[vs[a] for a in self.ids], s_sep)
        par = ca.veccat(*[x0[a] for a in self.ids], ref, *[trajs[a].last_input for a in self.ids])
        solver = sc.solver
        opts = ipopt_options(
            max_iter=solver.max_iter,
            tol=solver.tol,
            max_wall_time_s=max(solver.max_wall_time_s, 5.0),
            linear_solver=solver.linear_solver,
            quadratic=False,
            warm_start=self._warm,
            linear_constraints=self.plan.is_linear,
        )
        if g_sep:  # the separation's rows are nonlinear: their Jacobian changes with the iterate
            opts["ipopt"]["jac_d_constant"] = "no"
        self._solver = SolverCall(
            ca.nlpsol("joint", "ipopt", {"x": dec, "p": par, "f": j, "g": ca.vertcat(*g, *g_sep)}, opts)
        )
        na = len(self.ids)
        self._nxs = nx * (n + 1)
        n_rows = len(g_sep) * n
        self._n_g = na * self._nxs + n_rows
        lbv, ubv = problem.scaled_input_bounds(self.params, n, agents=na)
        soft = self._n_sep
        self._lbx = np.concatenate([np.full(na * self._nxs, -np.inf), lbv, np.zeros(soft)])
        self._ubx = np.concatenate([np.full(na * self._nxs, np.inf), ubv, np.full(soft, np.inf)])
        self._lbg = np.zeros(self._n_g)
        self._ubg = np.concatenate([np.zeros(na * self._nxs), np.full(n_rows, np.inf)])

    def _unpack(self, z: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        na, n = len(self.ids), self.n
        nx, nu = self._layout.nx, self._layout.nu
        states = {
            a: z[i * self._nxs : (i + 1) * self._nxs].reshape(n + 1, nx) for i, a in enumerate(self.ids)
        }
        base = na * self._nxs
        inputs = {
            a: self._inputs.inputs(z[base + i * nu * n : base + (i + 1) * nu * n].reshape(n, nu))
            for i, a in enumerate(self.ids)
        }
        return states, inputs

    def _guess(self, x0: dict[str, np.ndarray], k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n, na = self.n, len(self.ids)
        nx, nu = self._layout.nx, self._layout.nu
        if not self._warm or self._last is None:
            ref = self._reference.state((k + np.arange(n + 1)) * self.model.dt_s)
            states = []
            for a in self.ids:
                s = ref.copy()
                s[:, list(self._layout.position)] += self.scenario.formation_geometry().offset(a)
                s[0] = x0[a]
                states.append(s.ravel())
            inputs = np.tile(self._inputs.scaled(self._hover), n * na)
            guess = np.concatenate([*states, inputs, np.zeros(self._n_sep)])
            return guess, np.zeros(self._lbx.size), np.zeros(self._n_g)

        def shift(block: np.ndarray, width: int) -> np.ndarray:
            rows = block.reshape(-1, width)
            return np.vstack([rows[1:], rows[-1:]]).ravel()

        z, lam_x, lam_g = self._last["x"], self._last["lam_x"], self._last["lam_g"]
        zs, lx = [], []
        for i in range(na):
            zs.append(shift(z[i * self._nxs : (i + 1) * self._nxs], nx))
            lx.append(shift(lam_x[i * self._nxs : (i + 1) * self._nxs], nx))
        base = na * self._nxs
        for i in range(na):
            blk = slice(base + i * nu * n, base + (i + 1) * nu * n)
            zs.append(shift(z[blk], nu))
            lx.append(shift(lam_x[blk], nu))
        soft = slice(base + na * nu * n, None)  # the pairs' slacks, a block of n steps each
        if self._n_sep:
            zs.append(np.concatenate([shift(b, 1) for b in z[soft].reshape(-1, n)]))
            lx.append(np.concatenate([shift(b, 1) for b in lam_x[soft].reshape(-1, n)]))
        guess = np.concatenate(zs)
        for i, a in enumerate(self.ids):
            guess[i * self._nxs : i * self._nxs + nx] = x0[a]
        lg = [shift(lam_g[i * self._nxs : (i + 1) * self._nxs], nx) for i in range(na)]
        rows = lam_g[na * self._nxs :]
        if rows.size:  # one block of n steps per pair
            lg.append(np.concatenate([shift(block, 1) for block in rows.reshape(-1, n)]))
        return guess, np.concatenate(lx), np.concatenate(lg)

    def solve(self, k: int, x0: dict[str, np.ndarray]) -> JointSolve:
        """Solve step ``k`` from every agent's measured state; hover for all on failure."""
        t = (k + np.arange(self.n + 1)) * self.model.dt_s
        p = np.concatenate(
            [
                *[np.asarray(x0[a], float) for a in self.ids],
                self._reference.state(t).ravel(),
                *[self._applied[a] for a in self.ids],
            ]
        )
        guess, lam_x, lam_g = self._guess(x0, k)
        start = time.perf_counter()
        sol = self._solver(
            x0=guess,
            p=p,
            lbx=self._lbx,
            ubx=self._ubx,
            lbg=self._lbg,
            ubg=self._ubg,
            lam_x0=lam_x,
            lam_g0=lam_g,
        )
        elapsed = time.perf_counter() - start
        stats = self._solver.stats()
        z = np.asarray(sol["x"]).ravel()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(z)))
        status = str(stats.get("return_status", "unknown"))
        if not ok:
            self._last = None
            hover = {a: self._hover.copy() for a in self.ids}
            self._applied = hover
            return JointSolve(hover, {}, False, status, int(stats.get("iter_count", -1)), elapsed)
        self._last = {
            "x": z,
            "lam_x": np.asarray(sol["lam_x"]).ravel(),
            "lam_g": np.asarray(sol["lam_g"]).ravel(),
        }
        states, inputs = self._unpack(z)
        controls = {a: inputs[a][0].copy() for a in self.ids}
        self._applied = controls
        return JointSolve(controls, states, True, status, int(stats.get("iter_count", -1)), elapsed)
