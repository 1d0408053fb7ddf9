"""The physical world: the simulator with its noise, and the logger that scores the mission."""

import os

# One BLAS thread per process (see agents/__init__.py): the plant and the logger share the
# cores with the agents.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
