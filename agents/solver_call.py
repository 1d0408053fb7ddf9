"""Calling a CasADi solver without its Python argument conversion.

``Function.__call__`` with numpy arrays converts every input to a ``DM`` and every output
back, about 0.4 ms for an agent's OCP (its 8 inputs and 6 outputs of a few hundred
numbers): a fifth of a warm 1.7 ms solve.  ``Function.buffer`` binds numpy arrays to the
solver once; a call then only copies the new values in and the results out.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class SolverCall:
    """``fn`` evaluated through bound buffers; ``stats()`` is the last call's."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self._buffer, self._evaluate = fn.buffer()
        self._inputs = {fn.name_in(i): np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())}
        self._outputs = {fn.name_out(i): np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())}
        for i in range(fn.n_in()):
            self._buffer.set_arg(i, memoryview(self._inputs[fn.name_in(i)]))
        for i in range(fn.n_out()):
            self._buffer.set_res(i, memoryview(self._outputs[fn.name_out(i)]))

    def __call__(self, **inputs: np.ndarray) -> dict[str, np.ndarray]:
        """Evaluate with ``inputs`` by name (a missing one keeps its previous value); returns
        copies of every output, flat."""
        for name, value in inputs.items():
            self._inputs[name][:] = np.ravel(value)
        self._evaluate()
        return {name: out.copy() for name, out in self._outputs.items()}

    def stats(self) -> dict:
        """The solver's statistics of the last call (the buffer's own memory, not ``fn``'s)."""
        return self._buffer.stats()
