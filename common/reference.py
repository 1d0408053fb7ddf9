"""The leader's reference trajectory Gamma_r(t) (paper: a sinusoid in the YZ-plane)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.model import NX, VY, VZ, Y, Z


@dataclass(frozen=True)
class SineReference:
    """``Gamma_r(t) = (y0 + v t, z0 + a sin(omega t))`` (m)."""

    y_speed_m_s: float = 0.5
    """Forward speed v along Y (m/s)."""
    y_start_m: float = 0.0
    """y0 (m)."""
    z_offset_m: float = 1.0
    """z0 (m)."""
    z_amplitude_m: float = 0.5
    """a (m)."""
    z_omega_rad_s: float = 0.5
    """omega (rad/s)."""

    def position(self, t_s: np.ndarray | float) -> np.ndarray:
        """Gamma_r at times ``t_s`` (s): shape (..., 2) in m."""
        t = np.asarray(t_s, dtype=float)
        y = self.y_start_m + self.y_speed_m_s * t
        z = self.z_offset_m + self.z_amplitude_m * np.sin(self.z_omega_rad_s * t)
        return np.stack([y, z], axis=-1)

    def state(self, t_s: np.ndarray | float) -> np.ndarray:
        """Reference state (position, velocity, level attitude): shape (..., 6)."""
        t = np.asarray(t_s, dtype=float)
        out = np.zeros((*t.shape, NX))
        pos = self.position(t)
        out[..., Y] = pos[..., 0]
        out[..., Z] = pos[..., 1]
        out[..., VY] = self.y_speed_m_s
        out[..., VZ] = self.z_amplitude_m * self.z_omega_rad_s * np.cos(self.z_omega_rad_s * t)
        return out
