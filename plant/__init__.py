"""The physical world: the simulator of ground truth, its noise and the sensors' readings."""

import common  # noqa: F401  one BLAS thread per process (common/__init__.py)
