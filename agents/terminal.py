"""The receding horizon's terminal weight: the cost-to-go of the agent's own unconstrained LQR.

Table II's P = I6 belongs to the paper's open-loop problem over the whole 10 s mission
(``formation paper`` keeps it).  A 1.5 s window that ends on so small a weight is only
locally stable: an agent displaced a few metres plans to arrive fast, with a speed and a
roll its bounded torque cannot take back, and diverges (docs/reliability.md, "Coming back
from a distance").  The standard remedy is the infinite-horizon cost-to-go of the
unconstrained problem at the window's end: the solution P of the discrete algebraic
Riccati equation of the agent's exact ZOH model with its own running cost,

    P = Q + A' P A - A' P B (R + B' P B)^-1 B' P A,

with Q = dt diag(position weight, 0, position weight, 0, attitude_diag) and
R = dt diag(r_diag) (the OCP's running terms are integrated with dt).  The leader's
position weight is Q of Table II; a follower's is its running slot weight plus beta times
half its neighbour count: the Gauss-Newton Hessian of its distance terms at its slot,
averaged over directions (two neighbours 60 degrees apart give eigenvalues 1.5 and 0.5
times beta; the average, beta, is what this takes).

That cost-to-go alone does not widen the region of attraction (measured: from 4 m the
loop still diverges, bench/recovery.py): with Table II's R the unconstrained LQR reverses
a roll at once, while the torque bound (Ixx pi / 10) takes seconds to, so the window's end
looks cheap from states the vehicle cannot stop from.  So R is raised per input until the
LQR's own response from ``cost.terminal_reach_m`` off its place (at rest, along y for the
torque, along z for the thrust) stays within that input's bound: the cost-to-go of a
controller the vehicle can fly from that far (a low-gain design, Lin and Saberi's
semi-global stabilisation of saturated chains of integrators).  The running cost keeps
Table II's R.

``cost.terminal = "diagonal"`` flies P = diag(``cost.p_diag``) instead.
"""

from __future__ import annotations

import numpy as np

from common.layout import Layout
from common.model import DiscreteModel
from common.scenario import CostSpec
from common.vehicle import Vehicle


def riccati(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """The stabilising solution P of the discrete algebraic Riccati equation.

    Structure-preserving doubling (Chu, Fan, Lin 2005: quadratic convergence, no
    eigendecomposition), then Riccati iterations from it until the equation's residual is
    at ``tol`` of P's size.

    Parameters
    ----------
    a, b : (n, n), (n, m) arrays
        The discrete model x+ = a x + b u.
    q, r : (n, n), (m, m) arrays
        Symmetric weights, q >= 0 with (a, q) detectable, r > 0.

    Raises
    ------
    ValueError
        If the doubling does not converge (no stabilising solution).
    """
    n = a.shape[0]
    g = b @ np.linalg.solve(r, b.T)
    ak, gk, hk = a.copy(), g.copy(), q.copy()
    for _ in range(100):
        w = np.eye(n) + gk @ hk
        a_next = ak @ np.linalg.solve(w, ak)
        g_next = gk + ak @ np.linalg.solve(w, gk @ ak.T)
        h_next = hk + ak.T @ hk @ np.linalg.solve(w, ak)
        done = np.linalg.norm(h_next - hk) <= 1e-14 * np.linalg.norm(h_next)
        ak, gk, hk = a_next, g_next, (h_next + h_next.T) / 2
        if done:
            break
    else:
        raise ValueError("riccati: the doubling did not converge (no stabilising solution)")
    p = hk
    for _ in range(1000):
        p_next = q + a.T @ p @ a - a.T @ p @ b @ np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        p_next = (p_next + p_next.T) / 2
        if np.abs(p_next - p).max() <= tol * np.abs(p_next).max():
            return p_next
        p = p_next
    return p


def lqr_gain(a: np.ndarray, b: np.ndarray, p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """K of u = -K x for the cost-to-go ``p``: (R + B' P B)^-1 B' P A."""
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


def stage_weights(
    cost: CostSpec, dt_s: float, leader: bool, n_neighbours: int, layout: Layout
) -> tuple[np.ndarray, np.ndarray]:
    """(Q (nx, nx), R (nu, nu)): the agent's running cost per step as an LQR's weights."""
    weights = cost.q_diag if leader else (cost.slot_weight + cost.beta * n_neighbours / 2,) * layout.dim
    q = np.zeros((layout.nx, layout.nx))
    q[layout.position, layout.position] = weights
    q[layout.attitude, layout.attitude] = cost.attitude_diag
    return dt_s * q, dt_s * np.diag(cost.r_diag)


def _weighs_position(q: np.ndarray, layout: Layout) -> bool:
    return bool(np.all(q[layout.position, layout.position] > 0))


RESPONSE_STEPS = 4000
"""How long the LQR's response is followed for its peak input (steps: 200 s at dt 50 ms)."""
SETTLE_BLOCK = 64
"""Steps of a response between two tests of whether it has settled (the response ends
at the first settled step all the same)."""


def response(
    model: DiscreteModel, q: np.ndarray, r: np.ndarray, x0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The LQR (q, r) flown from ``x0`` until it has settled (a millionth of where it
    started) or for :data:`RESPONSE_STEPS`: its states (K, 6) and inputs about hover (K, 2)."""
    a, b = model.Ad, model.Bd
    k = lqr_gain(a, b, riccati(a, b, q, r), r)
    closed = a - b @ k
    x = np.asarray(x0, dtype=float)
    settled = 1e-6 * np.abs(x).max()
    states = [x]
    while len(states) < RESPONSE_STEPS:
        # the settling test a block of steps at a time (the steps themselves one by one,
        # as ever): a test a step was most of an agent's build
        block = []
        for _ in range(min(SETTLE_BLOCK, RESPONSE_STEPS - len(states))):
            x = closed @ x
            block.append(x)
        done = np.flatnonzero(np.abs(np.array(block)).max(axis=1) < settled)
        if done.size:
            states += block[: done[0] + 1]
            break
        states += block
    xs = np.array(states)
    return xs, -xs @ k.T


def peak_input(model: DiscreteModel, q: np.ndarray, r: np.ndarray, x0: np.ndarray, channel: int) -> float:
    """The largest |u[channel]| (N or N m, about hover) of the LQR (q, r) flown from ``x0``."""
    return float(np.abs(response(model, q, r, x0)[1][:, channel]).max())


def reach_weights(
    model: DiscreteModel, q: np.ndarray, r: np.ndarray, bounds: np.ndarray, reach_m: float, layout: Layout
) -> np.ndarray:
    """R raised per input (``layout.reach``: thrust along z, in the plane the torque along
    y) until the LQR's response from ``reach_m`` (m) off, at rest, peaks within ``bounds``
    (N, N m about hover); the least such R by bisection on its logarithm."""
    r = r.copy()
    for channel, axis in layout.reach:
        x0 = np.zeros(layout.nx)
        x0[axis] = reach_m
        scaled = r.copy()
        if peak_input(model, q, scaled, x0, channel) <= bounds[channel]:
            continue
        lo, hi = 0.0, 30.0  # log10 of the factor on R[channel, channel]
        for _ in range(40):
            mid = (lo + hi) / 2
            scaled[channel, channel] = r[channel, channel] * 10.0**mid
            if peak_input(model, q, scaled, x0, channel) <= bounds[channel]:
                hi = mid
            else:
                lo = mid
        r[channel, channel] *= 10.0**hi
    return r


def terminal_weight(
    cost: CostSpec, model: DiscreteModel, leader: bool, n_neighbours: int, params: Vehicle
) -> np.ndarray:
    """The (nx, nx) terminal weight P of one agent's OCP, by ``cost.terminal``.

    A role whose running cost leaves a position unweighted (a follower with no neighbour
    and no slot weight) gets the diagonal P: there is no cost-to-go to take.
    """
    if cost.terminal == "diagonal":
        return np.diag(cost.p_diag)
    layout = params.layout
    q, r = stage_weights(cost, model.dt_s, leader, n_neighbours, layout)
    if not _weighs_position(q, layout):
        return np.diag(cost.p_diag)
    if cost.terminal_reach_m > 0:
        r = reach_weights(model, q, r, params.input_margins(), cost.terminal_reach_m, layout)
    return riccati(model.Ad, model.Bd, q, r)


def stoppable_limits(
    cost: CostSpec, model: DiscreteModel, params: Vehicle, leader: bool, n_neighbours: int
) -> np.ndarray | None:
    """The stoppable terminal box's half-widths on the layout's ``stop`` states (in the
    plane vy m/s, vz m/s, phi rad, phi' rad/s), or None without one
    (``cost.terminal_set = "none"``, or no reach).

    The box is the largest speed, roll and roll rate of the reach LQR's own response
    (:func:`reach_weights`: the LQR that stays within the input bounds from
    ``cost.terminal_reach_m`` off its place, at rest, along y and along z): the states a
    controller the vehicle can fly passes through on its way back from that far, so a
    window that ends inside the box ends where the bounded inputs can still stop.  Near
    the reference (noise, small steps) it is not active, and the terminal weight alone acts.
    """
    if cost.terminal_set == "none" or cost.terminal_reach_m <= 0:
        return None
    layout = params.layout
    q, r = stage_weights(cost, model.dt_s, leader, n_neighbours, layout)
    if not _weighs_position(q, layout):
        return None
    r = reach_weights(model, q, r, params.input_margins(), cost.terminal_reach_m, layout)
    peak = np.zeros(layout.nx)
    for axis in layout.position:
        x0 = np.zeros(layout.nx)
        x0[axis] = cost.terminal_reach_m
        peak = np.maximum(peak, np.abs(response(model, q, r, x0)[0]).max(axis=0))
    return peak[list(layout.stop)]
