"""Missions end to end: the single-process closed loop, the paper's experiment, the launcher
of the distributed runtime and the ``formation`` command line."""

import common  # noqa: F401  one BLAS thread per process (common/__init__.py)
