"""References in space for the leader (common/spatial_model.py's state): a climbing helix,
a lemniscate and waypoints (``reference.kind`` of a spatial scenario).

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


@dataclass(frozen=True)
class WaypointsReference:
    """Through ``waypoints`` (x, y, z) in order, from rest to rest at each: one quintic
    (minimum-jerk) segment between each two, ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` of
    the way at ``tau`` of its duration, each lasting its length over ``speed_m_s`` times
    1.875 (the quintic's peak speed over its mean), so no segment is faster than
    ``speed_m_s``; held at the last waypoint after it."""

    waypoints_m: tuple[tuple[float, float, float], ...]
    speed_m_s: float = 0.5

    def __post_init__(self) -> None:
        if len(self.waypoints_m) < 2 or any(len(w) != 3 for w in self.waypoints_m):
            raise ValueError("waypoints_m: needs two or more (x, y, z) points")
        if not (np.isfinite(self.speed_m_s) and self.speed_m_s > 0):
            raise ValueError(f"speed_m_s: must be a positive finite number, got {self.speed_m_s!r}")

    def _segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (K, 3), each segment's start time (K - 1,), each one's duration (K - 1,))."""
        points = np.asarray(self.waypoints_m, dtype=float)
        lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
        durations = np.maximum(lengths * 1.875 / self.speed_m_s, 1e-9)
        return points, np.concatenate([[0.0], np.cumsum(durations)[:-1]]), durations

    def _derivatives(self, t_s: np.ndarray | float) -> list[np.ndarray]:
        """Position, velocity, acceleration and jerk at ``t_s``: each (..., 3)."""
        points, starts, durations = self._segments()
        t = np.asarray(t_s, dtype=float)
        i = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(durations) - 1)
        d = durations[i]
        tau = np.clip((t - starts[i]) / d, 0.0, 1.0)
        shapes = (
            10 * tau**3 - 15 * tau**4 + 6 * tau**5,
            (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / d,
            (60 * tau - 180 * tau**2 + 120 * tau**3) / d**2,
            (60 - 360 * tau + 360 * tau**2) / d**3,
        )
        delta = points[i + 1] - points[i]
        moving = ((t - starts[i]) <= d)[..., None]  # after the last segment: held, at rest
        out = [points[i] + shapes[0][..., None] * delta]
        out += [np.where(moving, s[..., None] * delta, 0.0) for s in shapes[1:]]
        return out

    def position(self, t_s: np.ndarray | float) -> np.ndarray:
        """Gamma_r at times ``t_s`` (s): shape (..., 3) in m."""
        return self._derivatives(t_s)[0]

    def velocity(self, t_s: np.ndarray | float) -> np.ndarray:
        """d Gamma_r / dt at ``t_s`` (s): shape (..., 3) in m/s."""
        return self._derivatives(t_s)[1]

    def state(self, t_s: np.ndarray | float) -> np.ndarray:
        """Reference state (position, velocity, the tilt that flies it): shape (..., 12)."""
        return _state(*self._derivatives(t_s))
