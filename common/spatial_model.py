"""The standard nonlinear quadrotor in space, its hover linearisation and its rotors.

State ``x = [x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]`` (m, m/s, rad: roll, pitch,
yaw as Z-Y-X Euler angles, rad/s: body rates) and input ``u = [T, tau_x, tau_y, tau_z]``
(collective thrust in N, body torques in N m).  Continuous dynamics (world frame z up)::

    p'     = v
    v'     = (T / m) R(phi, theta, psi) e3 - g e3
    eta'   = W(phi, theta)^-1 omega            (eta = [phi, theta, psi])
    omega' = J^-1 (tau - omega x J omega)      (J = diag(Ixx, Iyy, Izz))

Restricted to the YZ-plane (x, theta, psi, q and r at zero, and kept there: their rates
vanish) it is the paper's planar quadrotor of common/model.py, ``y'' = -(T/m) sin phi``,
``z'' = (T/m) cos phi - g``, ``phi'' = tau_x / Ixx``.  At hover (level, ``T = m g``) it
decouples into four chains (:data:`CHAINS`): x and pitch (``x'' = g theta``), y and roll
(``y'' = -g phi``), z and thrust, and yaw.

The rotors, in the X configuration of a Crazyflie 2.x, map to ``u`` by :meth:`SpatialParams.mixer`.
The solver's inputs are the rotor thrusts as fractions of their most (``input_map``), so
the rotors' limits are the box [0, 1]^4 of the OCP's variables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.layout import SPATIAL, Layout
from common.model import ContinuousModel, QuadrotorParams

JACOBIAN_STEP = 1e-6
"""The central difference's step for :meth:`SpatialParams.jacobian` (state units)."""

STATE_NAMES: tuple[str, ...] = SPATIAL.state_names
STATE_UNITS: tuple[str, ...] = SPATIAL.state_units
INPUT_NAMES: tuple[str, ...] = SPATIAL.input_names
INPUT_UNITS: tuple[str, ...] = SPATIAL.input_units
PX, PY, PZ, VX, VY, VZ, PHI, THETA, PSI, P, Q, R = range(12)
T, TAU_X, TAU_Y, TAU_Z = range(4)
NX = SPATIAL.nx
NU = SPATIAL.nu
POSITION = SPATIAL.position
CHAINS: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "x-pitch": ((PX, VX, THETA, Q), (TAU_Y,)),
    "y-roll": ((PY, VY, PHI, P), (TAU_X,)),
    "z-thrust": ((PZ, VZ), (T,)),
    "yaw": ((PSI, R), (TAU_Z,)),
}
"""The hover linearisation's decoupled chains: (states, inputs) of each."""
PLANAR_STATES = (PY, VY, PZ, VZ, PHI, P)
"""Where the planar model's ``[y, y', z, z', phi, phi']`` sit in the spatial state."""
PLANAR_INPUTS = (T, TAU_X)
"""Where the planar model's ``[u1, u2]`` sit in the spatial input."""


@dataclass(frozen=True)
class SpatialParams:
    """Physical parameters of one quadrotor in space; defaults of a Crazyflie 2.x (mass with
    its battery, inertia identified by Foerster, 2015; arm and rotor figures of its motors)."""

    mass_kg: float = 0.028
    """Mass m (kg)."""
    ixx_kg_m2: float = 1.657171e-5
    iyy_kg_m2: float = 1.665560e-5
    izz_kg_m2: float = 2.926165e-5
    """Principal moments of inertia (kg m^2)."""
    gravity_m_s2: float = 9.81
    """Gravitational acceleration g (m/s^2)."""
    arm_m: float = 0.046
    """From the centre to each rotor (m); the X configuration puts each at 45 degrees."""
    yaw_torque_m: float = 0.005964552
    """Reaction torque about z per newton of a rotor's thrust (N m / N = m)."""
    rotor_thrust_max_n: float = 0.15
    """The most one rotor pushes (N): about 2.2 times hover thrust in all."""

    def __post_init__(self) -> None:
        for name in (
            "mass_kg",
            "ixx_kg_m2",
            "iyy_kg_m2",
            "izz_kg_m2",
            "gravity_m_s2",
            "arm_m",
            "yaw_torque_m",
            "rotor_thrust_max_n",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive finite number, got {value!r}")
        if 4 * self.rotor_thrust_max_n < self.hover_thrust_n:
            raise ValueError(
                f"rotor_thrust_max_n: four rotors of {self.rotor_thrust_max_n} N cannot hold hover "
                f"thrust {self.hover_thrust_n} N"
            )

    @classmethod
    def from_planar(cls, planar: QuadrotorParams, **others: float) -> SpatialParams:
        """The vehicle whose YZ-plane restriction is ``planar``: its mass, gravity and roll
        inertia (the rest from ``others``, else the defaults)."""
        return cls(
            mass_kg=planar.mass_kg, ixx_kg_m2=planar.ixx_kg_m2, gravity_m_s2=planar.gravity_m_s2, **others
        )

    @property
    def hover_thrust_n(self) -> float:
        """Thrust that balances gravity, m g (N)."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def hover_input(self) -> np.ndarray:
        """``[m g, 0, 0, 0]`` (N, N m): level at rest."""
        return np.array([self.hover_thrust_n, 0.0, 0.0, 0.0])

    @property
    def inertia(self) -> np.ndarray:
        """J (3, 3), kg m^2."""
        return np.diag([self.ixx_kg_m2, self.iyy_kg_m2, self.izz_kg_m2])

    @property
    def rotor_offset_m(self) -> float:
        """Each rotor's distance from the body's x and y axes (m): the arm at 45 degrees."""
        return self.arm_m / np.sqrt(2.0)

    @property
    def mixer(self) -> np.ndarray:
        """M (4, 4) with ``u = M f`` for the rotor thrusts ``f`` (N) of the X configuration:
        rotors 1-4 at front right, back right, back left, front left (x forward, y left),
        spinning alternately (1 and 3 clockwise seen from above, their reaction torque
        positive about z)."""
        d = self.rotor_offset_m
        k = self.yaw_torque_m
        return np.array(
            [
                [1.0, 1.0, 1.0, 1.0],
                [-d, -d, d, d],  # tau_x = sum of y_i f_i
                [-d, d, d, -d],  # tau_y = -sum of x_i f_i
                [k, -k, k, -k],
            ]
        )

    def rotor_thrusts(self, u: np.ndarray) -> np.ndarray:
        """The rotor thrusts f (4,) (N) that give ``u`` (4,): ``M^-1 u``."""
        return np.linalg.solve(self.mixer, np.asarray(u, dtype=float))

    # -- what every vehicle gives the OCP, the plant and the estimators (common/vehicle.py) --
    @property
    def layout(self) -> Layout:
        """The state and input in space (common/layout.py ``SPATIAL``)."""
        return SPATIAL

    @property
    def input_map(self) -> np.ndarray:
        """G (4, 4) with ``u = G v``: ``v`` the rotor thrusts as fractions of
        ``rotor_thrust_max_n``, so the rotors' limits are the box [0, 1]^4."""
        return self.mixer * self.rotor_thrust_max_n

    @property
    def scaled_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of ``v``: each rotor in [0, 1] of its most (it only pushes)."""
        return np.zeros(NU), np.ones(NU)

    def input_margins(self) -> np.ndarray:
        """How far each input may move from hover on its own within the rotors' box (N, N m):
        the thrust until a rotor reaches its most or zero; a torque by pairs of rotors
        moving apart from hover by the same thrust, until one of them does."""
        hover = self.hover_thrust_n / 4
        apart = min(self.rotor_thrust_max_n - hover, hover)
        d = self.rotor_offset_m
        return np.array([4 * apart, 4 * d * apart, 4 * d * apart, 4 * self.yaw_torque_m * apart])

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """``u`` (4,) with each rotor's thrust clipped to [0, rotor_thrust_max_n] (N, N m)."""
        return self.mixer @ np.clip(self.rotor_thrusts(u), 0.0, self.rotor_thrust_max_n)

    def hover_model(self, noise_gain: np.ndarray | None = None) -> ContinuousModel:
        """The hover linearisation (:func:`hover_model`)."""
        return hover_model(self, noise_gain)

    def rates(self, x, u, sin=np.sin, cos=np.cos, tan=np.tan) -> list:
        """xdot of the nonlinear vehicle (:func:`spatial_rates`)."""
        return spatial_rates(x, u, self, sin, cos, tan)

    def jacobian(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """d(xdot)/dx (12, 12) at ``x`` under ``u``, by central differences of
        :func:`spatial_rates` (error about 1e-10 of its entries)."""
        x = np.asarray(x, dtype=float)
        steps = JACOBIAN_STEP * np.eye(NX)
        cols = [
            (nonlinear_rates(x + h, u, self) - nonlinear_rates(x - h, u, self)) / (2 * JACOBIAN_STEP)
            for h in steps
        ]
        return np.stack(cols, axis=1)

    def within_rotor_limits(self, u: np.ndarray) -> bool:
        """Whether every rotor's thrust for ``u`` is in [0, rotor_thrust_max_n] (a rotor
        only pushes)."""
        f = self.rotor_thrusts(u)
        return bool(np.all(f >= 0.0) and np.all(f <= self.rotor_thrust_max_n))


def spatial_rates(x, u, params: SpatialParams, sin=np.sin, cos=np.cos, tan=np.tan) -> list:
    """The twelve components of xdot (no noise), SI units, for any arithmetic ``x`` (12,)
    and ``u`` (4,) take: numpy arrays, or CasADi symbols with CasADi's ``sin``, ``cos`` and
    ``tan``."""
    phi, theta, psi = x[PHI], x[THETA], x[PSI]
    p, q, r = x[P], x[Q], x[R]
    a = u[T] / params.mass_kg
    sphi, cphi, sth, cth, sps, cps = sin(phi), cos(phi), sin(theta), cos(theta), sin(psi), cos(psi)
    ixx, iyy, izz = params.ixx_kg_m2, params.iyy_kg_m2, params.izz_kg_m2
    return [
        x[VX],
        x[VY],
        x[VZ],
        a * (cps * sth * cphi + sps * sphi),
        a * (sps * sth * cphi - cps * sphi),
        a * cth * cphi - params.gravity_m_s2,
        p + (q * sphi + r * cphi) * tan(theta),
        q * cphi - r * sphi,
        (q * sphi + r * cphi) / cth,
        (u[TAU_X] - (izz - iyy) * q * r) / ixx,
        (u[TAU_Y] - (ixx - izz) * p * r) / iyy,
        (u[TAU_Z] - (iyy - ixx) * p * q) / izz,
    ]


def nonlinear_rates(x: np.ndarray, u: np.ndarray, params: SpatialParams) -> np.ndarray:
    """xdot of the quadrotor in space (no noise), (12,) in SI units."""
    return np.array(spatial_rates(x, u, params))


def hover_model(params: SpatialParams, noise_gain: np.ndarray | None = None) -> ContinuousModel:
    """``x' = A x + B u + c + K w`` linearised at level hover (gravity in ``c``); ``K``
    identity when ``noise_gain`` is omitted.  common.model.discretise gives its exact
    zero-order hold."""
    g = params.gravity_m_s2
    a = np.zeros((NX, NX))
    for pos, vel in zip(POSITION, (VX, VY, VZ), strict=True):
        a[pos, vel] = 1.0
    a[VX, THETA] = g
    a[VY, PHI] = -g
    for angle, rate in ((PHI, P), (THETA, Q), (PSI, R)):
        a[angle, rate] = 1.0
    b = np.zeros((NX, NU))
    b[VZ, T] = 1.0 / params.mass_kg
    b[P, TAU_X] = 1.0 / params.ixx_kg_m2
    b[Q, TAU_Y] = 1.0 / params.iyy_kg_m2
    b[R, TAU_Z] = 1.0 / params.izz_kg_m2
    c = np.zeros(NX)
    c[VZ] = -g
    k = np.eye(NX) if noise_gain is None else np.asarray(noise_gain, dtype=float)
    if k.shape[0] != NX:
        raise ValueError(f"noise_gain: expected {NX} rows, got {k.shape}")
    return ContinuousModel(A=a, B=b, c=c, K=k)
