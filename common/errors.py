"""The errors that stop a process before it can fly, and the exit code each one gives.

One table for every entry point (the three processes and ``formation``), so a bad input
exits the same way wherever it is met.
"""

from __future__ import annotations


class SetupError(RuntimeError):
    """Something outside the program keeps it from starting: a bus that cannot be opened,
    a peer that never answers, a compiler that is missing.  Exit code 2, one line."""


class PeerTimeout(SetupError, TimeoutError):
    """A process this one needs (the plant serving the scenario) never answered."""


class MissionAborted(SetupError):
    """The mission cannot fly: the plant gave up on its start (someone never joined) or
    left before the end.  Every process stops with one line."""


USAGE_EXIT = 2
"""Bad input (scenario, flags, environment): one line on stderr, no traceback."""
INTERRUPTED_EXIT = 130
