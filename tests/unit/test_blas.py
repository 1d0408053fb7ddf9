"""BLAS threads (runtime/blas.py): set by the entry points, never by an import."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

PROBE = """
import json, os
import numpy
from threadpoolctl import threadpool_info
import agents.estimator, agents.ocp, quad_formation

def seen():
    threads = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
    return {"env": os.environ.get("OPENBLAS_NUM_THREADS"), "threads": threads}

before = seen()
from runtime.blas import single_threaded_blas
single_threaded_blas()
print(json.dumps({"before": before, "after": seen()}))
"""


def test_importing_the_product_leaves_blas_alone_and_the_entry_points_call_sets_one_thread() -> None:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout)
    assert seen["before"]["env"] is None  # an import changes nothing
    assert seen["after"]["env"] == "1"
    assert seen["after"]["threads"] and set(seen["after"]["threads"]) == {1}


def test_an_empty_thread_variable_means_one_thread_and_a_malformed_one_is_named() -> None:
    from runtime.blas import single_threaded_blas

    keep = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    try:
        os.environ["OPENBLAS_NUM_THREADS"] = ""
        single_threaded_blas()
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
        for bad in ("two", "0", "-3"):
            os.environ["OPENBLAS_NUM_THREADS"] = bad
            with pytest.raises(ValueError, match="OPENBLAS_NUM_THREADS"):
                single_threaded_blas()
    finally:
        for k, v in keep.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
