"""References in space for the leader (common/spatial_model.py's state): a climbing helix
and a lemniscate (``reference.kind`` of a spatial scenario).

A curved path needs a tilt to fly: level, the hover linearisation's ``x'' = g theta`` and
``y'' = -g phi`` leave no acceleration across it.  So each reference state carries the
attitude and body rates its acceleration and jerk imply at hover (the flat outputs'
small-angle map, Mellinger and Kumar 2011): ``theta = a_x / g``, ``phi = -a_y / g``,
``q = j_x / g``, ``p = -j_y / g``; without them the leader lags the helix by 2 cm with no
noise at all, pulled level by its terminal weight."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.spatial_model import NX, PHI, POSITION, THETA, VX, VY, VZ, P, Q

GRAVITY_M_S2 = 9.81
"""g of the tilt that flies a reference's acceleration (m/s^2)."""


def _state(
    position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, jerk: np.ndarray
) -> np.ndarray:
    """Reference states (..., 12): the position and velocity, and the tilt and body rates
    that fly the acceleration and jerk at hover (module docstring); no yaw."""
    out = np.zeros((*position.shape[:-1], NX))
    out[..., list(POSITION)] = position
    out[..., [VX, VY, VZ]] = velocity
    out[..., THETA] = acceleration[..., 0] / GRAVITY_M_S2
    out[..., PHI] = -acceleration[..., 1] / GRAVITY_M_S2
    out[..., Q] = jerk[..., 0] / GRAVITY_M_S2
    out[..., P] = -jerk[..., 1] / GRAVITY_M_S2
    return out


@dataclass(frozen=True)
class HelixReference:
    """``Gamma_r(t) = (cx + R cos(w t), cy + R sin(w t), z0 + c t)`` (m): a circle of radius
    R about (cx, cy) flown counter-clockwise seen from above, climbing at c."""

    radius_m: float = 1.0
    omega_rad_s: float = 0.5
    """Angular rate w about the axis (rad/s): the speed around is R w (m/s)."""
    climb_m_s: float = 0.1
    """Climb rate c (m/s)."""
    centre_m: tuple[float, float] = (0.0, 0.0)
    z_start_m: float = 1.0

    def position(self, t_s: np.ndarray | float) -> np.ndarray:
        """Gamma_r at times ``t_s`` (s): shape (..., 3) in m."""
        t = np.asarray(t_s, dtype=float)
        a = self.omega_rad_s * t
        return np.stack(
            [
                self.centre_m[0] + self.radius_m * np.cos(a),
                self.centre_m[1] + self.radius_m * np.sin(a),
                self.z_start_m + self.climb_m_s * t,
            ],
            axis=-1,
        )

    def velocity(self, t_s: np.ndarray | float) -> np.ndarray:
        """d Gamma_r / dt at ``t_s`` (s): shape (..., 3) in m/s."""
        t = np.asarray(t_s, dtype=float)
        a, rw = self.omega_rad_s * t, self.radius_m * self.omega_rad_s
        return np.stack([-rw * np.sin(a), rw * np.cos(a), np.full_like(a, self.climb_m_s)], axis=-1)

    def state(self, t_s: np.ndarray | float) -> np.ndarray:
        """Reference state (position, velocity, the tilt that flies it): shape (..., 12)."""
        t = np.asarray(t_s, dtype=float)
        a, w, r = self.omega_rad_s * t, self.omega_rad_s, self.radius_m
        zero = np.zeros_like(a)
        accel = np.stack([-r * w**2 * np.cos(a), -r * w**2 * np.sin(a), zero], axis=-1)
        jerk = np.stack([r * w**3 * np.sin(a), -r * w**3 * np.cos(a), zero], axis=-1)
        return _state(self.position(t_s), self.velocity(t_s), accel, jerk)


@dataclass(frozen=True)
class LemniscateReference:
    """Gerono's lemniscate, a figure of eight at height z0:
    ``Gamma_r(t) = (cx + a sin(w t), cy + (a / 2) sin(2 w t), z0)`` (m)."""

    half_width_m: float = 1.0
    """a: the eight spans 2 a along x and a along y (m)."""
    omega_rad_s: float = 0.4
    centre_m: tuple[float, float] = (0.0, 0.0)
    z_m: float = 1.0

    def position(self, t_s: np.ndarray | float) -> np.ndarray:
        """Gamma_r at times ``t_s`` (s): shape (..., 3) in m."""
        t = np.asarray(t_s, dtype=float)
        a, w = self.half_width_m, self.omega_rad_s
        return np.stack(
            [
                self.centre_m[0] + a * np.sin(w * t),
                self.centre_m[1] + 0.5 * a * np.sin(2.0 * w * t),
                np.full_like(t, self.z_m),
            ],
            axis=-1,
        )

    def velocity(self, t_s: np.ndarray | float) -> np.ndarray:
        """d Gamma_r / dt at ``t_s`` (s): shape (..., 3) in m/s."""
        t = np.asarray(t_s, dtype=float)
        a, w = self.half_width_m, self.omega_rad_s
        return np.stack([a * w * np.cos(w * t), a * w * np.cos(2.0 * w * t), np.zeros_like(t)], axis=-1)

    def state(self, t_s: np.ndarray | float) -> np.ndarray:
        """Reference state (position, velocity, the tilt that flies it): shape (..., 12)."""
        t = np.asarray(t_s, dtype=float)
        a, w = self.half_width_m, self.omega_rad_s
        zero = np.zeros_like(t)
        accel = np.stack([-a * w**2 * np.sin(w * t), -2.0 * a * w**2 * np.sin(2.0 * w * t), zero], axis=-1)
        jerk = np.stack([-a * w**3 * np.cos(w * t), -4.0 * a * w**3 * np.cos(2.0 * w * t), zero], axis=-1)
        return _state(self.position(t_s), self.velocity(t_s), accel, jerk)
