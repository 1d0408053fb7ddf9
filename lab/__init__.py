"""Tools that attack or shape a mission from outside it: an attacker program, a network lab."""

import common  # noqa: F401  one BLAS thread per process (common/__init__.py)
