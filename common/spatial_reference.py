"""References in space for the leader (common/spatial_model.py's state): a climbing helix
and a lemniscate.  Numerics only: the product flies the planar sinusoid today."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.spatial_model import NX, POSITION, VX, VY, VZ


def _state(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Reference states (..., 12): the position and velocity, level and at rest in attitude."""
    out = np.zeros((*position.shape[:-1], NX))
    out[..., list(POSITION)] = position
    out[..., [VX, VY, VZ]] = velocity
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
        """Reference state (position, velocity, level attitude): shape (..., 12)."""
        return _state(self.position(t_s), self.velocity(t_s))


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
        """Reference state (position, velocity, level attitude): shape (..., 12)."""
        return _state(self.position(t_s), self.velocity(t_s))
