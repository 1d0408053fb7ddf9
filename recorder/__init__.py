"""The recorder: the logger that scores the mission against ground truth, the flight log,
the scene and live view of it, a viewer client, the metrics and their tables."""

import common  # noqa: F401  one BLAS thread per process (common/__init__.py)
