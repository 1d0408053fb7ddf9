"""Each agent's state estimator: what it believes its own state is, from its own sensors
and the control it applied.  The do-mpc verb: ``step(measurement, applied_control) ->
estimate``.

- :class:`KalmanFilter`: the exact ZOH model the OCP plans with (``x+ = Ad x + Bd u + cd``,
  process noise ``Ed w``), measurements ``y = C x + v`` from the declared sensors.
- :class:`IdentityEstimator` (``estimator.kind = "none"``): the reading is the state; only
  where the sensors measure every state.

Covariances come from the scenario (common/scenario.py ``EstimatorSpec``): the model's
process noise on the rate rows (noise.sigma when process noise is on, never below
``process_floor``, times ``q_scale``) and each sensor's sigma in effect (never below
``measurement_floor``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common.hold import Hold, SpatialHold
from common.model import PROCESS_NOISE_ROWS, DiscreteModel, discretise, expm, nonlinear_step
from common.plugins import ESTIMATORS
from common.scenario import Scenario
from common.sensors import SensorModel
from common.vehicle import InputMap, Vehicle

JOIN_SIGMA = 1.0
"""Prior sigma of a state no sensor measures when an agent joins in flight (m/s, rad/s)."""
STEADY_STATE_ITERATIONS = 2000


class Estimator(Protocol):
    """What an agent's estimator does (an estimator plug-in returns one: common/plugins.py)."""

    def restart(self, y: np.ndarray) -> None:
        """Joining in flight: forget the past, start again from reading ``y`` (m,)."""

    def step(
        self,
        y: np.ndarray,
        applied: np.ndarray | None,
        intervals: int = 1,
        hold: Hold | None = None,
        later: np.ndarray | None = None,
        flown: bool = True,
    ) -> Estimate:
        """Update with reading ``y`` (m,) (SensorModel's rows, their units) taken ``intervals``
        control intervals after the last one; ``applied`` (nu,) (N, N m) was flown over the
        first of them, the plan's ``later`` rows (rows, 2) over the rest while they last,
        then the vehicle's ``hold`` of the state predicted (what the plant flies on missed
        ticks, common/hold.py).  ``flown`` False: the plant is not known to have flown
        ``applied`` (its control was not in by the tick); the inputs over the rest of a
        stall are never known."""
        ...


class EstimatorFactory(Protocol):
    """An estimator plug-in (group ``quad_formation.estimators``)."""

    def __call__(self, scenario: Scenario, x0: np.ndarray) -> Estimator: ...


@dataclass(frozen=True)
class Estimate:
    """What an agent believes at one step."""

    state: np.ndarray
    """(nx,) estimated state (SI units, the vehicle's layout: common/layout.py)."""
    covariance_diag: np.ndarray
    """(nx,) diagonal of the estimate's covariance (unit^2 per state)."""
    innovation: np.ndarray
    """(m,) measurement minus its prediction, in the rows' units."""
    disturbance: np.ndarray | None = None
    """(nx,) estimated w (the rate rows' acceleration bias, m/s^2 and rad/s^2), or None
    when the filter does not estimate one."""


class KalmanFilter:
    """A linear Kalman filter (predict with the applied control, then update with the
    reading); Joseph-form covariance update.

    With ``disturbance_cov`` it also estimates a slowly varying acceleration bias d on the
    rate rows (a random walk entering like the paper's w): the offset-free MPC estimator,
    whose d the OCP then plans with; it absorbs a plant that departs from the model.

    With ``input_cov`` an interval whose input is not known to be the one assumed (a
    control that missed its tick, a stall) adds ``B input_cov B'`` to the prediction's
    covariance: without it a wrong roll torque over a stall leaves a roll-rate error the
    filter, sure of its model, takes seconds to believe the IMU about."""

    def __init__(
        self,
        model: DiscreteModel,
        sensors: SensorModel,
        process_cov: np.ndarray,
        measurement_cov: np.ndarray,
        x0: np.ndarray,
        p0: np.ndarray | None = None,
        disturbance_cov: np.ndarray | None = None,
        input_cov: np.ndarray | None = None,
        noise_rows: tuple[int, ...] = PROCESS_NOISE_ROWS,
    ) -> None:
        """``process_cov`` (nx, nx) is the covariance of ``Ed w`` over one interval,
        ``measurement_cov`` (m, m) of v; ``x0`` the prior state of the first step and ``p0``
        its covariance (default: the filter's steady-state predicted covariance);
        ``disturbance_cov`` (d, d) the bias's random-walk covariance per interval, one per
        rate row ``noise_rows`` where w enters (the vehicle's layout's ``process_noise``);
        ``input_cov`` (nu, nu) of the flown input about the assumed one (N^2, N^2 m^2) over
        an interval whose input is not known."""
        self.model = model
        self.sensors = sensors
        self.nx = nx = model.Ad.shape[0]
        """The vehicle's states (6 in the plane, 12 in space); a bias, when estimated, after them."""
        self.noise_rows = tuple(noise_rows)
        nd = 0 if disturbance_cov is None else len(self.noise_rows)
        n = nx + nd
        self.A = np.eye(n)
        self.A[:nx, :nx] = model.Ad
        if nd:
            self.A[:nx, nx:] = model.Ed[:, list(self.noise_rows)]
        self.B = np.zeros((n, model.Bd.shape[1]))
        self.B[:nx] = model.Bd
        self.c = np.zeros(n)
        self.c[:nx] = model.cd
        self.C = np.hstack([sensors.C, np.zeros((len(sensors.observed), nd))])
        self.Q = np.zeros((n, n))
        self.Q[:nx, :nx] = process_cov
        if nd:
            self.Q[nx:, nx:] = disturbance_cov
        self.R = np.asarray(measurement_cov, dtype=float)
        u_cov = np.zeros((self.B.shape[1],) * 2) if input_cov is None else np.asarray(input_cov, dtype=float)
        self.Q_input = self.B @ u_cov @ self.B.T
        """What an interval of unknown input adds to the predicted covariance, (n, n)."""
        self._prior_x = np.concatenate([np.asarray(x0, dtype=float), np.zeros(nd)])
        self._prior_p = self.steady_state_prediction() if p0 is None else np.asarray(p0, dtype=float)
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None

    @property
    def estimates_disturbance(self) -> bool:
        return self.A.shape[0] > self.nx

    def steady_state_prediction(self) -> np.ndarray:
        """The predicted covariance the filter converges to (the discrete Riccati solution),
        by iterating the recursion from Q."""
        a, c = self.A, self.C
        p = self.Q.copy()
        for _ in range(STEADY_STATE_ITERATIONS):
            k = self.gain(p)
            p_next = a @ (p - k @ c @ p) @ a.T + self.Q
            # np.allclose(p_next, p, rtol=1e-13, atol=1e-18) for finite arrays, without its
            # generality's cost (most of this start-up loop's)
            if np.all(np.abs(p_next - p) <= 1e-18 + 1e-13 * np.abs(p)):
                return 0.5 * (p_next + p_next.T)
            p = p_next
        return 0.5 * (p + p.T)

    def gain(self, p_pred: np.ndarray) -> np.ndarray:
        """The Kalman gain for predicted covariance ``p_pred``, (n, m)."""
        s = self.C @ p_pred @ self.C.T + self.R
        return np.linalg.solve(s.T, (p_pred @ self.C.T).T).T

    def predict(self, x: np.ndarray, p: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One interval's prediction of the (augmented) state ``x`` and its covariance ``p``
        under input ``u`` (nu,) (N, N m): the discrete model."""
        return self.A @ x + self.B @ u + self.c, self.A @ p @ self.A.T + self.Q

    def restart(self, y: np.ndarray) -> None:
        """Joining in flight with no prior: measured states from the reading, the others 0
        with a wide prior (JOIN_SIGMA); the bias 0 with its steady-state spread."""
        n = self.A.shape[0]
        x = np.zeros(n)
        obs = list(self.sensors.observed)
        x[obs] = y
        p = np.eye(n) * JOIN_SIGMA**2
        p[obs, obs] = np.diag(self.R)
        p[self.nx :, self.nx :] = self._prior_p[self.nx :, self.nx :]
        self._prior_x, self._prior_p = x, p
        self.x = self.P = None

    def step(
        self,
        y: np.ndarray,
        applied: np.ndarray | None,
        intervals: int = 1,
        hold: Hold | None = None,
        later: np.ndarray | None = None,
        flown: bool = True,
    ) -> Estimate:
        """Update with reading ``y`` (m,) taken ``intervals`` control intervals after the last
        one, ``applied`` (nu,) (N, N m) having been applied over the first of them and, over
        the rest (a stall), the plan's ``later`` inputs (rows, 2) while they last, then
        ``hold`` of the predicted state: what the plant flies on missed ticks; the first
        call starts from the prior.
        ``flown`` False: ``applied`` may not have been flown; every interval of a stall after
        the first is taken as unknown too (``input_cov``)."""
        if self.x is None:
            x_pred, p_pred = self._prior_x, self._prior_p
        else:
            x_pred, p_pred = self.x, self.P
            later = np.zeros((0, 2)) if later is None else later
            for i in range(intervals):
                u = input_over(i, applied, later, hold, x_pred[: self.nx])
                x_pred, p_pred = self.predict(x_pred, p_pred, u)
                if i > 0 or not flown:
                    p_pred = p_pred + self.Q_input
        innovation = np.asarray(y, dtype=float) - self.C @ x_pred
        k = self.gain(p_pred)
        self.x = x_pred + k @ innovation
        ikc = np.eye(len(self.x)) - k @ self.C
        self.P = ikc @ p_pred @ ikc.T + k @ self.R @ k.T
        disturbance = None
        if self.estimates_disturbance:
            disturbance = np.zeros(self.nx)
            disturbance[list(self.noise_rows)] = self.x[self.nx :]
        nx = self.nx
        return Estimate(self.x[:nx].copy(), np.diag(self.P)[:nx].copy(), innovation, disturbance)


class ExtendedKalmanFilter(KalmanFilter):
    """``estimator.kind = "ekf"``: the Kalman filter of the nonlinear planar quadrotor
    (common/model.py's ``nonlinear_step``, the plant's own equations): each prediction
    integrates the nonlinear model, and the covariance goes through its Jacobian at the
    interval's midpoint, exp(J dt) with J = df/dx (thrust's direction turns with the roll:
    the linear model misses g (1 - cos phi) in z and the sin's curvature in y, 0.48 m/s^2
    at the attitude-bound scenario's pi/10).  The update, the bias and the stall handling
    are the linear filter's."""

    def __init__(self, params: Vehicle, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.params = params

    def predict(self, x: np.ndarray, p: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nx = self.nx
        state = x[:nx]
        x_next = x.copy()
        x_next[:nx] = nonlinear_step(state, u, np.zeros(nx), self.params, self.model.dt_s)
        if self.estimates_disturbance:  # the bias enters as in the linear filter
            x_next[:nx] += self.A[:nx, nx:] @ x[nx:]
        a = self.A.copy()
        a[:nx, :nx] = self.transition(state, u)
        return x_next, a @ p @ a.T + self.Q

    def transition(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state's transition matrix over one interval from ``x`` (nx,) under ``u``:
        exp(J dt), J the nonlinear model's Jacobian at the interval's midpoint (nx, nx): the
        attitude turns over the interval, and the midpoint takes that to second order."""
        dt = self.model.dt_s
        midpoint = 0.5 * (x + nonlinear_step(x, u, np.zeros(self.nx), self.params, dt))
        return expm(self.params.jacobian(midpoint, u) * dt)


class IdentityEstimator:
    """``estimator.kind = "none"``: fly on the raw reading (it must measure every state)."""

    def __init__(self, sensors: SensorModel) -> None:
        if sensors.unobserved:
            raise ValueError(f"estimator none: the sensors do not measure {', '.join(sensors.unobserved)}")
        self.sensors = sensors
        self._order = np.argsort(sensors.observed)
        self._var = sensors.sigma_in_effect[self._order] ** 2

    def restart(self, y: np.ndarray) -> None:
        """Nothing to forget."""

    def step(
        self,
        y: np.ndarray,
        applied: np.ndarray | None,
        intervals: int = 1,
        hold: Hold | None = None,
        later: np.ndarray | None = None,
        flown: bool = True,
    ) -> Estimate:
        state = np.asarray(y, dtype=float)[self._order]
        return Estimate(state, self._var.copy(), np.zeros(len(self._order)))


def input_over(
    i: int, applied: np.ndarray | None, later: np.ndarray, hold: Hold | SpatialHold | None, x: np.ndarray
) -> np.ndarray | None:
    """The input (nu,) (N, N m) the plant flew over the i-th interval since the last reading,
    from state ``x`` (nx,): ``applied`` first, then the plan's ``later`` rows while they
    last, then the vehicle's ``hold`` (plant/failsafe.py's rule); for an estimator
    predicting over a stall."""
    if i == 0 or hold is None:
        return applied
    return later[i - 1] if i - 1 < len(later) else hold(x)


def filter_covariances(scenario: Scenario, model: DiscreteModel) -> tuple[np.ndarray, np.ndarray]:
    """(Q, R): the process-noise covariance of one interval (nx, nx) and the measurement
    covariance (m, m) the scenario implies (module docstring)."""
    spec, noise = scenario.estimator, scenario.noise
    sigma_w = max(noise.sigma if noise.process else 0.0, spec.process_floor) * spec.q_scale
    w_var = np.zeros(model.Ad.shape[0])
    w_var[list(scenario.layout.process_noise)] = sigma_w**2
    q = model.Ed @ np.diag(w_var) @ model.Ed.T
    sigma_v = np.maximum(scenario.sensor_model().sigma_in_effect, spec.measurement_floor)
    return q, np.diag(sigma_v**2)


def build_estimator(scenario: Scenario, x0: np.ndarray) -> Estimator:
    """The estimator the scenario names (``estimator.kind``, a registered name:
    common/plugins.py), with prior state ``x0`` (nx,) at step 0."""
    factory: EstimatorFactory = ESTIMATORS.load(scenario.estimator.kind)
    return factory(scenario, x0)


def identity_estimator(scenario: Scenario, x0: np.ndarray) -> IdentityEstimator:
    """``estimator.kind = "none"``: the reading is the state (x0 is not needed)."""
    return IdentityEstimator(scenario.sensor_model())


def _filter_arguments(scenario: Scenario, x0: np.ndarray) -> tuple[tuple, dict]:
    """The arguments of :class:`KalmanFilter` the scenario implies: its exact ZOH model,
    sensors and covariances (module docstring), the bias's and an unknown input's."""
    params = scenario.vehicle.params()
    gain = np.diag(scenario.noise.process_gain_diag)
    model = discretise(params.hover_model(gain), scenario.time.dt_s)
    q, r = filter_covariances(scenario, model)
    sigma_d = scenario.estimator.disturbance_sigma
    rows = params.layout.process_noise
    d_cov = np.eye(len(rows)) * sigma_d**2 if sigma_d > 0 else None
    return (model, scenario.sensor_model(), q, r, x0), {
        "disturbance_cov": d_cov,
        "input_cov": unknown_input_cov(params),
        "noise_rows": rows,
    }


def kalman_filter(scenario: Scenario, x0: np.ndarray) -> KalmanFilter:
    """``estimator.kind = "kalman"``: the filter on the exact ZOH model, covariances from
    the scenario (module docstring)."""
    args, kwargs = _filter_arguments(scenario, x0)
    return KalmanFilter(*args, **kwargs)


def extended_kalman_filter(scenario: Scenario, x0: np.ndarray) -> ExtendedKalmanFilter:
    """``estimator.kind = "ekf"``: :class:`ExtendedKalmanFilter`, covariances as the linear
    filter's (the scenario's; the update's model is the same)."""
    args, kwargs = _filter_arguments(scenario, x0)
    return ExtendedKalmanFilter(scenario.vehicle.params(), *args, **kwargs)


def unknown_input_cov(params: Vehicle) -> np.ndarray:
    """The covariance (nu, nu) (N^2, N^2 m^2) of an input not known to have been flown: any
    input of the actuators' range, uniformly (in the plane thrust in [0, u1_max], torque in
    [-u2_max, u2_max]; in space each rotor in [0, its most]), about the one assumed: a
    variance of (half the range)^2 / 3 each scaled input, through the input map."""
    lower, upper = params.scaled_bounds
    g = InputMap.of(params.input_map)
    if g.scale is not None:  # each input its own range
        half_range = g.scale * (upper - lower) / 2
        return np.diag(half_range**2 / 3)
    return g.matrix @ np.diag(((upper - lower) / 2) ** 2 / 3) @ g.matrix.T
