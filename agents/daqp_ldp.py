"""DAQP handed the least-distance form of a QP, formed by LAPACK and BLAS.

DAQP solves ``min 1/2 x'H x + g'x  s.t.  lower <= x <= upper, lba <= A x <= uba`` as the
least-distance problem ``min 1/2 |u|^2  s.t.  lower' <= M u <= upper'`` of ``u = R x +
R^-T g`` (``H = R'R``), ``M = [R^-1; A R^-1]``: the factorisation and ``M`` are its setup,
almost all of a solve here, and its own loops form them row by row.  Formed by LAPACK's
Cholesky and one triangular solve for every column at once, and handed to DAQP with no
Hessian (its least-distance problem as it is), the same answer (to 1e-10) took 0.26 ms a
call against 0.71 ms through CasADi's ``conic`` on a follower's QPs in space (132
variables, 108 rows) and 0.08 ms against 0.13 ms in the plane (66 and 68): the whole
solves' ratios are ``python -m bench.ocp --record``'s.  A constant Hessian's factor is
formed once (:meth:`LeastDistanceQP.bind_hessian`).

The multipliers of the least-distance problem's rows are the QP's (the rows are the same
constraints in other variables), with CasADi's sign: negative at a lower bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np
from scipy.linalg import lapack

INFINITY = 1e30
"""DAQP's infinity (its ``DAQP_INF``): a bound beyond it is no bound."""
_ACTIVE = 1
"""DAQP's sense of an inequality in the starting active set (its warm start) ..."""
_LOWER = 2
"""... at its lower bound (added to ``_ACTIVE``)."""
WARM_START_TOL = 1e-6
"""A multiplier below this fraction of the largest (or of 1) starts its constraint
inactive: an interior-point answer (Ipopt's, after a takeover) holds a tiny multiplier
for every constraint, and DAQP started with all of them active spends its iterations
dropping them (the helix followers' problems recorded from Ipopt: 4.7 ms a solve against
1.7 ms)."""


@dataclass(frozen=True)
class QpAnswer:
    """A QP's solution ``x`` and multipliers (CasADi's sign): of the box ``lam_x`` (n,) and
    of the general rows ``lam_a`` (m,); ``cost`` is ``1/2 x'H x + g'x``."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_a: np.ndarray
    cost: float


class LeastDistanceQP:
    """DAQP on box QPs in ``n`` variables with any number of general rows, each handed its
    least-distance form; a constant Hessian may be bound once (:meth:`bind_hessian`)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._bound: tuple[np.ndarray, np.ndarray] | None = None  # (H, L^-1) of a constant H
        self._rhs: dict[int, np.ndarray] = {}  # by row count: [I, A', g], I filled once
        self._bound_rows: dict[int, np.ndarray] = {}  # by row count: [R^-1; A R^-1], R^-1 filled once

    def bind_hessian(self, h: np.ndarray) -> None:
        """Factorise the constant Hessian ``h`` (n, n) once, for every later solve without one."""
        h = np.asarray(h, dtype=float)
        self._bound = (h, _inverse_factor(h))
        self._bound_rows.clear()

    def _right_hand_sides(self, m: int) -> np.ndarray:
        """The (n, n + m + 1) array ``[I, A', g]`` of ``m`` rows, its identity written once."""
        rhs = self._rhs.get(m)
        if rhs is None:
            rhs = self._rhs[m] = np.zeros((self.n, self.n + m + 1), order="F")
            rhs[:, : self.n] = np.eye(self.n)
        return rhs

    def _rows_of_bound(self, m: int) -> np.ndarray:
        """The (n + m, n) array ``[R^-1; A R^-1]`` of the bound Hessian for ``m`` rows, its
        ``R^-1`` written once."""
        rows = self._bound_rows.get(m)
        if rows is None:
            rows = self._bound_rows[m] = np.zeros((self.n + m, self.n))
            rows[: self.n] = self._bound[1].T
        return rows

    def solve(
        self,
        g: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        lam_x: np.ndarray | None = None,
        a: np.ndarray | None = None,
        lba: np.ndarray | None = None,
        uba: np.ndarray | None = None,
        lam_a: np.ndarray | None = None,
        h: np.ndarray | None = None,
    ) -> QpAnswer | None:
        """The optimum, warm-started from the active set of the multipliers given; ``h``
        (default: the bound one) must be positive definite.  None when ``h`` is not, or
        when DAQP reports no optimum (infeasible, cycling, its iteration limit)."""
        n = self.n
        if a is None:
            a, lba, uba = np.zeros((0, n)), np.zeros(0), np.zeros(0)
        a = np.asarray(a, dtype=float).reshape(-1, n)
        if h is None:
            if self._bound is None:
                raise ValueError("no Hessian given and none bound")
            h, l_inv = self._bound
            m_rows = self._rows_of_bound(a.shape[0])
            np.matmul(a, m_rows[:n], out=m_rows[n:])
            v = l_inv @ g
        else:
            h = np.asarray(h, dtype=float)
            # h is symmetric: its transpose is the Fortran-ordered array LAPACK takes, uncopied
            lower_factor, info = lapack.dpotrf(h.T, lower=1, clean=1)
            if info != 0:
                return None  # not positive definite
            # one triangular solve gives L^-1, L^-1 A' and L^-1 g at once
            rhs = self._right_hand_sides(a.shape[0])
            rhs[:, n:-1] = a.T
            rhs[:, -1] = g
            solved, info = lapack.dtrtrs(lower_factor, rhs, lower=1)
            if info != 0:
                return None
            m_rows, v = np.ascontiguousarray(solved[:, :-1].T), solved[:, -1]
            l_inv = solved[:, :n]
        shift = m_rows @ v
        hi = np.minimum(np.concatenate([upper, uba]) + shift, INFINITY)
        lo = np.maximum(np.concatenate([lower, lba]) + shift, -INFINITY)
        start = np.concatenate(
            [
                np.zeros(n) if lam_x is None else lam_x,
                np.zeros(a.shape[0]) if lam_a is None else lam_a,
            ]
        )
        u, _, flag, info = daqp.solve(None, None, m_rows, hi, lo, _warm_sense(start))
        if flag <= 0:
            return None
        x = l_inv.T @ (np.asarray(u) - v)
        lam = np.asarray(info["lam"], dtype=float)
        return QpAnswer(x, lam[:n], lam[n:], float(0.5 * x @ h @ x + g @ x))


def _inverse_factor(h: np.ndarray) -> np.ndarray:
    """``L^-1`` of ``h = L L'`` (raises numpy's LinAlgError when ``h`` is not positive definite)."""
    lower_factor = np.linalg.cholesky(h)
    return np.linalg.solve(lower_factor, np.eye(h.shape[0]))  # once per solver: no need for speed


def _warm_sense(start: np.ndarray) -> np.ndarray:
    """DAQP's senses of a start from multipliers ``start``: active on the side of its sign."""
    floor = WARM_START_TOL * max(1.0, float(np.max(np.abs(start), initial=0.0)))
    sense = np.where(start > floor, _ACTIVE, np.where(start < -floor, _ACTIVE + _LOWER, 0))
    return sense.astype(np.intc)
