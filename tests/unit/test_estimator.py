"""The agents' Kalman filter against independent references, and its statistical honesty."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.estimator import IdentityEstimator, KalmanFilter, build_estimator
from common import scenario as scn
from common.model import NX, Y, Z
from plant.sim import Plant


def _dare_filter(a: np.ndarray, c: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The filter's steady predicted covariance P = A P A' - A P C' (C P C' + R)^-1 C P A' + Q,
    from the stable invariant subspace of the symplectic matrix (the control DARE with
    A -> A', B -> C'), independent of the filter's own recursion."""
    at, b = a.T, c.T
    ait = np.linalg.inv(at).T  # (A')^-T = A^-1
    g = b @ np.linalg.solve(r, b.T)
    z = np.block([[at + g @ ait @ q, -g @ ait], [-ait @ q, ait]])
    vals, vecs = np.linalg.eig(z)
    stable = vecs[:, np.abs(vals) < 1.0]
    n = a.shape[0]
    assert stable.shape[1] == n
    p = np.real(stable[n:] @ np.linalg.inv(stable[:n]))
    return 0.5 * (p + p.T)


@pytest.fixture(scope="module")
def both() -> scn.Scenario:
    """Process and sensor noise on, the filter's covariances matched to them."""
    return scn.load(overrides={"noise.kind": "both"})


def test_steady_state_gain_equals_the_discrete_riccati_solution(both: scn.Scenario) -> None:
    kf = build_estimator(both, both.initial_states()["leader"])
    p_ref = _dare_filter(kf.model.Ad, kf.C, kf.Q, kf.R)
    p = kf.steady_state_prediction()
    np.testing.assert_allclose(p, p_ref, rtol=1e-6, atol=1e-12)
    k_ref = p_ref @ kf.C.T @ np.linalg.inv(kf.C @ p_ref @ kf.C.T + kf.R)
    np.testing.assert_allclose(kf.gain(p), k_ref, rtol=1e-6, atol=1e-10)
    # the time-varying filter settles on the same gain
    x = both.initial_states()["leader"]
    for _ in range(400):
        kf.step(kf.C @ x, both.vehicle.params().hover_input)
    p_pred = kf.model.Ad @ kf.P @ kf.model.Ad.T + kf.Q
    np.testing.assert_allclose(kf.gain(p_pred), k_ref, rtol=1e-6, atol=1e-10)


def test_on_a_noiseless_plant_the_estimate_converges_to_the_truth() -> None:
    s = scn.load(overrides={"noise.kind": "none"})
    plant = Plant(s)
    hover = s.vehicle.params().hover_input
    controls = {a: hover + np.array([0.01, 1e-7]) for a in s.agents.ids}  # climb and roll a little
    kf = build_estimator(s, s.initial_states()["f1"])
    kf.restart(plant.measure()["f1"])  # no prior: the velocities start 0.5 m/s off
    errors = []
    for _ in range(200):
        est = kf.step(plant.measure()["f1"], controls["f1"])
        errors.append(np.abs(est.state - plant.states["f1"]).max())
        plant.step(controls)
    assert errors[0] > 0.1
    assert max(errors[-20:]) < 1e-6


def test_estimation_error_stays_within_its_predicted_covariance() -> None:
    """NEES over Monte Carlo runs at a fixed step: with the filter's model matched to the
    plant, M runs' summed e' P^-1 e is chi-square with 6 M degrees of freedom.  The two-sided
    99 % interval is tested, so a correct filter fails on 1 % of random seeds; these three
    seeds are fixed."""
    s = scn.load(overrides={"noise.kind": "both", "estimator.q_scale": 1.0})  # matched to the plant
    hover = s.vehicle.params().hover_input
    runs, steps = 150, 40
    dof = NX * runs
    lo, hi = dof - 2.576 * np.sqrt(2 * dof), dof + 2.576 * np.sqrt(2 * dof)  # normal approx. of chi2
    for seed in (1, 2, 3):
        nees = 0.0
        for run in range(runs):
            sc = dataclasses.replace(s, seed=seed * 1000 + run)
            plant = Plant(sc)
            kf = build_estimator(sc, sc.initial_states()["leader"])
            for _ in range(steps):
                plant.step({a: hover for a in s.agents.ids})  # hover, with process noise
                est = kf.step(plant.measure()["leader"], hover)
            e = plant.states["leader"] - est.state
            nees += float(e @ np.linalg.solve(kf.P, e))
        assert lo < nees < hi, (seed, nees, lo, hi)
    assert s.noise.process and s.noise.localisation and est.innovation.shape == (4,)


def test_identity_estimator_refuses_sensors_that_miss_states() -> None:
    s = scn.load()
    with pytest.raises(ValueError, match="vy, vz"):
        IdentityEstimator(s.sensor_model())
    with pytest.raises(scn.ScenarioError) as info:
        scn.load(overrides={"estimator.kind": "none"})
    assert info.value.path == "estimator.kind" and "vy, vz" in str(info.value)
    raw = scn.load(overrides={"estimator.kind": "none", "sensors.set": "full_state", "noise.kind": "none"})
    ident = build_estimator(raw, raw.initial_states()["leader"])
    x = np.arange(6.0)
    np.testing.assert_array_equal(ident.step(x, None).state, x)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"sensors.set": "gps"}, "sensors.set"),
        ({"sensors.set": "custom"}, "sensors.devices"),
        (
            {"sensors.set": "custom", "sensors.devices": [{"name": "a", "states": ["yy"], "sigma": [1.0]}]},
            "sensors.devices[0].states[0]",
        ),
        (
            {
                "sensors.set": "custom",
                "sensors.devices": [{"name": "a", "states": ["y"], "sigma": [1.0, 2.0]}],
            },
            "sensors.devices[0].sigma",
        ),
        (
            {
                "sensors.set": "custom",
                "sensors.devices": [
                    {"name": "a", "states": ["y"], "sigma": [1.0]},
                    {"name": "b", "states": ["y", "z"], "sigma": [1.0, 1.0]},
                ],
            },
            "sensors.devices[1].states",
        ),
        ({"sensors.imu_sigma": [0.1]}, "sensors.imu_sigma"),
        ({"estimator.kind": "particle"}, "estimator.kind"),
        ({"estimator.q_scale": 0.0}, "estimator.q_scale"),
        ({"plant.model": "rigid"}, "plant.model"),
    ],
)
def test_sensor_and_estimator_validation_names_the_field(change: dict, field: str) -> None:
    with pytest.raises(scn.ScenarioError) as info:
        scn.load(overrides=change)
    assert info.value.path == field, str(info.value)


def test_a_custom_sensor_set_is_what_the_plant_publishes_and_the_filter_inverts() -> None:
    devices = [
        {"name": "fix", "states": ["z", "y"], "sigma": [0.1, 0.3]},
        {"name": "gyro", "states": ["dphi"], "sigma": [0.01]},
    ]
    s = scn.load(overrides={"sensors.set": "custom", "sensors.devices": devices, "noise.kind": "none"})
    model = s.sensor_model()
    assert model.observed == (Z, Y, 5)
    reading = Plant(s).measure()["f1"]
    x0 = s.initial_states()["f1"]
    np.testing.assert_array_equal(reading, x0[[Z, Y, 5]])
    kf = build_estimator(s, x0)
    assert isinstance(kf, KalmanFilter) and kf.C.shape == (3, NX)
    np.testing.assert_allclose(kf.step(reading, None).state, x0, atol=1e-12)


def test_a_constant_acceleration_bias_is_estimated_and_absorbed() -> None:
    """Offset-free estimation: a plant pushed by a constant w that the model does not have.
    With ``disturbance_sigma`` the filter learns w and tracks the state; without, it lags."""
    from common.model import continuous_model, discretise, step

    bias = np.array([0.0, 0.3, 0.0, -0.2, 0.0, 0.1])
    position_error = {}
    for sigma_d in (0.0, 0.01):
        s = scn.load(overrides={"noise.kind": "localisation", "estimator.disturbance_sigma": sigma_d})
        plant_model = discretise(continuous_model(s.vehicle.params()), s.time.dt_s)
        x = s.initial_states()["leader"]
        hover = s.vehicle.params().hover_input
        kf = build_estimator(s, x)
        rng = np.random.default_rng(7)
        late = []
        for k in range(400):
            est = kf.step(s.sensor_model().measure(x, rng.standard_normal(NX)), hover)
            if k >= 300:
                late.append(np.abs(est.state[[Y, Z]] - x[[Y, Z]]).max())
            x = step(plant_model, x, hover, bias)
        position_error[sigma_d] = float(np.mean(late))
        if sigma_d:
            np.testing.assert_allclose(est.disturbance, bias, atol=0.05)
        else:
            assert est.disturbance is None
    assert position_error[0.01] < 0.1 < position_error[0.0], position_error


def _after_a_wrong_torque(flown: bool, stall: int) -> float:
    """The roll-rate error (rad/s) 10 readings after the plant flew full torque where the
    filter assumed none: over one interval (``stall`` 1) or over a stall of ``stall``
    intervals, the filter told (``flown`` False) or not that its input was not flown."""
    s = scn.load()  # the paper's noise; the IMU reads roll and roll rate
    params = s.vehicle.params()
    plant = Plant(s)
    kf = build_estimator(s, s.initial_states()["f1"])
    hover, wrong = params.hover_input, params.hover_input + np.array([0.0, params.torque_max_n_m])
    for _ in range(100):  # settled: the filter is sure of its model
        kf.step(plant.measure()["f1"], hover)
        plant.step({a: hover for a in s.agents.ids})
    for _ in range(stall):
        plant.step({a: wrong for a in s.agents.ids})
    est = kf.step(plant.measure()["f1"], hover, stall, None, later=np.tile(hover, (stall, 1)), flown=flown)
    for _ in range(10):
        plant.step({a: hover for a in s.agents.ids})
        est = kf.step(plant.measure()["f1"], hover)
    return abs(est.state[5] - plant.states["f1"][5])


def test_an_input_not_known_to_be_flown_widens_the_prediction_and_the_imu_is_believed() -> None:
    """A control that missed its tick, or a stall: the filter does not know what the plant
    flew, and says so (KalmanFilter's input_cov), so the next readings correct it at once."""
    told = _after_a_wrong_torque(flown=False, stall=1)
    untold = _after_a_wrong_torque(flown=True, stall=1)
    full = 0.05 * np.pi / 10  # what one interval of full torque does to the roll rate
    assert untold > 0.8 * full  # sure of its model, it barely believes the gyro (sigma 0.02 rad/s)
    assert told < untold / 3  # down to what 10 gyro readings can tell
    assert _after_a_wrong_torque(flown=True, stall=20) < 0.05 * 20 * full  # a stall is never known


def test_an_input_known_to_be_flown_changes_nothing() -> None:
    s = scn.load()
    x0 = s.initial_states()["f1"]
    with_cov, without = build_estimator(s, x0), build_estimator(s, x0)
    without.Q_input = np.zeros_like(without.Q_input)
    rng = np.random.default_rng(4)
    u = s.vehicle.params().hover_input
    for _ in range(30):
        y = s.sensor_model().C @ x0 + 0.1 * rng.standard_normal(len(s.sensor_model().observed))
        a, b = with_cov.step(y, u), without.step(y, u)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.covariance_diag, b.covariance_diag)


def test_the_nonlinear_jacobian_at_hover_is_the_linearisation() -> None:
    from common.model import QuadrotorParams, continuous_model, nonlinear_jacobian

    p = QuadrotorParams()
    at_hover = nonlinear_jacobian(np.zeros(NX), p.hover_input, p)
    np.testing.assert_allclose(at_hover, continuous_model(p).A, rtol=0, atol=1e-12)


def test_the_ekf_predicts_the_nonlinear_vehicle_and_its_jacobian_matches_finite_differences() -> None:
    """Its mean is the plant's own step; its covariance goes through exp(J dt), which is the
    RK4 step's Jacobian to 2e-3 (central differences; J at the interval's midpoint)."""
    from common.model import nonlinear_step

    ab = scn.DEFAULT_SCENARIO.parent / "attitude-bound.toml"
    s = scn.load(ab, {"estimator.kind": "ekf", "noise.kind": "none"})
    params, dt = s.vehicle.params(), s.time.dt_s
    ekf = build_estimator(s, s.initial_states()["f1"])
    x = np.array([0.1, 0.4, 1.0, -0.2, 0.3, 0.5])
    u = np.array([1.1 * params.hover_thrust_n, 1e-4])
    n = len(ekf.A)
    xa = np.concatenate([x, np.zeros(n - NX)])
    x_next, _ = ekf.predict(xa, np.zeros((n, n)), u)
    np.testing.assert_allclose(x_next[:NX], nonlinear_step(x, u, np.zeros(NX), params, dt), atol=1e-12)

    def stepped(e: np.ndarray) -> np.ndarray:
        return nonlinear_step(x + e, u, np.zeros(NX), params, dt)

    h = 1e-6
    fd = np.column_stack([(stepped(h * e) - stepped(-h * e)) / (2 * h) for e in np.eye(NX)])
    np.testing.assert_allclose(ekf.transition(x, u), fd, atol=2e-3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_on_the_nonlinear_vehicle_the_ekf_estimates_where_the_linear_filter_cannot(seed: int) -> None:
    """Attitude-bound, localisation noise, the nonlinear plant: the linear filter's model
    misses g (1 - cos phi); the EKF's does not (bench.quality, seeds 0-9: 0.063 m against
    0.211 m, median estimation error)."""
    from common.model import POSITION
    from mission.closed_loop import run_closed_loop

    errors = {}
    for kind in ("kalman", "ekf"):
        s = scn.load(
            scn.DEFAULT_SCENARIO.parent / "attitude-bound.toml",
            {"estimator.kind": kind, "plant.model": "nonlinear", "seed": seed, "time.duration_s": 4.0},
        )
        r = run_closed_loop(s)
        err = np.concatenate(
            [r.estimates[a][:, list(POSITION)] - r.states[a][:-1, list(POSITION)] for a in s.agents.ids]
        )
        errors[kind] = float(np.sqrt(np.mean(err**2)))
    assert errors["ekf"] < 0.6 * errors["kalman"], errors
