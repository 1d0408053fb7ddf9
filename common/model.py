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

import numpy as np

STATE_NAMES: tuple[str, ...] = ("y", "vy", "z", "vz", "phi", "dphi")
STATE_UNITS: tuple[str, ...] = ("m", "m/s", "m", "m/s", "rad", "rad/s")
INPUT_NAMES: tuple[str, ...] = ("u1", "u2")
INPUT_UNITS: tuple[str, ...] = ("N", "N m")
Y, VY, Z, VZ, PHI, DPHI = range(6)
U1, U2 = range(2)
NX = len(STATE_NAMES)
NU = len(INPUT_NAMES)
POSITION = (Y, Z)
"""Indices of the planar position Gamma = (y, z) in the state."""
ATTITUDE = (PHI, DPHI)
"""Indices of roll and roll rate."""
PROCESS_NOISE_ROWS = (VY, VZ, DPHI)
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
    out = np.empty((inputs.shape[0] + 1, NX))
    out[0] = x0
    for k, u in enumerate(inputs):
        out[k + 1] = step(model, out[k], u, None if noise is None else noise[k])
    return out


def hover_rollout(model: DiscreteModel, x0: np.ndarray, steps: int) -> np.ndarray:
    """States under hover input from ``x0``: shape (steps + 1, 6).

    Used to predict a neighbour that has not published a plan yet.
    """
    out = np.empty((steps + 1, NX))
    out[0] = x0
    u_hover = np.zeros(NU)
    # Hover thrust exactly cancels the affine gravity term: Bd u_h + cd == 0 for u_h = [m g, 0].
    u_hover[U1] = -model.cd[VZ] / model.Bd[VZ, U1]
    offset = model.Bd @ u_hover + model.cd
    for k in range(steps):
        out[k + 1] = model.Ad @ out[k] + offset
    return out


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
    params: QuadrotorParams,
    dt_s: float,
    substeps: int = RK4_SUBSTEPS,
) -> np.ndarray:
    """The nonlinear state after ``dt_s`` (s) with ``u`` (2,) and the noise rates ``kw``
    (6,, the paper's K w) held, by classical RK4 in ``substeps`` steps."""
    return rk4(lambda s: nonlinear_rates(s, u, params) + kw, x, dt_s, substeps)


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
