"""One BLAS thread per process, set by each entry point (never on import).

A mission already runs one process per agent on the cores: the OCP's small factorisations
gain nothing from more threads while their idle spinning steals time from the other
agents, and a threaded product of matrices rounds differently from a single-threaded one,
so the single-process closed loop and the distributed agents would compute two answers
(tests/integration/test_mission.py; docs/decisions.md).
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""What a BLAS library reads when it loads: CasADi loads Ipopt's after start, and children
inherit them."""


def single_threaded_blas() -> None:
    """Every BLAS this process has loaded, or will load, and its children's: one thread,
    unless the environment already says how many (a variable set empty says nothing).
    Raises ValueError naming ``OPENBLAS_NUM_THREADS`` when it is not a positive integer."""
    for name in THREAD_VARIABLES:
        if not os.environ.get(name, "").strip():
            os.environ[name] = "1"
    value = os.environ["OPENBLAS_NUM_THREADS"]
    try:
        threads = int(value)
    except ValueError:
        threads = 0
    if threads < 1:
        raise ValueError(
            f"OPENBLAS_NUM_THREADS={value!r}: a positive number of BLAS threads, or unset for one"
        )
    threadpool_limits(limits=threads, user_api="blas")
