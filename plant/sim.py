"""Ground truth: every agent's true state, integrated exactly under the applied controls."""

from __future__ import annotations

import numpy as np

from common.model import continuous_model, discretise, step
from common.scenario import Scenario
from plant.noise import localisation_sample, noise_streams, process_sample


class Plant:
    """The simulated world of one mission.  ``measure`` then ``step``, once per interval."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.params = scenario.vehicle.params()
        gain = np.diag(scenario.noise.process_gain_diag)
        self.model = discretise(continuous_model(self.params, gain), scenario.time.dt_s)
        self.states = {a: x.copy() for a, x in scenario.initial_states().items()}
        self._noise = noise_streams(scenario.seed, scenario.agents.ids)
        self.k = 0
        self._lower = np.array([0.0, -self.params.torque_max_n_m])
        self._upper = self.params.input_bounds
        self.applied: dict[str, np.ndarray] = {}
        """The saturated input each agent got over the last interval (N, N m)."""

    @property
    def t_s(self) -> float:
        """Simulated time (s)."""
        return self.k * self.scenario.time.dt_s

    def measure(self) -> dict[str, np.ndarray]:
        """Each agent's localisation of itself at step ``k`` (truth plus noise if enabled)."""
        spec = self.scenario.noise
        out = {}
        for agent, x in self.states.items():
            e = localisation_sample(self._noise[agent].localisation, spec)
            out[agent] = x + e if spec.localisation else x.copy()
        return out

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """The actuators' limits: thrust in [0, u1_max] N, torque in [-u2_max, u2_max] N m."""
        return np.clip(u, self._lower, self._upper)

    def step(self, controls: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Apply each agent's control over one interval; a missing agent gets hover.

        Returns the true states at the new step ``k``; ``applied`` holds the inputs used.
        """
        spec = self.scenario.noise
        hover = self.params.hover_input
        for agent, x in self.states.items():
            w = process_sample(self._noise[agent].process, spec)
            u = self.saturate(np.asarray(controls.get(agent, hover), dtype=float))
            self.applied[agent] = u
            self.states[agent] = step(self.model, x, u, w if spec.process else None)
        self.k += 1
        return {a: x.copy() for a, x in self.states.items()}
