"""What every process shares: model, scenario, reference, formation geometry, wire schema, bus."""

import os

# One BLAS thread per process, set before numpy or CasADi load OpenBLAS (every package of
# the product imports this one first): a mission already runs one process per agent on the
# cores, the OCP's small factorisations gain nothing from more threads while their idle
# spinning steals time from the other agents, and a threaded product of matrices rounds
# differently from a single-threaded one, so the single-process closed loop and the
# distributed agents would compute two answers (tests/integration/test_mission.py).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
