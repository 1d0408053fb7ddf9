"""DAQP handed only the general rows that can bind.

In a swarm most separation rows are not posed: an other agent far away leaves the row
``0 . Gamma + s_j >= -1``, implied by its slack's bound ``s_j >= 0``.  A CasADi conic has a
fixed shape, so a solver built for all the problem's rows sets up and scans every one of
them: at N = 20 a follower's rows for its 8 nearest others are 240, of which about 64 are
posed, and its QP took 0.31 ms against 0.11 ms at N = 3 (60 rows, all posed).  A row the
box implies (its least and greatest values over the box within its bounds) changes
neither the feasible set nor the optimum, so it is left out: the family of conics is built
once, one per row count in steps of ``ROW_STEP``, and each solve goes to the smallest that
holds the rows kept, padded with empty rows bounded by nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from agents.solver_call import SolverCall

ROW_STEP = 16
"""The row counts of the conics built (and so the padding a solve may carry)."""
PACK_ABOVE_ROWS = 120
"""Problems of at most this many rows get one conic and every row (no test, no copy): at
N = 5 (120 rows, about 76 posed) packing broke even, and at N = 3 (60 rows) its tests and
copies cost more than the rows they leave out (the followers' ``gn`` 5-20 % slower, the
leader's ``daqp`` 18 %, ``bench.ocp --record``); at N = 10 (240 rows, about 68 posed) a
follower's QP took 0.16 ms against 0.29 ms."""


@dataclass(frozen=True)
class Packing:
    """Which of a problem's ``n_rows`` rows a solve keeps (ascending), and the size of the
    conic it goes to (the kept rows first, then empty ones)."""

    kept: np.ndarray
    size: int
    n_rows: int

    @property
    def whole(self) -> bool:
        """Every row kept, in a conic of their number: the problem's own arrays serve."""
        return self.size == self.n_rows == self.kept.size

    def take(self, values: np.ndarray) -> np.ndarray:
        """The kept entries (or rows) of the full ``values`` (n_rows, ...)."""
        values = np.asarray(values)
        return values if self.whole else values[self.kept]

    def pad(self, kept_values: np.ndarray, fill: float) -> np.ndarray:
        """The kept rows' ``kept_values`` (k, ...) padded with ``fill`` to the conic's size."""
        kept_values = np.asarray(kept_values, dtype=float)
        if kept_values.shape[0] == self.size:
            return kept_values
        out = np.full((self.size, *kept_values.shape[1:]), fill)
        out[: self.kept.size] = kept_values
        return out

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


_PADDING = {"a": 0.0, "lba": -np.inf, "uba": np.inf, "lam_a0": 0.0}
"""What an empty row of a padded conic holds: no coefficient, no bound, no multiplier."""


class PackedDaqp:
    """DAQP on a box QP with ``n_rows`` general rows in ``n`` variables, built once as a
    family of conics (0, ROW_STEP, 2 ROW_STEP, ... n_rows rows) of dense H and A.

    :meth:`packing_for` chooses the rows of one solve; :meth:`__call__` solves them with
    CasADi conic's arguments, the general rows' (``a``, ``lba``, ``uba``, ``lam_a0``) given
    for the kept rows only.  A constant Hessian may be bound once (:meth:`bind_hessian`).
    """

    def __init__(self, name: str, n: int, n_rows: int, step: int = ROW_STEP) -> None:
        self.packs = n_rows > PACK_ABOVE_ROWS
        """Whether solves are handed only the rows the box does not imply."""
        sizes = sorted({*range(0, n_rows, step), n_rows}) if self.packs else [n_rows]
        self.n_rows = n_rows
        self.whole = Packing(np.arange(n_rows), n_rows, n_rows)
        """Every row, in the conic of their number (a family that does not pack solves so)."""
        self._sizes = np.array(sizes)
        self._calls = {
            size: SolverCall(
                ca.conic(
                    f"{name}_{size}",
                    "daqp",
                    {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(size, n)},
                    {"error_on_fail": False},
                )
            )
            for size in sizes
        }
        self._last: SolverCall | None = None

    def bind_hessian(self, h: np.ndarray) -> None:
        """Give every conic the constant Hessian ``h`` once (kept by its bound buffer)."""
        for call in self._calls.values():
            call(h=h)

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
        size = int(self._sizes[np.searchsorted(self._sizes, kept.size)])
        return Packing(kept, size, self.n_rows)

    def __call__(self, packing: Packing, **args: np.ndarray) -> dict[str, np.ndarray]:
        """Solve the conic of ``packing``'s size.  The general rows' arguments are the kept
        rows' (``a`` (k, n), ``lba``, ``uba``, ``lam_a0`` (k,)): padded here with empty rows
        bounded by nothing, ``a`` passed column-major as CasADi holds a dense matrix's
        nonzeros; the answer's ``lam_a`` is the kept rows' (k,)."""
        if not packing.whole:
            for name, fill in _PADDING.items():
                if name in args:
                    args[name] = packing.pad(args[name], fill)
        if "a" in args:
            args["a"] = np.asarray(args["a"]).ravel(order="F")
        self._last = self._calls[packing.size]
        sol = self._last(**args)
        if not packing.whole:
            sol["lam_a"] = sol["lam_a"][: packing.kept.size]
        return sol

    def stats(self) -> dict:
        """The statistics of the last solve."""
        return self._last.stats() if self._last is not None else {}
