"""DAQP handed only the general rows that can bind.

In a swarm most separation rows are not posed: an other agent far away leaves the row
``0 . Gamma + s_j >= -1``, implied by its slack's bound ``s_j >= 0``.  DAQP sets up and scans
every row it is handed: at N = 20 a follower's rows for its 8 nearest others are 240, of which about 64 are
posed, and its QP took 0.31 ms against 0.11 ms at N = 3 (60 rows, all posed).  A row the
box implies (its least and greatest values over the box within its bounds) changes
neither the feasible set nor the optimum, so it is left out, and DAQP is handed the rows
kept (in its least-distance form, agents/daqp_ldp.py, which takes any number of rows).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.daqp_ldp import LeastDistanceQP, Reach

PACK_ABOVE_ROWS = 120
"""Problems of at most this many rows are solved with every row (no test, no copy): at
N = 5 (120 rows, about 76 posed) packing broke even, and at N = 3 (60 rows) its tests and
copies cost more than the rows they leave out (the followers' ``gn`` 5-20 % slower, the
leader's ``daqp`` 18 %, ``bench.ocp --record``); at N = 10 (240 rows, about 68 posed) a
follower's QP took 0.16 ms against 0.29 ms."""


@dataclass(frozen=True)
class Packing:
    """Which of a problem's ``n_rows`` rows a solve keeps (ascending)."""

    kept: np.ndarray
    n_rows: int

    @property
    def size(self) -> int:
        """How many rows the solve is handed: the kept ones."""
        return self.kept.size

    @property
    def whole(self) -> bool:
        """Every row kept: the problem's own arrays serve."""
        return self.kept.size == self.n_rows

    def take(self, values: np.ndarray) -> np.ndarray:
        """The kept entries (or rows) of the full ``values`` (n_rows, ...)."""
        values = np.asarray(values)
        return values if self.whole else values[self.kept]

    def unpack(self, kept_values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """The full (n_rows,) vector of the kept rows' ``kept_values``, ``fill`` elsewhere."""
        if self.whole:
            return kept_values
        out = np.full(self.n_rows, fill)
        out[self.kept] = kept_values
        return out


def implied_by_box(
    a: np.ndarray, a0: np.ndarray, lower: np.ndarray, upper: np.ndarray, lbx: np.ndarray, ubx: np.ndarray
) -> np.ndarray:
    """Which rows ``lower <= A x + a0 <= upper`` (A (m, n)) of those that read only variables
    open on a side (slacks) hold at every ``x`` of the box ``lbx <= x <= ubx``: their least
    and greatest values over the box (interval arithmetic, exact for one row) within their
    bounds.  A row reading a variable bounded on both sides is never reported (testing it
    would cost more than leaving it out saves: a posed separation row reads positions)."""
    bounded = np.isfinite(lbx) & np.isfinite(ubx)
    out = ~np.any(a[:, bounded] != 0.0, axis=1)
    if not out.any():
        return out
    rows = np.flatnonzero(out)
    sub, lo, hi = a[np.ix_(rows, ~bounded)], lbx[~bounded], ubx[~bounded]
    pos, neg = np.where(sub > 0.0, sub, 0.0), np.where(sub < 0.0, sub, 0.0)
    lo_f, hi_f = np.isfinite(lo), np.isfinite(hi)
    lo0, hi0 = np.where(lo_f, lo, 0.0), np.where(hi_f, hi, 0.0)
    least = a0[rows] + pos @ lo0 + neg @ hi0
    greatest = a0[rows] + pos @ hi0 + neg @ lo0
    least[(pos[:, ~lo_f] != 0.0).any(axis=1) | (neg[:, ~hi_f] != 0.0).any(axis=1)] = -np.inf
    greatest[(pos[:, ~hi_f] != 0.0).any(axis=1) | (neg[:, ~lo_f] != 0.0).any(axis=1)] = np.inf
    out[rows] = (least >= lower[rows]) & (greatest <= upper[rows])
    return out


class PackedDaqp:
    """DAQP on a box QP with ``n_rows`` general rows in ``n`` variables, in its
    least-distance form (agents/daqp_ldp.py).

    :meth:`packing_for` chooses the rows of one solve; :meth:`__call__` solves them with
    CasADi conic's arguments, the general rows' (``a``, ``lba``, ``uba``, ``lam_a0``) given
    for the kept rows only.  A constant Hessian may be bound once (:meth:`bind_hessian`).
    """

    def __init__(self, n: int, n_rows: int) -> None:
        self.packs = n_rows > PACK_ABOVE_ROWS
        """Whether solves are handed only the rows the box does not imply."""
        self.n_rows = n_rows
        self.whole = Packing(np.arange(n_rows), n_rows)
        """Every row (a family that does not pack solves so)."""
        self._qp = LeastDistanceQP(n)
        self._stats: dict = {}

    def bind_hessian(self, h: np.ndarray) -> None:
        """Factorise the constant Hessian ``h`` once, for every solve given none."""
        self._qp.bind_hessian(h)

    def forget(self) -> None:
        """Forget what the last solves found (agents/daqp_ldp.py ``LeastDistanceQP.forget``)."""
        self._qp.forget()

    def packing_for(
        self,
        a: np.ndarray,
        a0: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
    ) -> Packing:
        """The packing of the rows ``lower <= A x + a0 <= upper`` that the box ``lbx <= x <= ubx``
        does not imply (every row when this family does not pack)."""
        if not self.packs:
            return self.whole
        return self.packing(~implied_by_box(a, a0, lower, upper, lbx, ubx))

    def packing(self, keep: np.ndarray) -> Packing:
        """The packing of the rows where ``keep`` (n_rows,) is true."""
        if not self.packs:
            raise ValueError(f"{self.n_rows} rows are solved whole (PACK_ABOVE_ROWS)")
        kept = np.flatnonzero(keep)
        return Packing(kept, self.n_rows)

    def __call__(
        self, packing: Packing, reach: Reach | None = None, **args: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Solve with CasADi conic's arguments by name (``h`` unless bound, ``g``, ``lbx``,
        ``ubx``, ``lam_x0``; with rows the kept rows' ``a`` (k, n), ``lba``, ``uba``,
        ``lam_a0``), handed only the constraints within ``reach`` when given
        (agents/daqp_ldp.py); its answer's ``x``, ``lam_x``, ``lam_a`` (the kept rows') and ``cost``,
        NaN when DAQP found no optimum (its statistics say so: :meth:`stats`), and whether the
        solve checked the KKT conditions at it (``kkt_checked``)."""
        n, k = self._qp.n, packing.kept.size
        rows = k > 0 and "a" in args
        got = self._qp.solve(
            np.ravel(args["g"]),
            np.ravel(args["lbx"]),
            np.ravel(args["ubx"]),
            np.ravel(args["lam_x0"]) if "lam_x0" in args else None,
            np.reshape(args["a"], (k, n)) if rows else None,
            np.ravel(args["lba"]) if rows else None,
            np.ravel(args["uba"]) if rows else None,
            np.ravel(args["lam_a0"]) if rows and "lam_a0" in args else None,
            h=args.get("h"),
            reach=reach,
        )
        self._stats = {"success": got is not None, "return_status": "optimal" if got else "failed"}
        if got is None:
            nan = np.full(n, np.nan)
            return {
                "x": nan,
                "lam_x": nan,
                "lam_a": np.full(k, np.nan),
                "cost": np.array([np.nan]),
                "kkt_checked": False,
            }
        return {
            "x": got.x,
            "lam_x": got.lam_x,
            "lam_a": got.lam_a,
            "cost": np.array([got.cost]),
            "kkt_checked": got.kkt_checked,
        }

    def stats(self) -> dict:
        """The statistics of the last solve: ``success`` and ``return_status``."""
        return self._stats
