"""What each quadrotor's sensors measure: which states, with how much noise.

A measurement is ``y = C x + v``: the observed states, in the order the scenario's
sensors declare them, plus white Gaussian noise of each sensor's sigma (on when the
scenario's noise kind includes localisation).  The plant makes measurements with it, and
each agent's estimator inverts it; both build it from the same scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.model import NX, STATE_NAMES


@dataclass(frozen=True)
class Sensor:
    """One sensor: the states it observes and the noise of each (SI units of the state)."""

    name: str
    states: tuple[int, ...]
    """State indices (common.model.Y .. DPHI)."""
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
        """(m, 6) measurement matrix."""
        c = np.zeros((len(self.observed), NX))
        c[np.arange(len(self.observed)), list(self.observed)] = 1.0
        return c

    @property
    def unobserved(self) -> tuple[str, ...]:
        """Names of the states no sensor measures."""
        return tuple(STATE_NAMES[i] for i in range(NX) if i not in self.observed)

    def measure(self, x: np.ndarray, standard_normal: np.ndarray) -> np.ndarray:
        """The reading of true state ``x`` (6,) given one standard-normal draw per state
        (6,): drawing all six whatever is observed keeps a seed's stream the same across
        sensor sets."""
        z = np.asarray(standard_normal, dtype=float)[list(self.observed)]
        clean = np.asarray(x, dtype=float)[list(self.observed)]
        if not self.noisy:
            return clean
        sigma = self.sigma
        return clean + np.where(sigma > 0, self.mean + sigma * z, 0.0)
