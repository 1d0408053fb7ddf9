"""One quadrotor's brain: its optimal control problem and its process loop."""

import common  # noqa: F401  one BLAS thread per process (common/__init__.py)
