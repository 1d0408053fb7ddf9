"""Zenoh's thread pools sized for a mission: one reading and one writing thread a process,
set by each entry point (never on import).

A mission runs a process per agent, each with its own Zenoh runtime, on a few cores.
Zenoh sizes its pools for one process owning the machine (``rx-0`` .. ``rx-3`` and two
``tx``); at N = 20 on two cores those threads only take turns, and one of each cut the
mission's CPU a step by about a fifth (`formation up --agents 20 --formation wedge
--leader-method daqp --follower-method gn`, the processes' own accounts, alternated
runs).  Our subscriber callbacks run on the reading thread and hold the GIL, so more of
them never read in parallel anyway.
"""

from __future__ import annotations

import os

RUNTIME_VARIABLE = "ZENOH_RUNTIME"
"""What Zenoh reads when its runtime starts (the first session opened); children inherit it."""
MISSION_RUNTIME = "(rx: (worker_threads: 1), tx: (worker_threads: 1))"


def few_zenoh_threads() -> None:
    """This process's Zenoh runtime, and its children's: one reading and one writing thread,
    unless the environment already says otherwise.  Call before the first session opens."""
    os.environ.setdefault(RUNTIME_VARIABLE, MISSION_RUNTIME)
