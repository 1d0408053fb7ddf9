"""bench/safety.py's arithmetic: the swap's recovery time."""

from __future__ import annotations

import numpy as np
import pytest

from bench.safety import RECOVERED_M, recovery_s
from common import scenario as scn
from common.model import NX


def _states_with_error(sc: scn.Scenario, error_until_s: float, error_m: float) -> dict[str, np.ndarray]:
    """The triangle held exactly, except f1 pushed ``error_m`` away from everyone until
    ``error_until_s``."""
    steps, dt = sc.time.steps, sc.time.dt_s
    geometry = sc.formation_geometry(None, 10.0)
    states = {}
    for a in sc.agents.ids:
        x = np.zeros((steps + 1, NX))
        x[:, [0, 2]] = geometry.offset(a) if a != sc.leader else 0.0
        states[a] = x
    late = np.arange(steps + 1) * dt <= error_until_s
    states["f1"][late, 0] -= error_m  # straight back: every f1 edge grows
    return states


@pytest.mark.parametrize("until_s", [4.0, 5.5, 7.0])
def test_recovery_is_when_the_sliding_rms_stays_under_the_threshold(until_s: float) -> None:
    sc = scn.load(scn.DEFAULT_SCENARIO.parent / "swap.toml")
    got = recovery_s(sc, _states_with_error(sc, until_s, 0.3), 4.0)
    # the 1 s window still sees the error for a while after it ends
    assert until_s - 4.0 <= got <= until_s - 4.0 + 1.0
    assert recovery_s(sc, _states_with_error(sc, 0.0, 0.0), 4.0) == 0.0
    assert RECOVERED_M == 0.07
