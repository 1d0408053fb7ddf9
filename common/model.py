"""The paper's planar quadrotor, linearised at hover, and its exact discretisation.

State ``x = [y, y', z, z', phi, phi']`` (m, m/s, m, m/s, rad, rad/s) and input
``u = [u1, u2]`` (collective thrust in N, roll torque in N m).  Continuous dynamics
(paper, eq. "masmodelssawgn")::

    y''   = -g phi        + w1
    z''   = -g + u1 / m   + w2
    phi'' =  u2 / Ixx     + w3

written as ``x' = A x + B u + c + K w`` with gravity in the affine term ``c`` and the noise
``w = [0, w1, 0, w2, 0, w3]`` (m/s^2, m/s^2, rad/s^2 on the rate rows).

The discretisation is exact for inputs and noise held constant over a sample interval
(zero-order hold): one matrix exponential of the augmented matrix ``[[A, B, c, K], 0]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from common.layout import PLANAR, Layout

if TYPE_CHECKING:
    from common.vehicle import Vehicle

STATE_NAMES: tuple[str, ...] = PLANAR.state_names
STATE_UNITS: tuple[str, ...] = PLANAR.state_units
INPUT_NAMES: tuple[str, ...] = PLANAR.input_names
INPUT_UNITS: tuple[str, ...] = PLANAR.input_units
Y, VY, Z, VZ, PHI, DPHI = range(6)
U1, U2 = range(2)
NX = PLANAR.nx
NU = PLANAR.nu
POSITION = PLANAR.position
"""Indices of the planar position Gamma = (y, z) in the state."""
ATTITUDE = PLANAR.attitude
"""Indices of roll and roll rate."""
PROCESS_NOISE_ROWS = PLANAR.process_noise
"""The paper's w = [0, w1, 0, w2, 0, w3]: noise enters the rate rows."""


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of one planar quadrotor (paper, Tables I and II)."""

    mass_kg: float = 0.028
    """Mass m (kg)."""
    ixx_kg_m2: float = 6.4893e-6
    """Roll inertia Ixx (kg m^2)."""
    gravity_m_s2: float = 9.81
    """Gravitational acceleration g (m/s^2)."""
    thrust_max_n: float = 1.2 * 0.028 * 9.81
    """Bound on |u1| (N); the paper's 1.2 m g."""
    torque_max_n_m: float = 6.4893e-6 * np.pi / 10
    """Bound on |u2| (N m); the paper's Ixx pi / 10."""

    def __post_init__(self) -> None:
        for name in ("mass_kg", "ixx_kg_m2", "gravity_m_s2", "thrust_max_n", "torque_max_n_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive finite number, got {value!r}")
        if self.thrust_max_n < self.hover_thrust_n:
            raise ValueError(
                f"thrust_max_n: {self.thrust_max_n} N cannot hold hover thrust {self.hover_thrust_n} N"
            )

    @property
    def hover_thrust_n(self) -> float:
        """Thrust that balances gravity, m g (N)."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def hover_input(self) -> np.ndarray:
        """The hover input [m g, 0] (N, N m): equilibrium at rest (common/hold.py is the
        vehicle's hold once no plan is left)."""
        return np.array([self.hover_thrust_n, 0.0])

    @property
    def input_bounds(self) -> np.ndarray:
        """Upper bounds on |u| (N, N m), shape (2,)."""
        return np.array([self.thrust_max_n, self.torque_max_n_m])

    # -- what every vehicle gives the OCP, the plant and the estimators (common/layout.py) --
    @property
    def layout(self) -> Layout:
        """The planar state and input (common/layout.py ``PLANAR``)."""
        return PLANAR

    @property
    def input_map(self) -> np.ndarray:
        """G (2, 2) with ``u = G v``: the solver's inputs ``v`` are ``u`` as fractions of
        their bounds (O(1) numbers: the torque bound is about 2e-6 N m)."""
        return np.diag(self.input_bounds)

    @property
    def scaled_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of ``v``: thrust in [0, 1] of u1_max (rotors cannot pull), torque
        in [-1, 1] of u2_max."""
        return np.array([0.0, -1.0]), np.ones(NU)

    def input_margins(self) -> np.ndarray:
        """How far each input may move from hover on its own (N, N m): thrust up to its
        bound or down to zero, whichever is nearer; torque to its bound."""
        hover = self.hover_thrust_n
        return np.array([min(self.thrust_max_n - hover, hover), self.torque_max_n_m])

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """``u`` (2,) within the vehicle's bounds (N, N m): what its rotors can give."""
        return np.clip(u, [0.0, -self.torque_max_n_m], self.input_bounds)

    def hover_model(self, noise_gain: np.ndarray | None = None) -> ContinuousModel:
        """The hover linearisation (:func:`continuous_model`)."""
        return continuous_model(self, noise_gain)

    def rates(self, x, u, sin=np.sin, cos=np.cos, tan=np.tan) -> list:
        """xdot of the nonlinear vehicle (:func:`planar_rates`; ``tan`` unused in the plane)."""
        return planar_rates(x, u, self, sin, cos)

    def jacobian(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """d(xdot)/dx at ``x`` under ``u`` (:func:`nonlinear_jacobian`)."""
        return nonlinear_jacobian(x, u, self)


@dataclass(frozen=True)
class ContinuousModel:
    """``x' = A x + B u + c + K w`` (SI units, see module docstring)."""

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    K: np.ndarray


@dataclass(frozen=True)
class DiscreteModel:
    """``x[k+1] = Ad x[k] + Bd u[k] + cd + Ed w[k]`` for inputs held over ``dt_s``."""

    Ad: np.ndarray
    Bd: np.ndarray
    cd: np.ndarray
    Ed: np.ndarray
    dt_s: float


def continuous_model(params: QuadrotorParams, noise_gain: np.ndarray | None = None) -> ContinuousModel:
    """Continuous-time matrices of the hover linearisation.

    Parameters
    ----------
    params : QuadrotorParams
        Mass, inertia and gravity.
    noise_gain : (6, 6) array_like, optional
        The paper's K; identity when omitted.  ``w`` only has entries on the rate rows.
    """
    a = np.zeros((NX, NX))
    a[Y, VY] = 1.0
    a[VY, PHI] = -params.gravity_m_s2
    a[Z, VZ] = 1.0
    a[PHI, DPHI] = 1.0
    b = np.zeros((NX, NU))
    b[VZ, U1] = 1.0 / params.mass_kg
    b[DPHI, U2] = 1.0 / params.ixx_kg_m2
    c = np.zeros(NX)
    c[VZ] = -params.gravity_m_s2
    k = np.eye(NX) if noise_gain is None else np.asarray(noise_gain, dtype=float)
    if k.shape != (NX, NX):
        raise ValueError(f"noise_gain: expected shape (6, 6), got {k.shape}")
    return ContinuousModel(A=a, B=b, c=c, K=k)


def expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of the Taylor series.

    The augmented hover model is nilpotent, so its series ends after a few terms and the
    result is exact to rounding; the general path is kept for any other matrix.
    """
    m = np.asarray(m, dtype=float)
    norm = np.linalg.norm(m, ord=1)
    squarings = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0.5 else 0
    scaled = m / (2.0**squarings)
    result = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for order in range(1, 30):
        term = term @ scaled / order
        result = result + term
        if not term.any() or np.linalg.norm(term, ord=1) < 1e-18 * np.linalg.norm(result, ord=1):
            break
    for _ in range(squarings):
        result = result @ result
    return result


def discretise(model: ContinuousModel, dt_s: float) -> DiscreteModel:
    """Exact zero-order-hold discretisation with the affine gravity term and held noise.

    Parameters
    ----------
    model : ContinuousModel
        Continuous matrices.
    dt_s : float
        Sample interval (s), > 0.
    """
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s: must be a positive finite number, got {dt_s!r}")
    nx, nu = model.B.shape  # the planar model's 6 and 2, or any other (common/spatial_model.py)
    nw = model.K.shape[1]
    n_aug = nx + nu + 1 + nw
    aug = np.zeros((n_aug, n_aug))
    aug[:nx, :nx] = model.A
    aug[:nx, nx : nx + nu] = model.B
    aug[:nx, nx + nu] = model.c
    aug[:nx, nx + nu + 1 :] = model.K
    phi = expm(aug * dt_s)
    return DiscreteModel(
        Ad=phi[:nx, :nx],
        Bd=phi[:nx, nx : nx + nu],
        cd=phi[:nx, nx + nu],
        Ed=phi[:nx, nx + nu + 1 :],
        dt_s=float(dt_s),
    )


def step(model: DiscreteModel, x: np.ndarray, u: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """One exact step of the discrete model; ``w`` (6,) is the held noise (SI units)."""
    x_next = model.Ad @ x + model.Bd @ u + model.cd
    if w is not None:
        x_next = x_next + model.Ed @ w
    return x_next


def rollout(
    model: DiscreteModel, x0: np.ndarray, inputs: np.ndarray, noise: np.ndarray | None = None
) -> np.ndarray:
    """States from ``x0`` under ``inputs`` (K, 2) and optional held ``noise`` (K, 6): (K + 1, 6)."""
    out = np.empty((inputs.shape[0] + 1, model.Ad.shape[0]))
    out[0] = x0
    for k, u in enumerate(inputs):
        out[k + 1] = step(model, out[k], u, None if noise is None else noise[k])
    return out


def hover_rollout(model: DiscreteModel, x0: np.ndarray, steps: int) -> np.ndarray:
    """States under hover input from ``x0``: shape (steps + 1, nx), any vehicle's model.

    Used to predict a neighbour that has not published a plan yet.
    """
    out = np.empty((steps + 1, model.Ad.shape[0]))
    out[0] = x0
    offset = model.Bd @ hover_input_of(model) + model.cd
    for k in range(steps):
        out[k + 1] = model.Ad @ out[k] + offset
    return out


def hover_input_of(model: DiscreteModel) -> np.ndarray:
    """The input (N, N m) whose thrust cancels gravity's affine term: ``cd``'s largest row
    (the vertical speed's) is met by the input that drives it most (the thrust), so
    ``Bd u_h + cd`` vanishes there (``[m g, 0]`` in the plane, ``[m g, 0, 0, 0]`` in space)."""
    row = int(np.argmax(np.abs(model.cd)))
    col = int(np.argmax(np.abs(model.Bd[row])))
    u_hover = np.zeros(model.Bd.shape[1])
    u_hover[col] = -model.cd[row] / model.Bd[row, col]
    return u_hover


# -- the nonlinear planar quadrotor the linearisation came from ------------------------------
RK4_SUBSTEPS = 10
"""RK4 steps per control interval of the nonlinear plant (error < 1e-12 m over a step)."""


def planar_rates(x, u, params: QuadrotorParams, sin=np.sin, cos=np.cos) -> list:
    """The six components of xdot of the planar quadrotor (no noise), SI units, for any
    arithmetic ``x`` (6,) and ``u`` (2,) take: numpy arrays, or CasADi symbols with
    ``sin``/``cos`` CasADi's (agents/plan_model.py plans on the same equations)."""
    a = u[0] / params.mass_kg
    return [
        x[VY],
        -a * sin(x[PHI]),
        x[VZ],
        a * cos(x[PHI]) - params.gravity_m_s2,
        x[DPHI],
        u[1] / params.ixx_kg_m2,
    ]


def nonlinear_rates(x: np.ndarray, u: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """xdot of the planar quadrotor (no noise), (6,) in SI units."""
    return np.array(planar_rates(x, u, params))


def rk4(rates, x, dt_s: float, substeps: int):
    """The state after ``dt_s`` (s) of ``x' = rates(x)`` by classical RK4 in ``substeps``
    steps (any arithmetic ``x`` takes: numpy, CasADi)."""
    h = dt_s / substeps
    for _ in range(substeps):
        k1 = rates(x)
        k2 = rates(x + 0.5 * h * k1)
        k3 = rates(x + 0.5 * h * k2)
        k4 = rates(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def nonlinear_step(
    x: np.ndarray,
    u: np.ndarray,
    kw: np.ndarray,
    params: QuadrotorParams | Vehicle,
    dt_s: float,
    substeps: int = RK4_SUBSTEPS,
) -> np.ndarray:
    """The nonlinear state after ``dt_s`` (s) with ``u`` (nu,) and the noise rates ``kw``
    (nx,, the paper's K w) held, by classical RK4 in ``substeps`` steps: any vehicle's
    (its ``rates``; the planar quadrotor's or common/spatial_model.py's)."""
    return rk4(lambda s: np.array(params.rates(s, u)) + kw, x, dt_s, substeps)


def nonlinear_jacobian(x: np.ndarray, u: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """d(xdot)/dx of the planar quadrotor at ``x`` under ``u`` (6, 6): the thrust's
    direction turns with the roll (the hover linearisation is its value at phi = 0,
    u1 = m g)."""
    a = u[0] / params.mass_kg
    j = np.zeros((NX, NX))
    j[Y, VY] = j[Z, VZ] = j[PHI, DPHI] = 1.0
    j[VY, PHI] = -a * np.cos(x[PHI])
    j[VZ, PHI] = -a * np.sin(x[PHI])
    return j
