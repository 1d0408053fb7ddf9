"""The recorder: the logger that scores the mission against ground truth, the flight log,
the scene and live view of it, a viewer client, the metrics and their tables."""

import os

# One BLAS thread per process (see agents/__init__.py): the logger shares the cores with
# the plant and the agents.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
