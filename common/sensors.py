"""What each quadrotor's sensors measure: which states, with how much noise.

A measurement is ``y = C x + v``: the observed states, in the order the scenario's
sensors declare them, plus white Gaussian noise of each sensor's sigma (on when the
scenario's noise kind includes localisation).  The plant makes measurements with it, and
each agent's estimator inverts it; both build it from the same scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.model import STATE_NAMES


@dataclass(frozen=True)
class Sensor:
    """One sensor: the states it observes and the noise of each (SI units of the state)."""

    name: str
    states: tuple[int, ...]
    """State indices (the vehicle's layout, common/layout.py)."""
    sigma: tuple[float, ...]
    """Standard deviation per observed state (m, m/s, rad, rad/s)."""


@dataclass(frozen=True)
class SensorModel:
    """Every sensor of one quadrotor, stacked: ``y = C x + v``, ``v ~ N(mean, diag(sigma^2))``."""

    sensors: tuple[Sensor, ...]
    noisy: bool
    """Whether the noise is on (the scenario's noise kind includes localisation)."""
    mean: float = 0.0
    """Bias of every noisy reading (the paper's mu), in the reading's unit."""
    names: tuple[str, ...] = STATE_NAMES
    """The vehicle's state names (its layout's: the plane's six by default, space's twelve)."""

    def __post_init__(self) -> None:
        seen = [s for sensor in self.sensors for s in sensor.states]
        if len(seen) != len(set(seen)):
            raise ValueError("sensors: a state is observed by more than one sensor")
        if not seen:
            raise ValueError("sensors: no state is observed")

    @property
    def observed(self) -> tuple[int, ...]:
        """State indices of the measurement's rows, in order."""
        return tuple(s for sensor in self.sensors for s in sensor.states)

    @property
    def sigma(self) -> np.ndarray:
        """Declared noise per row, (m,)."""
        return np.array([v for sensor in self.sensors for v in sensor.sigma], dtype=float)

    @property
    def sigma_in_effect(self) -> np.ndarray:
        """The noise the readings really carry, (m,): the declared sigma, or 0 when off."""
        return self.sigma if self.noisy else np.zeros(len(self.observed))

    @property
    def C(self) -> np.ndarray:
        """(m, nx) measurement matrix."""
        c = np.zeros((len(self.observed), len(self.names)))
        c[np.arange(len(self.observed)), list(self.observed)] = 1.0
        return c

    @property
    def unobserved(self) -> tuple[str, ...]:
        """Names of the states no sensor measures."""
        return tuple(name for i, name in enumerate(self.names) if i not in self.observed)

    def measure(self, x: np.ndarray, standard_normal: np.ndarray) -> np.ndarray:
        """The reading of true state ``x`` (nx,) given one standard-normal draw per state
        (nx,): drawing them all whatever is observed keeps a seed's stream the same across
        sensor sets."""
        z = np.asarray(standard_normal, dtype=float)[list(self.observed)]
        clean = np.asarray(x, dtype=float)[list(self.observed)]
        if not self.noisy:
            return clean
        sigma = self.sigma
        return clean + np.where(sigma > 0, self.mean + sigma * z, 0.0)


@dataclass(frozen=True)
class RelativeSensor:
    """Range and bearing to every other agent within ``range_m`` (a UWB-class ranging radio
    with an antenna array): ``(range m, bearing rad)``, the bearing the angle of (dy, dz)
    from the reader to the other, atan2(dz, dy)."""

    range_m: float
    sigma: tuple[float, float]
    """Noise on range (m) and bearing (rad)."""
    noisy: bool
    dim = 2
    """The positions it reads between: the plane's (y, z)."""

    def read(self, own: np.ndarray, other: np.ndarray, standard_normal: np.ndarray) -> np.ndarray | None:
        """The reading (2,) of the true positions ``own`` and ``other`` (2,) given two
        standard-normal draws, or None when out of range."""
        rel = np.asarray(other, dtype=float) - np.asarray(own, dtype=float)
        clean = np.array([np.hypot(rel[0], rel[1]), np.arctan2(rel[1], rel[0])])
        return _ranged(clean, self.range_m, self.sigma, self.noisy, standard_normal)

    @staticmethod
    def position(own: np.ndarray, reading: np.ndarray) -> np.ndarray:
        """Where a reading puts the other agent (2,), from the reader's position ``own`` (m)."""
        return np.asarray(own, dtype=float) + reading[0] * np.array([np.cos(reading[1]), np.sin(reading[1])])

    def position_sigma(self, range_m: float) -> float:
        """One standard deviation of :meth:`position` per axis at ``range_m`` (m): the range's
        noise and the bearing's across it, the larger of the two."""
        return float(max(self.sigma[0], range_m * self.sigma[1]))


@dataclass(frozen=True)
class SpatialRelativeSensor:
    """Range, azimuth and elevation to every other agent within ``range_m`` in space (the
    3D reading of :class:`RelativeSensor`): ``(range m, azimuth rad, elevation rad)``, the
    azimuth ``atan2(dy, dx)`` and the elevation ``atan2(dz, hypot(dx, dy))`` of the other
    from the reader (``sensors.relative_range_m`` of a spatial scenario)."""

    range_m: float
    sigma: tuple[float, float, float]
    """Noise on range (m), azimuth and elevation (rad)."""
    noisy: bool
    dim = 3
    """The positions it reads between: (x, y, z)."""

    def read(self, own: np.ndarray, other: np.ndarray, standard_normal: np.ndarray) -> np.ndarray | None:
        """The reading (3,) of the true positions ``own`` and ``other`` (3,) given three
        standard-normal draws, or None when out of range."""
        rel = np.asarray(other, dtype=float) - np.asarray(own, dtype=float)
        clean = np.array(
            [np.linalg.norm(rel), np.arctan2(rel[1], rel[0]), np.arctan2(rel[2], np.hypot(rel[0], rel[1]))]
        )
        return _ranged(clean, self.range_m, self.sigma, self.noisy, standard_normal)

    @staticmethod
    def position(own: np.ndarray, reading: np.ndarray) -> np.ndarray:
        """Where a reading puts the other agent (3,), from the reader's position ``own`` (m)."""
        rng, azimuth, elevation = reading[0], reading[1], reading[2]
        direction = np.array(
            [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
        )
        return np.asarray(own, dtype=float) + rng * direction

    def position_sigma(self, range_m: float) -> float:
        """One standard deviation of :meth:`position` per axis at ``range_m`` (m): the range's
        noise and the angles' across it, the largest."""
        return float(max(self.sigma[0], range_m * self.sigma[1], range_m * self.sigma[2]))


def _ranged(
    clean: np.ndarray, range_m: float, sigma: tuple[float, ...], noisy: bool, standard_normal: np.ndarray
) -> np.ndarray | None:
    """A relative sensor's reading of ``clean`` (range m first, then angles rad): None beyond
    ``range_m`` (or with no range), else with its noise drawn from ``standard_normal`` when
    ``noisy``, its range never below 0."""
    if range_m <= 0 or clean[0] > range_m:
        return None
    reading = (
        clean + np.asarray(sigma) * np.asarray(standard_normal, dtype=float)[: clean.size] if noisy else clean
    )
    reading[0] = max(reading[0], 0.0)
    return reading
