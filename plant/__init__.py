"""The physical world: the simulator of ground truth, its noise and the sensors' readings."""

import os

# One BLAS thread per process (see agents/__init__.py): the plant shares the cores with the
# agents.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
