"""Benchmarks: each prints one JSON document (docs/results.md quotes them)."""

import common  # noqa: F401  one BLAS thread per process (common/__init__.py)
