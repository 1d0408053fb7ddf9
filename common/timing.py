"""Durations summarised as every process reports them (the metrics' ``solve_ms``, the
plant's ``step_ms`` and ``bus_overhead_ms``, the benches)."""

from __future__ import annotations

import numpy as np


def timing_summary(samples_s: list[float] | np.ndarray) -> dict[str, float]:
    """Median, p95 and max of durations given in s, reported in ms."""
    a = np.asarray(samples_s, dtype=float) * 1e3
    if a.size == 0:
        return {}
    return {
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "max": float(np.max(a)),
    }
