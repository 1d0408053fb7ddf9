"""The quadrotor in space (common/spatial_model.py) against analytic results: hover is an
equilibrium, the linearisation is the model's Jacobian and decouples into its four chains,
the YZ-plane restriction is the paper's planar model, and the rotors' mixer."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from common import model as planar
from common import spatial_model as sm

PARAMS = sm.SpatialParams()


def _jacobians(x: np.ndarray, u: np.ndarray, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of the nonlinear rates in x and u."""
    a = np.zeros((sm.NX, sm.NX))
    b = np.zeros((sm.NX, sm.NU))
    for j in range(sm.NX):
        e = np.zeros(sm.NX)
        e[j] = h
        a[:, j] = (sm.nonlinear_rates(x + e, u, PARAMS) - sm.nonlinear_rates(x - e, u, PARAMS)) / (2 * h)
    for j in range(sm.NU):
        e = np.zeros(sm.NU)
        e[j] = h * PARAMS.hover_thrust_n
        b[:, j] = (sm.nonlinear_rates(x, u + e, PARAMS) - sm.nonlinear_rates(x, u - e, PARAMS)) / (2 * e[j])
    return a, b


def test_level_hover_is_an_equilibrium_anywhere_and_at_any_heading() -> None:
    x = np.zeros(sm.NX)
    x[[sm.PX, sm.PY, sm.PZ, sm.PSI]] = [3.0, -2.0, 1.5, 0.7]
    np.testing.assert_allclose(sm.nonlinear_rates(x, PARAMS.hover_input, PARAMS), 0.0, atol=1e-15)


def test_the_hover_model_is_the_jacobian_of_the_nonlinear_one_at_hover() -> None:
    lin = sm.hover_model(PARAMS)
    a, b = _jacobians(np.zeros(sm.NX), PARAMS.hover_input)
    np.testing.assert_allclose(lin.A, a, atol=1e-6)
    np.testing.assert_allclose(lin.B, b, rtol=1e-6, atol=1e-6)
    assert lin.A[sm.VX, sm.THETA] == PARAMS.gravity_m_s2 and lin.A[sm.VY, sm.PHI] == -PARAMS.gravity_m_s2


def test_the_hover_model_decouples_into_its_four_chains() -> None:
    lin = sm.hover_model(PARAMS)
    chains = list(sm.CHAINS.values())
    assert sorted(i for states, _ in chains for i in states) == list(range(sm.NX))
    assert sorted(i for _, inputs in chains for i in inputs) == list(range(sm.NU))
    for states, inputs in chains:
        others = [i for i in range(sm.NX) if i not in states]
        assert not lin.A[np.ix_(states, others)].any() and not lin.A[np.ix_(others, states)].any()
        assert not lin.B[np.ix_(others, list(inputs))].any()


def test_the_exact_zoh_of_the_hover_model_is_its_flow_over_the_interval() -> None:
    lin = sm.hover_model(PARAMS)
    disc = planar.discretise(lin, 0.05)
    rng = np.random.default_rng(0)
    x0, u = (
        rng.normal(size=sm.NX) * 0.1,
        PARAMS.hover_input + rng.normal(size=sm.NU) * [1e-2, 1e-6, 1e-6, 1e-6],
    )
    flow = planar.rk4(lambda s: lin.A @ s + lin.B @ u + lin.c, x0, 0.05, 2000)
    np.testing.assert_allclose(disc.Ad @ x0 + disc.Bd @ u + disc.cd, flow, rtol=1e-10, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    y=st.floats(-5, 5),
    z=st.floats(-5, 5),
    vy=st.floats(-3, 3),
    vz=st.floats(-3, 3),
    phi=st.floats(-1.2, 1.2),
    p=st.floats(-5, 5),
    thrust=st.floats(0.0, 0.5),
    tau=st.floats(-1e-5, 1e-5),
)
def test_the_yz_plane_restriction_is_the_papers_planar_quadrotor(
    y: float, z: float, vy: float, vz: float, phi: float, p: float, thrust: float, tau: float
) -> None:
    paper = planar.QuadrotorParams()
    spatial = sm.SpatialParams.from_planar(paper)
    x2 = np.array([y, vy, z, vz, phi, p])
    u2 = np.array([thrust, tau])
    x = np.zeros(sm.NX)
    x[list(sm.PLANAR_STATES)] = x2
    u = np.zeros(sm.NU)
    u[list(sm.PLANAR_INPUTS)] = u2
    rates = sm.nonlinear_rates(x, u, spatial)
    np.testing.assert_allclose(
        rates[list(sm.PLANAR_STATES)], planar.nonlinear_rates(x2, u2, paper), atol=1e-12
    )
    others = [i for i in range(sm.NX) if i not in sm.PLANAR_STATES]
    assert np.all(rates[others] == 0.0)  # it stays in the plane


def test_the_mixer_shares_hover_equally_and_maps_back() -> None:
    f = PARAMS.rotor_thrusts(PARAMS.hover_input)
    np.testing.assert_allclose(f, PARAMS.hover_thrust_n / 4)
    assert PARAMS.within_rotor_limits(PARAMS.hover_input)
    u = np.array([0.3, 2e-4, -1e-4, 3e-5])
    np.testing.assert_allclose(PARAMS.mixer @ PARAMS.rotor_thrusts(u), u, rtol=1e-12, atol=1e-15)
    # a roll torque (tau_x > 0, the left side up) comes from the left rotors (3 and 4)
    roll = PARAMS.rotor_thrusts(PARAMS.hover_input + [0.0, 1e-4, 0.0, 0.0])
    assert roll[2] > roll[0] and roll[3] > roll[1]
    assert not PARAMS.within_rotor_limits([5 * PARAMS.rotor_thrust_max_n, 0.0, 0.0, 0.0])


def test_parameters_that_cannot_hover_are_refused_with_the_field() -> None:
    import pytest

    with pytest.raises(ValueError, match="rotor_thrust_max_n"):
        sm.SpatialParams(rotor_thrust_max_n=0.05)
    with pytest.raises(ValueError, match="izz_kg_m2"):
        sm.SpatialParams(izz_kg_m2=-1.0)
