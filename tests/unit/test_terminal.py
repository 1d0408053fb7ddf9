"""The receding horizon's terminal weight (agents/terminal.py) against analytic results."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.terminal import (
    lqr_gain,
    peak_input,
    reach_weights,
    riccati,
    stage_weights,
    terminal_weight,
)
from common import scenario as scn
from common.layout import PLANAR
from common.model import NX, Y, Z, continuous_model, discretise


def _paper():
    s = scn.load()
    params = s.vehicle.params()
    return s, params, discretise(continuous_model(params), s.time.dt_s)


def test_the_scalar_riccati_equation_has_the_golden_ratio_for_its_root() -> None:
    """x+ = x + u, q = r = 1: p = 1 + p - p^2 / (1 + p), so p^2 = 1 + p."""
    p = riccati(np.eye(1), np.eye(1), np.eye(1), np.eye(1))
    assert p[0, 0] == pytest.approx((1 + np.sqrt(5)) / 2, rel=1e-12)


def test_the_paper_models_weight_solves_its_riccati_equation_and_stabilises() -> None:
    s, _params, m = _paper()
    q, r = stage_weights(s.cost, m.dt_s, True, 0, PLANAR)
    p = riccati(m.Ad, m.Bd, q, r)
    a, b = m.Ad, m.Bd
    residual = q + a.T @ p @ a - a.T @ p @ b @ np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a) - p
    assert np.abs(residual).max() < 1e-9 * np.abs(p).max()
    assert np.all(np.linalg.eigvalsh(p) > 0)
    closed = a - b @ lqr_gain(a, b, p, r)
    assert np.abs(np.linalg.eigvals(closed)).max() < 1.0


def test_the_weight_is_the_limit_of_the_finite_horizon_recursion() -> None:
    """An independent computation: the Riccati recursion from P = Q, run long, converges to it."""
    s, _params, m = _paper()
    q, r = stage_weights(s.cost, m.dt_s, True, 0, PLANAR)
    p = q.copy()
    a, b = m.Ad, m.Bd
    for _ in range(20000):
        p = q + a.T @ p @ a - a.T @ p @ b @ np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    np.testing.assert_allclose(riccati(a, b, q, r), p, rtol=1e-6, atol=1e-9)


def test_the_reach_makes_the_lqrs_response_from_it_peak_at_its_bound_and_no_lower() -> None:
    """R raised per input just enough: from the reach at rest the LQR's torque (along y) and
    thrust (along z) peak within their bounds, and with R 1 % lower past them."""
    s, params, m = _paper()
    q, r = stage_weights(s.cost, m.dt_s, True, 0, PLANAR)
    bounds = np.array(
        [min(params.thrust_max_n - params.hover_thrust_n, params.hover_thrust_n), params.torque_max_n_m]
    )
    raised = reach_weights(m, q, r, bounds, 2.0, PLANAR)
    for channel, axis in ((0, Z), (1, Y)):
        x0 = np.zeros(NX)
        x0[axis] = 2.0
        assert peak_input(m, q, raised, x0, channel) <= bounds[channel]
        lower = raised.copy()
        lower[channel, channel] *= 0.99
        assert peak_input(m, q, lower, x0, channel) > bounds[channel]


def test_diagonal_is_table_iis_p_and_an_agent_without_a_position_weight_keeps_it() -> None:
    s, params, m = _paper()
    diagonal = dataclasses.replace(s.cost, terminal="diagonal")
    np.testing.assert_array_equal(terminal_weight(diagonal, m, True, 0, params), np.eye(NX))
    alone = dataclasses.replace(s.cost, beta=0.0)  # a follower with no distance term, no slot weight
    np.testing.assert_array_equal(terminal_weight(alone, m, False, 2, params), np.diag(s.cost.p_diag))


def test_a_terminal_kind_not_known_names_the_field() -> None:
    with pytest.raises(scn.ScenarioError, match=r"cost\.terminal"):
        scn.load(overrides={"cost.terminal": "quadratic"})
