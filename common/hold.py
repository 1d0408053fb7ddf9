"""The vehicle's own hold: what its flight controller flies once no plan is left.

An agent whose controls stop coming is flown on the rest of the plan it last sent
(plant/failsafe.py); after that, the vehicle holds on its own.  Hover thrust and zero
torque is not a hold: it keeps the roll rate and both velocities it had, so a vehicle
left tilted accelerates sideways for as long as the link is out (with the paper's
torque bound, 0.31 rad/s^2 of roll acceleration, a 0.6 rad tilt takes 3 s to undo).  A
flight controller levels and stops instead, with cascaded saturated loops on the
vehicle's own state (its IMU and velocity estimate)::

    u1     = m (g - kz z')                            clipped to [0, u1_max]
    phi_r  = clip(kv y' / g, +-roll_limit)             (y'' = -g phi: a tilt to brake)
    phi'_r = clip(kp (phi_r - phi), +-rate_limit)
    u2     = Ixx clip(kr (phi'_r - phi'), +-a_max)    a_max = u2_max / Ixx

Each loop is three times slower than the one inside it.  The rate loop is as fast as the
torque allows (``kr rate_limit = a_max``) but never beyond ``kr dt = HOLD_RATE_GAIN_DT``,
so the loops stay well inside what the sampled vehicle can follow.  Position is not
held: the vehicle stops where it is.  Pure: no bus, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from common import spatial_model as sm
from common.model import DPHI, PHI, VY, VZ, QuadrotorParams
from common.vehicle import Vehicle

ROLL_LIMIT_RAD = 0.3
"""The largest tilt the hold commands to brake (rad)."""
RATE_LIMIT_RAD_S = 0.2
"""The largest roll rate the hold commands (rad/s)."""
HOLD_RATE_GAIN_DT = 0.3
"""The rate loop's gain times the control interval, at most (a fast vehicle's bound)."""
CLIMB_GAIN_PER_S = 2.0
"""kz: the vertical speed's loop (1/s)."""
LOOP_RATIO = 3.0
"""How much slower each outer loop is than the one inside it."""


@dataclass(frozen=True)
class Hold:
    """The hold law of one vehicle at one control interval; call it with a state (6,)."""

    params: QuadrotorParams
    dt_s: float

    @property
    def gains(self) -> tuple[float, float, float]:
        """(kr, kp, kv) of the rate, roll and lateral speed loops (1/s)."""
        a_max = self.params.torque_max_n_m / self.params.ixx_kg_m2
        kr = min(a_max / RATE_LIMIT_RAD_S, HOLD_RATE_GAIN_DT / self.dt_s)
        kp = kr / LOOP_RATIO
        return kr, kp, kp / LOOP_RATIO

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The input (2,) (N, N m) the vehicle flies from state ``x`` (6,), within its bounds."""
        p = self.params
        kr, kp, kv = self.gains
        g = p.gravity_m_s2
        roll_ref = np.clip(kv * x[VY] / g, -ROLL_LIMIT_RAD, ROLL_LIMIT_RAD)
        rate_ref = np.clip(kp * (roll_ref - x[PHI]), -RATE_LIMIT_RAD_S, RATE_LIMIT_RAD_S)
        torque = p.ixx_kg_m2 * kr * (rate_ref - x[DPHI])
        thrust = p.mass_kg * (g - CLIMB_GAIN_PER_S * x[VZ])
        return p.saturate(np.array([thrust, torque]))


@dataclass(frozen=True)
class SpatialHold:
    """The same hold in space (common/spatial_model.py's state): the y-roll loop of
    :class:`Hold` (``y'' = -g phi``), its mirror on x and pitch (``x'' = g theta``), the
    yaw rate brought to rest, and the climb loop; each torque within what the rotors give
    it alone (``input_margins``), the whole within the rotors' box (``saturate``)."""

    params: sm.SpatialParams
    dt_s: float

    @cached_property
    def torque_margins(self) -> np.ndarray:
        """How far each body torque may go from hover on its own (3,) (N m): the vehicle's
        ``input_margins`` of tau_x, tau_y, tau_z."""
        return self.params.input_margins()[1:]

    @cached_property
    def gains(self) -> tuple[tuple[float, float, float], ...]:
        """(kr, kp, kv) of each body axis (roll, pitch, yaw) (1/s), as :class:`Hold`'s."""
        p = self.params
        out = []
        for inertia, margin in zip((p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2), self.torque_margins, strict=True):
            kr = min(margin / inertia / RATE_LIMIT_RAD_S, HOLD_RATE_GAIN_DT / self.dt_s)
            kp = kr / LOOP_RATIO
            out.append((kr, kp, kp / LOOP_RATIO))
        return tuple(out)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The input (4,) (N, N m) the vehicle flies from state ``x`` (12,), within its rotors."""
        p = self.params
        g = p.gravity_m_s2
        inertia = (p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2)
        # a tilt to brake: roll against +y speed, pitch against +x speed; yaw is not braked
        angle_refs = (x[sm.VY] / g, -x[sm.VX] / g, None)
        torques = []
        for axis, (angle, rate, ref) in enumerate(
            zip((sm.PHI, sm.THETA, sm.PSI), (sm.P, sm.Q, sm.R), angle_refs, strict=True)
        ):
            kr, kp, kv = self.gains[axis]
            rate_ref = 0.0
            if ref is not None:
                tilt_ref = np.clip(kv * ref, -ROLL_LIMIT_RAD, ROLL_LIMIT_RAD)
                rate_ref = np.clip(kp * (tilt_ref - x[angle]), -RATE_LIMIT_RAD_S, RATE_LIMIT_RAD_S)
            margin = self.torque_margins[axis]
            torques.append(np.clip(inertia[axis] * kr * (rate_ref - x[rate]), -margin, margin))
        thrust = p.mass_kg * (g - CLIMB_GAIN_PER_S * x[sm.VZ])
        return p.saturate(np.array([max(thrust, 0.0), *torques]))


def hold_for(params: Vehicle, dt_s: float) -> Hold | SpatialHold:
    """The hold of the vehicle ``params`` describes: :class:`Hold` in the plane,
    :class:`SpatialHold` in space."""
    if isinstance(params, sm.SpatialParams):
        return SpatialHold(params, dt_s)
    return Hold(params, dt_s)
