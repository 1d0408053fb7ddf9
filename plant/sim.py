"""Ground truth: every agent's true state under the applied controls, and what its sensors read.

``plant.model = "linear"`` integrates the agents' own model exactly (ZOH); ``"nonlinear"``
integrates the quadrotor the linearisation came from, with the control and the noise held
over the interval (RK4, fine enough to be within 1e-9 of the exact solution over a step:
tests/unit/test_model.py); in the plane::

    y''   = -(u1 / m) sin(phi) + w1
    z''   =  (u1 / m) cos(phi) - g + w2
    phi'' =  u2 / Ixx          + w3

and in space the standard nonlinear quadrotor of common/spatial_model.py.
"""

from __future__ import annotations

import numpy as np

from common.hold import hold_for
from common.model import discretise, nonlinear_step, step
from common.scenario import Scenario
from common.sensors import SensorModel
from plant.noise import noise_streams, process_sample


class Plant:
    """The simulated world of one mission.  ``measure`` then ``step``, once per interval."""

    def __init__(self, scenario: Scenario, initial_states: dict[str, np.ndarray] | None = None) -> None:
        """``initial_states``: each agent's state at t = 0 (m, m/s, rad, rad/s); None: the
        scenario's (the leader on its reference, the followers in their slots)."""
        self.scenario = scenario
        self.params = scenario.vehicle.params()
        self.gain = np.diag(scenario.noise.process_gain_diag)
        self.layout = scenario.layout
        self.model = discretise(self.params.hover_model(self.gain), scenario.time.dt_s)
        self.nonlinear = scenario.plant.model == "nonlinear"
        self.sensors: SensorModel = scenario.sensor_model()
        self.relative = scenario.relative_sensor()
        start = scenario.initial_states() if initial_states is None else initial_states
        if set(start) != set(scenario.agents.ids):
            raise ValueError(f"initial_states: expected {sorted(scenario.agents.ids)}, got {sorted(start)}")
        nx = self.layout.nx
        self.states = {a: np.array(start[a], dtype=float).reshape(nx) for a in scenario.agents.ids}
        self._noise = noise_streams(scenario.seed, scenario.agents.ids)
        self.k = 0
        self.hold = hold_for(self.params, scenario.time.dt_s)
        """What a vehicle flies without an input (its flight controller's hold)."""
        self.applied: dict[str, np.ndarray] = {}
        """The saturated input each agent got over the last interval (N, N m)."""

    @property
    def t_s(self) -> float:
        """Simulated time (s)."""
        return self.k * self.scenario.time.dt_s

    def measure(self) -> dict[str, np.ndarray]:
        """What each agent's sensors read at step ``k``: (m,) per agent, rows in
        ``sensors.observed`` order (truth plus noise when localisation noise is on)."""
        return {
            agent: self.sensors.measure(x, self._noise[agent].localisation.standard_normal(self.layout.nx))
            for agent, x in self.states.items()
        }

    def measure_relative(self) -> dict[str, dict[str, np.ndarray]]:
        """What each agent's relative sensor reads at step ``k``: per agent, per other agent
        in range, ``(range m, bearing rad)`` in the plane, ``(range m, azimuth rad,
        elevation rad)`` in space (common.sensors)."""
        out: dict[str, dict[str, np.ndarray]] = {}
        pos = list(self.layout.position)
        for agent, x in self.states.items():
            out[agent] = {}
            for other, y in self.states.items():
                if other == agent:
                    continue
                draw = self._noise[agent].relative.standard_normal(self.relative.dim)  # in range or not
                reading = self.relative.read(x[pos], y[pos], draw)
                if reading is not None:
                    out[agent][other] = reading
        return out

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """The actuators' limits (the vehicle's ``saturate``): in the plane thrust in
        [0, u1_max] N, torque in [-u2_max, u2_max] N m; in space each rotor in [0, its most]."""
        return self.params.saturate(u)

    def step(self, controls: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Apply each agent's control over one interval; a missing agent flies its own
        hold (common/hold.py: level, stop).

        Returns the true states at the new step ``k``; ``applied`` holds the inputs used.
        """
        spec = self.scenario.noise
        for agent, x in self.states.items():
            w = process_sample(self._noise[agent].process, spec, self.layout)
            u = controls[agent] if agent in controls else self.hold(x)
            u = self.saturate(np.asarray(u, dtype=float))
            self.applied[agent] = u
            w_on = w if spec.process else None
            if self.nonlinear:
                kw = self.gain @ w if w_on is not None else np.zeros(self.layout.nx)
                self.states[agent] = nonlinear_step(x, u, kw, self.params, self.scenario.time.dt_s)
            else:
                self.states[agent] = step(self.model, x, u, w_on)
        self.k += 1
        return {a: x.copy() for a, x in self.states.items()}
