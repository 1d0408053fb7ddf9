"""Seeded white Gaussian noise: one stream per agent and per kind.

Streams are independent of which kinds are switched on, so enabling localisation noise
does not change the process-noise realisation of the same seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.layout import PLANAR, Layout
from common.scenario import NoiseSpec


@dataclass
class AgentNoise:
    """The noise streams of one agent."""

    process: np.random.Generator
    localisation: np.random.Generator
    relative: np.random.Generator
    """The relative sensor's (range and bearing to the others)."""


def noise_streams(seed: int, agents: tuple[str, ...]) -> dict[str, AgentNoise]:
    """Independent generators per agent (in scenario order) and per kind, from ``seed``."""
    root = np.random.SeedSequence(seed)
    out = {}
    for agent, child in zip(agents, root.spawn(len(agents)), strict=True):
        # spawned children are numbered, so a third stream leaves the first two as they were
        proc, loc, rel = child.spawn(3)
        out[agent] = AgentNoise(*(np.random.default_rng(s) for s in (proc, loc, rel)))
    return out


def process_sample(rng: np.random.Generator, spec: NoiseSpec, layout: Layout = PLANAR) -> np.ndarray:
    """One held w for a control interval, (nx,) with entries on the layout's rate rows."""
    return process_sequence(rng, spec, 1, layout)[0]


def process_sequence(
    rng: np.random.Generator, spec: NoiseSpec, steps: int, layout: Layout = PLANAR
) -> np.ndarray:
    """``steps`` held process-noise samples at once, (steps, nx); same draws as repeated
    :func:`process_sample` calls."""
    w = np.zeros((steps, layout.nx))
    rows = list(layout.process_noise)
    w[:, rows] = rng.normal(spec.mean, spec.sigma, size=(steps, len(rows)))
    return w
