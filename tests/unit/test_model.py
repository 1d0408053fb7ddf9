"""The exact ZOH discretisation against closed-form solutions of the hover model."""

from __future__ import annotations

import numpy as np
import pytest

from common.model import (
    QuadrotorParams,
    continuous_model,
    discretise,
    expm,
    hover_rollout,
    step,
)

P = QuadrotorParams()


def analytic(x0: np.ndarray, u: np.ndarray, w: np.ndarray, t: float) -> np.ndarray:
    """Closed-form state after t s under inputs and noise held constant (polynomials in t)."""
    g, m, ixx = P.gravity_m_s2, P.mass_kg, P.ixx_kg_m2
    y, vy, z, vz, phi, dphi = x0
    a_phi = u[1] / ixx + w[5]
    a_z = u[0] / m - g + w[3]
    phi_t = phi + dphi * t + a_phi * t**2 / 2
    vy_t = vy + w[1] * t - g * (phi * t + dphi * t**2 / 2 + a_phi * t**3 / 6)
    y_t = y + vy * t + w[1] * t**2 / 2 - g * (phi * t**2 / 2 + dphi * t**3 / 6 + a_phi * t**4 / 24)
    return np.array([y_t, vy_t, z + vz * t + a_z * t**2 / 2, vz + a_z * t, phi_t, dphi + a_phi * t])


@pytest.mark.parametrize("dt", [0.01, 0.05, 0.2, 1.0])
def test_zoh_matches_closed_form(dt: float) -> None:
    rng = np.random.default_rng(1)
    model = discretise(continuous_model(P), dt)
    for _ in range(20):
        x0 = rng.normal(size=6)
        u = np.array([rng.uniform(0, P.thrust_max_n), rng.uniform(-1, 1) * P.torque_max_n_m])
        w = np.zeros(6)
        w[[1, 3, 5]] = rng.normal(0, 0.2, 3)
        np.testing.assert_allclose(step(model, x0, u, w), analytic(x0, u, w, dt), rtol=1e-12, atol=1e-12)


def test_hover_is_an_equilibrium() -> None:
    model = discretise(continuous_model(P), 0.05)
    x0 = np.array([1.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(step(model, x0, P.hover_input), x0, atol=1e-15)
    rollout = hover_rollout(model, np.array([0.0, 0.5, 1.0, 0.25, 0.0, 0.0]), 30)
    np.testing.assert_allclose(rollout[-1, [0, 2]], [0.5 * 1.5, 1.0 + 0.25 * 1.5], atol=1e-13)


def test_expm_of_a_rotation_generator() -> None:
    theta = 2.3
    m = np.array([[0.0, -theta], [theta, 0.0]])
    expected = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    np.testing.assert_allclose(expm(m), expected, atol=1e-13)


def test_noise_gain_scales_the_noise_input() -> None:
    k = np.diag([1, 2, 1, 3, 1, 4.0])
    model = discretise(continuous_model(P, k), 0.05)
    base = discretise(continuous_model(P), 0.05)
    np.testing.assert_allclose(model.Ed, base.Ed @ k, atol=1e-15)


def test_bad_parameters_are_named() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        QuadrotorParams(mass_kg=-1.0)
    with pytest.raises(ValueError, match="dt_s"):
        discretise(continuous_model(P), 0.0)


def test_nonlinear_plant_step_is_within_1e_9_of_the_exact_solution() -> None:
    """RK4 with the plant's substeps against the exact flow: with the roll held level the
    motion is a closed-form parabola; with the roll turning, a 4096-step reference."""
    from common.model import nonlinear_step

    p = QuadrotorParams()
    dt = 0.05
    u = np.array([1.1 * p.hover_thrust_n, 0.0])
    kw = np.array([0, 0.3, 0, -0.2, 0, 0.0])
    x0 = np.array([0.1, 0.5, 1.0, -0.2, 0.15, 0.0])
    a_y = -(u[0] / p.mass_kg) * np.sin(x0[4]) + kw[1]
    a_z = (u[0] / p.mass_kg) * np.cos(x0[4]) - p.gravity_m_s2 + kw[3]
    exact = x0 + np.array(
        [x0[1] * dt + 0.5 * a_y * dt**2, a_y * dt, x0[3] * dt + 0.5 * a_z * dt**2, a_z * dt, 0, 0]
    )
    np.testing.assert_allclose(nonlinear_step(x0, u, kw, p, dt), exact, rtol=0, atol=1e-12)
    # turning: full torque and roll noise, far from hover
    u = np.array([1.2 * p.hover_thrust_n, -p.torque_max_n_m])
    kw = np.array([0, 0.2, 0, 0.2, 0, 0.2])
    x0 = np.array([0.0, 1.0, 1.0, 0.3, 0.4, -2.0])
    fine = nonlinear_step(x0, u, kw, p, dt, substeps=4096)
    assert np.abs(nonlinear_step(x0, u, kw, p, dt) - fine).max() < 1e-9


def test_nonlinear_plant_agrees_with_the_linearisation_near_hover() -> None:
    """The linear model is the nonlinear one's first order: near hover they differ by
    second-order terms in the roll (the thrust's cos phi and sin phi - phi)."""
    from common.model import nonlinear_step

    p = QuadrotorParams()
    dt = 0.05
    lin = discretise(continuous_model(p), dt)
    gaps = []
    for phi in (1e-3, 1e-2):
        x0 = np.array([0.0, 0.5, 1.0, 0.0, phi, 0.0])
        u = p.hover_input
        gaps.append(np.abs(nonlinear_step(x0, u, np.zeros(6), p, dt) - step(lin, x0, u)).max())
        assert gaps[-1] < 0.6 * p.gravity_m_s2 * phi**2 * dt  # vz loses g phi^2 / 2 over dt
    assert 90 < gaps[1] / gaps[0] < 110  # second order in the roll
