"""One quadrotor's brain: its optimal control problem and its process loop."""

import os

# One BLAS thread per process, set before numpy or CasADi load OpenBLAS: a mission already
# runs one process per agent on the cores, and the OCP's small factorisations gain nothing
# from more threads while their idle spinning steals time from the other agents.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
