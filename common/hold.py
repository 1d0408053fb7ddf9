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

import numpy as np

from common.model import DPHI, PHI, VY, VZ, QuadrotorParams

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
        return np.clip([thrust, torque], [0.0, -p.torque_max_n_m], p.input_bounds)
