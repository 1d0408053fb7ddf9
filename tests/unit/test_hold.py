"""The vehicle's own hold (common/hold.py): what the plant flies once an agent's plan is used up."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from common import scenario as scn
from common.hold import ROLL_LIMIT_RAD, Hold
from common.model import DPHI, PHI, VY, VZ, QuadrotorParams, continuous_model, discretise, step

DT = 0.05
# a vehicle flying off: lateral and vertical speed (m/s), tilt (rad), roll rate (rad/s)
STARTS = [
    np.array([0.0, vy, 1.0, vz, phi, dphi])
    for vy, vz, phi, dphi in itertools.product((-5.0, 0.0, 3.0), (-1.5, 0.8), (-0.7, 0.0, 0.4), (-0.3, 0.2))
]


def _vehicles() -> dict[str, QuadrotorParams]:
    paper = scn.load().vehicle.params()  # Table II: 0.31 rad/s^2 of roll acceleration
    strong = scn.load(scn.DEFAULT_SCENARIO.parent / "attitude-bound.toml").vehicle.params()  # 688 rad/s^2
    return {"paper": paper, "attitude-bound": strong}


def _fly(
    params: QuadrotorParams, x0: np.ndarray, seconds: float, hold: Hold | None
) -> tuple[np.ndarray, np.ndarray]:
    """States (n+1, 6) and inputs (n, 2) under the hold (None: hover thrust, zero torque)."""
    model = discretise(continuous_model(params), DT)
    n = round(seconds / DT)
    xs, us = [x0], []
    for _ in range(n):
        u = params.hover_input if hold is None else hold(xs[-1])
        xs.append(step(model, xs[-1], u))
        us.append(u)
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("name", ["paper", "attitude-bound"])
def test_the_hold_levels_and_stops_the_vehicle_from_any_start_within_its_bounds(name: str) -> None:
    params = _vehicles()[name]
    hold = Hold(params, DT)
    for x0 in STARTS:
        xs, us = _fly(params, x0, 120.0, hold)
        end = xs[-1]
        assert abs(end[VY]) < 1e-3 and abs(end[VZ]) < 1e-3, (name, x0, end)
        assert abs(end[PHI]) < 1e-4 and abs(end[DPHI]) < 1e-4, (name, x0, end)
        assert (us[:, 0] >= 0).all() and (us[:, 0] <= params.thrust_max_n).all()
        assert (np.abs(us[:, 1]) <= params.torque_max_n_m).all()
        # it never tilts further than it has to: its own limit, or the tilt it started with
        assert np.abs(xs[:, PHI]).max() <= max(ROLL_LIMIT_RAD, abs(x0[PHI]) + 0.3) + 1e-9


def test_hover_thrust_and_zero_torque_is_no_hold() -> None:
    """What the plant flew before: a tilted vehicle keeps its roll rate and accelerates away."""
    params = _vehicles()["paper"]
    x0 = np.array([0.0, 0.5, 1.0, 0.0, 0.3, 0.1])
    hover, _ = _fly(params, x0, 5.0, None)
    held, _ = _fly(params, x0, 5.0, Hold(params, DT))
    assert hover[-1, DPHI] == pytest.approx(0.1) and hover[-1, PHI] == pytest.approx(0.8)
    assert abs(hover[-1, VY]) > 20.0  # g times a growing tilt for 5 s
    assert abs(held[-1, VY]) < abs(hover[-1, VY]) / 4


def test_at_rest_the_hold_is_hover() -> None:
    params = QuadrotorParams()
    np.testing.assert_allclose(Hold(params, DT)(np.array([3.0, 0.0, 1.0, 0.0, 0.0, 0.0])), params.hover_input)
