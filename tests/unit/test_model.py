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
