"""A sparse matrix of fixed pattern whose nonzeros CasADi evaluates, multiplied by numpy.

The Jacobian of a follower's distance residuals in its states is sparse (each residual
reads one planned position: ``dim`` states) with a pattern fixed when the problem is
built; only its values change from one iterate to the next.  Condensed, it is multiplied
into the constant map from the inputs to the states (agents/gauss_newton.py): as a CSR
matrix of that pattern the product costs its nonzeros, not the dense matrix's size
(13-18 us against 59-65 us on a follower's problem in space, docs/results.md "In space").
The condensed rows after the dynamics are formed the same way (agents/condensed.py).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class SparsePattern:
    """An ``(n_rows, n_cols)`` matrix with nonzeros at ``(row[i], col[i])``, filled from a
    vector in that order (CasADi's: its nonzeros as ``get_triplet`` lists them); each
    position at most once."""

    def __init__(self, row: np.ndarray, col: np.ndarray, shape: tuple[int, int]) -> None:
        row, col = np.asarray(row, dtype=int), np.asarray(col, dtype=int)
        self._order = np.lexsort((col, row))  # CSR's: by row, then column
        indptr = np.concatenate([[0], np.cumsum(np.bincount(row, minlength=shape[0]))])
        self._matrix = sp.csr_matrix((np.zeros(row.size), col[self._order], indptr), shape=shape)
        if self._matrix.nnz != row.size or not self._matrix.has_canonical_format:
            raise ValueError("a sparse pattern holds each position once")

    @property
    def nnz(self) -> int:
        return self._matrix.nnz

    def filled(self, values: np.ndarray) -> sp.csr_matrix:
        """The matrix with ``values`` (in the pattern's order) as its nonzeros; the one
        matrix each call, overwritten by the next."""
        self._matrix.data[:] = values[self._order]
        return self._matrix
