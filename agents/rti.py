"""The real-time iteration: one Gauss-Newton QP a step, on the problem linearised along
the shifted plan (Diehl's RTI for nonlinear MPC, ``solver.*_method = "rti"``).

The OCP is multiple shooting: its first ``n_dyn`` rows are the dynamics
``g_d(X, Z, p) = 0`` (states X first in the decision vector, then the inputs and slacks
Z), linear on the hover model and not on the nonlinear one (agents/plan_model.py).  At the
warm start ``(Xb, Zb)`` (the last plan shifted by one step) the rows are linearised,
``g_d + Jx dX + Jz dZ = 0``, and condensed, ``dX = M dZ + m`` with ``M = -Jx^-1 Jz``,
``m = -Jx^-1 g_d`` (``m`` closes the shifted plan's defects).  The cost's curvature is its
Gauss-Newton one: the least-squares residuals' ``2 Jr'Jr`` plus the exact Hessian of the
rest, which is quadratic (agents/ocp.py ``least_squares``); the dynamics' curvature is
dropped.  So the step is one strictly convex QP in dZ::

    min  1/2 dZ' T'HT dZ + (T'(H t + grad f))' dZ
    s.t. lbx - Zb <= dZ <= ubx - Zb,   lbg <= g_r + Jr_rows (T dZ + t) <= ubg

with ``T = [M; I]``, ``t = [m; 0]`` and the rows after the dynamics (separating
half-planes, the soft roll bound, the terminal box: linear in X and Z) as general rows;
solved by DAQP warm-started from the shifted plan's active set, the full step taken (no
line search: what the next step's QP corrects, it corrects from the next state).

On a problem whose dynamics are linear and cost quadratic (the leader's on the hover
model), the one QP is the problem: the answer is the optimum (tests/unit/test_rti.py).
Without a plan to start from there is nothing to iterate on: :attr:`warm_only` asks the
OCP to converge its first solve with Ipopt.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from agents.gauss_newton import box_qp_optimal
from agents.solver_call import SolverCall


class RealTimeIteration:
    """One RTI step of ``problem`` (CasADi x/p/f/g, its ``n_dyn`` dynamics rows and state
    variables first), its cost split as ``least_squares`` (agents/ocp.py); called like the
    sparse problem's Ipopt, it answers with the full solution and Ipopt-like statistics."""

    warm_only = True
    """A cold solve (no shifted plan) is Ipopt's (AgentOCP.solve_problem)."""

    def __init__(self, problem: dict, least_squares: dict, n_dyn: int) -> None:
        x, p, f, g = problem["x"], problem["p"], problem["f"], problem["g"]
        residuals = ca.SX(least_squares["residuals"])  # the leader's: none
        rest = f - ca.sumsqr(residuals)  # quadratic: its Hessian is exact and constant
        jr = ca.jacobian(residuals, x)
        hessian = ca.hessian(rest, x)[0] + 2.0 * (jr.T @ jr)
        dyn, rows = g[:n_dyn], g[n_dyn:]
        self._n_dyn, self._n_rows, self._n = n_dyn, rows.numel(), x.numel()
        self._eval = SolverCall(
            ca.Function(
                "rti_linearisation",
                [x, p],
                [
                    dyn,
                    ca.densify(ca.jacobian(dyn, x)),
                    ca.gradient(f, x),
                    ca.densify(hessian),
                    rows,
                    ca.densify(ca.jacobian(rows, x)),
                ],
                ["x", "p"],
                ["gd", "jd", "grad", "h", "gr", "jr"],
            )
        )
        self._cost = SolverCall(ca.Function("rti_cost", [x, p], [f], ["x", "p"], ["f"]))
        nz = self._n - n_dyn
        self._qp = SolverCall(
            ca.conic(
                "rti_qp",
                "daqp",
                {"h": ca.Sparsity.dense(nz, nz), "a": ca.Sparsity.dense(self._n_rows, nz)},
                {"error_on_fail": False},
            )
        )
        self._stats: dict = {}

    def __call__(self, **args: np.ndarray) -> dict[str, np.ndarray]:
        """One step from the full problem's arguments (``x0`` the point linearised at)."""
        n, nx = self._n_dyn, self._n
        p = np.ravel(args["p"])
        lbx, ubx = np.ravel(args["lbx"]), np.ravel(args["ubx"])
        z = np.ravel(args["x0"]).copy()
        z[n:] = np.clip(z[n:], lbx[n:], ubx[n:])
        e = self._eval(x=z, p=p)
        jd = np.reshape(e["jd"], (n, nx), order="F")
        h = np.reshape(e["h"], (nx, nx), order="F")
        sens = np.linalg.solve(jd[:, :n], np.column_stack([jd[:, n:], np.ravel(e["gd"])]))
        t_map = np.vstack([-sens[:, :-1], np.eye(nx - n)])  # d(full) / dZ
        t_off = np.concatenate([-sens[:, -1], np.zeros(nx - n)])
        hc = t_map.T @ h @ t_map
        hc = 0.5 * (hc + hc.T)
        gc = t_map.T @ (h @ t_off + np.ravel(e["grad"]))
        qp = {
            "h": hc,
            "g": gc,
            "lbx": lbx[n:] - z[n:],
            "ubx": ubx[n:] - z[n:],
            "x0": np.zeros(nx - n),
            "lam_x0": np.ravel(args["lam_x0"])[n:],
        }
        if self._n_rows:
            jr = np.reshape(e["jr"], (self._n_rows, nx), order="F")
            a = jr @ t_map
            at = np.ravel(e["gr"]) + jr @ t_off
            qp |= {
                "a": a.ravel(order="F"),
                "lba": np.ravel(args["lbg"])[n:] - at,
                "uba": np.ravel(args["ubg"])[n:] - at,
                "lam_a0": np.ravel(args["lam_g0"])[n:],
            }
        sol = self._qp(**qp)
        d, lam = np.ravel(sol["x"]), np.ravel(sol["lam_x"])
        lam_rows = np.ravel(sol["lam_a"]) if self._n_rows else np.zeros(0)
        stationary_g = gc + (a.T @ lam_rows if self._n_rows else 0.0)
        ok = bool(np.all(np.isfinite(d))) and box_qp_optimal(hc, stationary_g, d, lam)
        full = z + t_map @ d + t_off
        full[n:] = np.clip(full[n:], lbx[n:], ubx[n:])  # a QP's tolerance past a bound
        self._stats = {
            "success": ok,
            "iter_count": 1,
            "return_status": "Solve_Succeeded" if ok else "QP_Failed",
            "feasible": ok,
        }
        return {
            "x": full,
            "f": np.atleast_1d(float(self._cost(x=full, p=p)["f"][0])),
            "g": np.zeros(n + self._n_rows),
            "lam_x": np.concatenate([np.zeros(n), lam]),
            "lam_g": np.concatenate([np.zeros(n), lam_rows]),
        }

    def stats(self) -> dict:
        return self._stats
