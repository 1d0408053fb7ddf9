"""Scenario files: every parameter of a mission, loaded from TOML and validated.

A scenario is a tree of frozen dataclasses.  Loading walks the TOML tables against the
dataclass fields, so an unknown key, a wrong type or a bad value is reported with its full
path (``time.dt_s: must be > 0, got -0.05``) as a :class:`ScenarioError`.
"""

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.formation import Formation
from common.formation import build as build_formation
from common.layout import LAYOUTS, PLANAR, Layout
from common.model import NX, QuadrotorParams
from common.plugins import (
    COST_TERMS,
    ESTIMATORS,
    FOLLOWER_METHODS,
    FORMATIONS,
    LEADER_METHODS,
    Registry,
    UnknownPlugin,
)
from common.reference import SineReference
from common.sensors import RelativeSensor, Sensor, SensorModel, SpatialRelativeSensor
from common.spatial_model import SpatialParams
from common.spatial_reference import HelixReference, LemniscateReference, WaypointsReference

NOISE_KINDS = ("none", "process", "localisation", "both")
SENSOR_SETS = ("fix_imu", "full_state", "custom")
PLANT_MODELS = ("linear", "nonlinear")
PLAN_MODELS = PLANT_MODELS
"""What an agent may plan on (agents/plan_model.py): the same two models."""
TERMINAL_KINDS = ("lqr", "diagonal")
TERMINAL_SETS = ("stoppable", "none")
ATTITUDE_ABOUT = ("zero", "reference")
"""``cost.terminal``: the LQR cost-to-go (agents/terminal.py), or Table II's diag(p_diag)."""
DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper.toml"
TABLE2_SCENARIO = DEFAULT_SCENARIO.parent / "paper-table2.toml"
"""The paper's mission with Table II's cost taken literally (``formation paper`` flies it)."""


class ScenarioError(ValueError):
    """A scenario that cannot be flown; ``path`` names the offending field."""

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason


def _positive(path: str, value: float) -> None:
    if not value > 0:
        raise ScenarioError(path, f"must be > 0, got {value!r}")


def _require(
    path: str, spec: Any, positive: tuple[str, ...] = (), non_negative: tuple[str, ...] = ()
) -> None:
    """Check the named number fields of ``spec``: > 0, and >= 0."""
    for name in positive:
        _positive(f"{path}.{name}", getattr(spec, name))
    for name in non_negative:
        _non_negative(f"{path}.{name}", getattr(spec, name))


def _one_of(path: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ScenarioError(path, f"must be one of {choices}, got {value!r}")


def _registered(path: str, value: str, registry: Registry) -> None:
    """``value`` names an entry of ``registry`` (a built-in or an installed plug-in)."""
    try:
        registry.check(value)
    except UnknownPlugin as exc:
        raise ScenarioError(path, str(exc)) from None


def _non_negative(path: str, value: float) -> None:
    if not value >= 0:
        raise ScenarioError(path, f"must be >= 0, got {value!r}")


@dataclass(frozen=True)
class TimeSpec:
    """Sampling and horizons."""

    dt_s: float = 0.05
    """Control interval (s)."""
    duration_s: float = 10.0
    """Mission length T (s)."""
    horizon_s: float = 1.5
    """MPC prediction horizon (s)."""

    def validate(self, path: str) -> None:
        _require(path, self, positive=("dt_s", "duration_s", "horizon_s"))
        if self.horizon_s < self.dt_s:
            raise ScenarioError(
                f"{path}.horizon_s", f"{self.horizon_s} s is shorter than dt_s = {self.dt_s} s"
            )
        if self.duration_s < self.dt_s:
            raise ScenarioError(
                f"{path}.duration_s", f"{self.duration_s} s is shorter than dt_s = {self.dt_s} s"
            )

    @property
    def steps(self) -> int:
        """Control intervals in the mission."""
        return round(self.duration_s / self.dt_s)

    @property
    def horizon_steps(self) -> int:
        """Control intervals in the MPC horizon."""
        return round(self.horizon_s / self.dt_s)


VEHICLE_KINDS = tuple(LAYOUTS)
OBSTACLE_KINDS = ("disc", "sphere", "cylinder")
OBSTACLES_IN = {"planar": ("disc",), "spatial": ("sphere", "cylinder")}
"""The obstacle kinds each vehicle kind flies among."""


@dataclass(frozen=True)
class VehicleSpec:
    """Quadrotor parameters (paper, Tables I and II; in space a Crazyflie 2.x's)."""

    kind: str = "planar"
    """planar: the paper's quadrotor in the YZ-plane (6 states, thrust and roll torque) |
    spatial: the quadrotor in space (12 states, thrust and three torques from four rotors,
    common/spatial_model.py)."""
    mass_kg: float = 0.028
    ixx_kg_m2: float = 6.4893e-6
    gravity_m_s2: float = 9.81
    thrust_max_over_hover: float = 1.2
    """Planar: u1_max as a multiple of hover thrust m g."""
    torque_max_over_ixx_rad_s2: float = math.pi / 10
    """Planar: u2_max / Ixx (rad/s^2); the paper's u2_max = Ixx pi / 10."""
    iyy_kg_m2: float = 1.665560e-5
    """Spatial: pitch inertia (kg m^2)."""
    izz_kg_m2: float = 2.926165e-5
    """Spatial: yaw inertia (kg m^2)."""
    arm_m: float = 0.046
    """Spatial: centre to each rotor (m), X configuration."""
    yaw_torque_m: float = 0.005964552
    """Spatial: reaction torque about z per newton of a rotor's thrust (m)."""
    rotor_thrust_max_n: float = 0.15
    """Spatial: the most one rotor pushes (N)."""

    def validate(self, path: str) -> None:
        _one_of(f"{path}.kind", self.kind, VEHICLE_KINDS)
        _require(
            path,
            self,
            positive=(
                "mass_kg",
                "ixx_kg_m2",
                "gravity_m_s2",
                "torque_max_over_ixx_rad_s2",
                "iyy_kg_m2",
                "izz_kg_m2",
                "arm_m",
                "yaw_torque_m",
                "rotor_thrust_max_n",
            ),
        )
        if not self.thrust_max_over_hover >= 1.0:
            raise ScenarioError(
                f"{path}.thrust_max_over_hover",
                f"must be >= 1 to hold hover, got {self.thrust_max_over_hover!r}",
            )
        if self.kind == "spatial" and 4 * self.rotor_thrust_max_n <= self.mass_kg * self.gravity_m_s2:
            raise ScenarioError(
                f"{path}.rotor_thrust_max_n",
                f"four rotors of {self.rotor_thrust_max_n} N cannot hold hover thrust "
                f"{self.mass_kg * self.gravity_m_s2:.4g} N",
            )

    @property
    def layout(self) -> Layout:
        """The state and input of this kind of vehicle (common/layout.py)."""
        return LAYOUTS[self.kind]

    def params(self) -> QuadrotorParams | SpatialParams:
        """The physical parameters in SI units: the planar quadrotor's, or in space its."""
        if self.kind == "spatial":
            return SpatialParams(
                mass_kg=self.mass_kg,
                ixx_kg_m2=self.ixx_kg_m2,
                iyy_kg_m2=self.iyy_kg_m2,
                izz_kg_m2=self.izz_kg_m2,
                gravity_m_s2=self.gravity_m_s2,
                arm_m=self.arm_m,
                yaw_torque_m=self.yaw_torque_m,
                rotor_thrust_max_n=self.rotor_thrust_max_n,
            )
        return QuadrotorParams(
            mass_kg=self.mass_kg,
            ixx_kg_m2=self.ixx_kg_m2,
            gravity_m_s2=self.gravity_m_s2,
            thrust_max_n=self.thrust_max_over_hover * self.mass_kg * self.gravity_m_s2,
            torque_max_n_m=self.torque_max_over_ixx_rad_s2 * self.ixx_kg_m2,
        )


@dataclass(frozen=True)
class NoiseSpec:
    """White Gaussian noise N(mean, sigma^2): one sample per axis per control interval."""

    kind: str = "none"
    """none | process (K w in the dynamics) | localisation (on the measured state) | both."""
    mean: float = 0.0
    sigma: float = 0.2
    process_gain_diag: tuple[float, ...] = (1.0,) * NX
    """Diagonal of the paper's K, one per state (6 in the plane, 12 in space); w enters the
    rate rows (m/s^2, m/s^2, rad/s^2)."""
    localisation_gain_diag: tuple[float, ...] = (1.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    """Per-state gain of the ``full_state`` sensor set's noise, times sigma (default: on
    position y, z only, in m: the paper's literal reading)."""

    def validate(self, path: str) -> None:
        _one_of(f"{path}.kind", self.kind, NOISE_KINDS)
        _non_negative(f"{path}.sigma", self.sigma)  # the gains' sizes: _check_dimensions

    @property
    def process(self) -> bool:
        return self.kind in ("process", "both")

    @property
    def localisation(self) -> bool:
        return self.kind in ("localisation", "both")


@dataclass(frozen=True)
class CostTermSpec:
    """One more cost term in the agents' OCPs (``[[cost.terms]]``): a registered ``kind``
    (common/plugins.py ``quad_formation.cost_terms``; built in: ``velocity``) and its numbers."""

    kind: str = ""
    weight: float = 1.0
    """The term's weight (its unit is the term's: ``velocity``, s/m^2 over the horizon)."""
    values: tuple[float, ...] = ()
    """Any further numbers the term reads (its documentation says which)."""
    roles: str = "all"
    """Whose OCPs it is in: all | leader | followers."""
    options: dict[str, Any] = field(default_factory=dict)
    """The term's own settings (a TOML table), checked by its factory's ``validate_options``."""

    def validate(self, path: str) -> None:
        _registered(f"{path}.kind", self.kind, COST_TERMS)
        _check_options(path, COST_TERMS, self.kind, self.options)
        _non_negative(f"{path}.weight", self.weight)
        _one_of(f"{path}.roles", self.roles, ("all", "leader", "followers"))


@dataclass(frozen=True)
class CostSpec:
    """Weights of each agent's OCP (paper, Table II)."""

    q_diag: tuple[float, ...] = (1.0, 1.0)
    """Leader's tracking weight Q on Gamma - Gamma_r (1/m^2)."""
    r_diag: tuple[float, ...] = (1.0, 1.0)
    """Control weight R on (u1 - m g, u2) (1/N^2, 1/(N m)^2)."""
    p_diag: tuple[float, ...] = (1.0,) * NX
    """Terminal weight P on the error to the reference (leader) or slot (follower) state,
    when ``terminal`` is ``"diagonal"`` (Table II's P = I6)."""
    terminal: str = "diagonal"
    """The receding horizon's terminal weight: ``"lqr"``, the cost-to-go of the agent's own
    unconstrained LQR (the discrete Riccati equation of its model and running cost,
    agents/terminal.py), or ``"diagonal"``, diag(``p_diag``).  ``formation paper``'s
    open-loop problem always takes Table II's diagonal P."""
    terminal_reach_m: float = 10.0
    """How far off its place (m, at rest) the bounded inputs must still bring an agent back
    from: the stoppable terminal box comes from the LQR whose response from there stays
    within the input bounds (agents/terminal.py); 0: no box, and the ``"lqr"`` terminal
    weight takes Table II's R."""
    terminal_set: str = "stoppable"
    """``"stoppable"``: the window must end with speeds, roll and roll rate inside the box
    the reach LQR's response passes through (soft, penalised exactly), from which the
    bounded inputs can still stop; ``"none"``: no terminal constraint."""
    terminal_stop_weight: float = 100.0
    """Penalty on the stoppable box's slack: w (s + s^2) (per m/s, rad, rad/s)."""
    beta: float = 1.0
    """Follower's inter-agent distance penalty weight (1/m^2)."""
    slot_weight: float = 0.0
    """Follower's running weight on the slot position error (1/m^2); 0 leaves it to P."""
    roll_bound_rad: float = 0.0
    """A soft state bound |phi| <= roll_bound_rad in every OCP (0: none, as Table II); the
    attitude-bound scenario's reading of the paper's pi/10."""
    roll_slack_weight: float = 1000.0
    """Penalty on the roll bound's slack s: dt w (s + s^2) per step (1/rad, 1/rad^2)."""
    attitude_diag: tuple[float, ...] = (0.0, 0.0)
    """Every agent's running weight on roll phi (1/rad^2) and roll rate phi' (s^2/rad^2):
    not in Table II (0, 0 is its literal cost); a small roll-rate weight damps the lateral
    loop under noise (docs/architecture.md).  In space one per angle and body rate (phi,
    theta, psi, p, q, r)."""
    attitude_about: str = "zero"
    """What ``attitude_diag`` weighs the attitude's departure from: ``"zero"`` (level and
    at rest: the plane's cost) or ``"reference"`` (the reference's or the slot's own
    attitude, the tilt a curved path needs: a spatial scenario's default)."""
    terms: tuple[CostTermSpec, ...] = ()
    """More terms, from outside (agents/problem.py), in every agent's OCP of their roles."""

    def sizes(self, layout: Layout) -> dict[str, int]:
        """The entries each weight takes for a vehicle of ``layout``."""
        return {
            "q_diag": layout.dim,
            "r_diag": layout.nu,
            "p_diag": layout.nx,
            "attitude_diag": len(layout.attitude),
        }

    def validate(self, path: str) -> None:
        for name in ("q_diag", "r_diag", "p_diag", "attitude_diag"):  # their sizes: _check_dimensions
            values = getattr(self, name)
            if any(v < 0 for v in values):
                raise ScenarioError(f"{path}.{name}", f"weights must be >= 0, got {list(values)}")
        if any(v <= 0 for v in self.r_diag):
            raise ScenarioError(f"{path}.r_diag", f"R must be positive definite, got {list(self.r_diag)}")
        for name, kinds in (
            ("terminal", TERMINAL_KINDS),
            ("terminal_set", TERMINAL_SETS),
            ("attitude_about", ATTITUDE_ABOUT),
        ):
            if getattr(self, name) not in kinds:
                raise ScenarioError(
                    f"{path}.{name}", f"must be one of {list(kinds)}, got {getattr(self, name)!r}"
                )
        _require(
            path,
            self,
            positive=("roll_slack_weight", "terminal_stop_weight"),
            non_negative=("beta", "roll_bound_rad", "slot_weight", "terminal_reach_m"),
        )


@dataclass(frozen=True)
class SensorSpec:
    """One sensor of a ``custom`` set."""

    name: str = "fix"
    states: tuple[str, ...] = ("y", "z")
    """State names it observes (common.model.STATE_NAMES)."""
    sigma: tuple[float, ...] = (0.2, 0.2)
    """Noise standard deviation per observed state, in its unit (m, m/s, rad, rad/s)."""

    def validate(self, path: str) -> None:  # whether each is a state: _check_dimensions
        if len(set(self.states)) != len(self.states) or not self.states:
            raise ScenarioError(f"{path}.states", f"needs distinct states, got {list(self.states)}")
        if len(self.sigma) != len(self.states):
            raise ScenarioError(f"{path}.sigma", f"needs {len(self.states)} entries, got {len(self.sigma)}")
        if any(s < 0 for s in self.sigma):
            raise ScenarioError(f"{path}.sigma", f"must be >= 0, got {list(self.sigma)}")


@dataclass(frozen=True)
class SensorsSpec:
    """What each quadrotor's sensors measure (the plant publishes only that)."""

    set: str = "fix_imu"
    """fix_imu: a position fix (y, z) with sigma = noise.sigma (Table I) and an IMU (roll,
    roll rate) with ``imu_sigma``, velocities unmeasured | full_state: every state, with
    noise.sigma times noise.localisation_gain_diag (the paper's literal reading) | custom:
    the ``devices`` below."""
    imu_sigma: tuple[float, ...] = (0.01, 0.02)
    """fix_imu's IMU noise on roll (rad) and roll rate (rad/s)."""
    devices: tuple[SensorSpec, ...] = ()
    """The sensors of a ``custom`` set."""
    relative_range_m: float = 5.0
    """A UWB-class relative sensor: the range and bearing to every other agent within this
    distance (m); 0: none.  Its readings check each neighbour's broadcast plan and correct
    the separation's prediction of it (agents/separation.py)."""
    relative_sigma: tuple[float, ...] = (0.05, 0.05)
    """The relative sensor's noise on range (m) and bearing (rad), on when the noise kind
    includes localisation."""

    def validate(self, path: str) -> None:
        _one_of(f"{path}.set", self.set, SENSOR_SETS)
        if any(s < 0 for s in self.imu_sigma):  # its size: _check_dimensions
            raise ScenarioError(f"{path}.imu_sigma", f"needs entries >= 0, got {list(self.imu_sigma)}")
        if any(s < 0 for s in self.relative_sigma):  # its size: _check_dimensions
            raise ScenarioError(
                f"{path}.relative_sigma", f"needs entries >= 0, got {list(self.relative_sigma)}"
            )
        _non_negative(f"{path}.relative_range_m", self.relative_range_m)
        if self.set == "custom" and not self.devices:
            raise ScenarioError(f"{path}.devices", "a custom sensor set needs at least one device")
        seen: set[str] = set()
        for i, device in enumerate(self.devices):
            twice = seen & set(device.states)
            if twice:
                raise ScenarioError(f"{path}.devices[{i}].states", f"{sorted(twice)} observed twice")
            seen |= set(device.states)

    def model(self, noise: "NoiseSpec", layout: Layout = PLANAR) -> SensorModel:
        """The sensors of this set on a vehicle of ``layout`` under ``noise`` (its sigma,
        mean and whether it is on)."""
        if self.set == "fix_imu":
            sensors = (
                Sensor("fix", layout.position, (noise.sigma,) * layout.dim),
                Sensor("imu", layout.imu, tuple(self.imu_sigma)),
            )
        elif self.set == "full_state":
            sigma = tuple(noise.sigma * g for g in noise.localisation_gain_diag)
            sensors = (Sensor("full_state", tuple(range(layout.nx)), sigma),)
        else:
            sensors = tuple(
                Sensor(d.name, tuple(layout.index(s) for s in d.states), tuple(d.sigma)) for d in self.devices
            )
        return SensorModel(sensors, noisy=noise.localisation, mean=noise.mean, names=layout.state_names)


@dataclass(frozen=True)
class EstimatorSpec:
    """Each agent's state estimator (agents/estimator.py)."""

    kind: str = "kalman"
    """kalman: a Kalman filter on the exact ZOH model | none: the measurement is the state
    (only where the sensors measure every state)."""
    q_scale: float = 0.7
    """Tuning knob: the filter assumes the model's process noise (noise.sigma on the rate
    rows when process noise is on, else ``process_floor``) times this; > 1 trusts the
    readings more, < 1 the model (0.7: the closed loop's best over seeds, docs/results.md)."""
    process_floor: float = 0.002
    """Least process-noise sigma the filter assumes per rate row (m/s^2, rad/s^2), so it
    keeps tracking a plant that departs from the model (nonlinear plant, no noise)."""
    measurement_floor: float = 1e-4
    """Least measurement sigma the filter assumes (noise off: readings are trusted)."""
    disturbance_sigma: float = 0.0
    """> 0: also estimate an acceleration bias on the rate rows, a random walk of this sigma
    per interval (m/s^2, rad/s^2), and plan with it (offset-free MPC); 0: off."""
    options: dict[str, Any] = field(default_factory=dict)
    """A plug-in estimator's own settings (a TOML table), read by its factory from the
    scenario and checked by its ``validate_options`` (docs/extending.md); the built-in
    estimators take none."""

    def validate(self, path: str) -> None:
        _registered(f"{path}.kind", self.kind, ESTIMATORS)
        _check_options(path, ESTIMATORS, self.kind, self.options)
        _require(
            path,
            self,
            positive=("q_scale", "process_floor", "measurement_floor"),
            non_negative=("disturbance_sigma",),
        )


@dataclass(frozen=True)
class PlantSpec:
    """The simulated world."""

    model: str = "linear"
    """linear: the paper's hover linearisation, exact ZOH (the agents' own model) |
    nonlinear: the planar quadrotor y'' = -(u1/m) sin phi, z'' = (u1/m) cos phi - g."""

    def validate(self, path: str) -> None:
        _one_of(f"{path}.model", self.model, PLANT_MODELS)


REFERENCE_KINDS = {"sine": "planar", "helix": "spatial", "lemniscate": "spatial", "waypoints": "spatial"}
"""The leader's references, and the vehicle kind each is drawn for."""


@dataclass(frozen=True)
class ReferenceSpec:
    """The leader's reference: ``sine``, Gamma_r(t) = (y0 + v t, z0 + a sin(omega t)) in the
    plane; in space ``helix``, (cx + R cos(w t), cy + R sin(w t), z0 + c t), or
    ``lemniscate``, (cx + R sin(w t), cy + (R / 2) sin(2 w t), z0), or ``waypoints``, through
    each of ``waypoints_m`` from rest to rest (common/spatial_reference.py)."""

    kind: str = "sine"
    y_speed_m_s: float = 0.5
    y_start_m: float = 0.0
    z_offset_m: float = 1.0
    z_amplitude_m: float = 0.5
    z_omega_rad_s: float = 0.5
    radius_m: float = 1.0
    """Helix: its radius R; lemniscate: its half width (m)."""
    omega_rad_s: float = 0.5
    """Helix, lemniscate: the rate w (rad/s)."""
    climb_m_s: float = 0.1
    """Helix: its climb rate c (m/s)."""
    centre_m: tuple[float, ...] = (0.0, 0.0)
    """Helix, lemniscate: the axis or centre (cx, cy) (m)."""
    z_start_m: float = 1.0
    """Helix: the height at t = 0; lemniscate: its height (m)."""
    waypoints_m: tuple[tuple[float, ...], ...] = ()
    """Waypoints: the (x, y, z) points in order (m), two or more."""
    speed_m_s: float = 0.5
    """Waypoints: the most speed between two (m/s): each leg a minimum-jerk quintic."""

    def validate(self, path: str) -> None:
        if self.kind not in REFERENCE_KINDS:
            raise ScenarioError(f"{path}.kind", f"must be one of {list(REFERENCE_KINDS)}, got {self.kind!r}")
        _non_negative(f"{path}.z_omega_rad_s", self.z_omega_rad_s)
        _positive(f"{path}.radius_m", self.radius_m)
        if len(self.centre_m) != 2:
            raise ScenarioError(f"{path}.centre_m", f"needs (x, y), got {list(self.centre_m)}")
        _positive(f"{path}.speed_m_s", self.speed_m_s)
        if self.kind == "waypoints" and len(self.waypoints_m) < 2:
            raise ScenarioError(
                f"{path}.waypoints_m", f"needs two or more points, got {len(self.waypoints_m)}"
            )
        for i, point in enumerate(self.waypoints_m):
            if len(point) != 3:
                raise ScenarioError(f"{path}.waypoints_m[{i}]", f"needs (x, y, z), got {list(point)}")

    def trajectory(self) -> SineReference | HelixReference | LemniscateReference | WaypointsReference:
        """The reference of this kind (``state(t_s)`` in its vehicle's layout)."""
        centre = (self.centre_m[0], self.centre_m[1])
        if self.kind == "helix":
            return HelixReference(self.radius_m, self.omega_rad_s, self.climb_m_s, centre, self.z_start_m)
        if self.kind == "lemniscate":
            return LemniscateReference(self.radius_m, self.omega_rad_s, centre, self.z_start_m)
        if self.kind == "waypoints":
            points = tuple((p[0], p[1], p[2]) for p in self.waypoints_m)
            return WaypointsReference(points, self.speed_m_s)
        return SineReference(
            y_speed_m_s=self.y_speed_m_s,
            y_start_m=self.y_start_m,
            z_offset_m=self.z_offset_m,
            z_amplitude_m=self.z_amplitude_m,
            z_omega_rad_s=self.z_omega_rad_s,
        )


@dataclass(frozen=True)
class FormationChange:
    """From ``at_s`` on, the agents take the formation's slots in ``order`` (a permutation
    of ``agents.ids``; the leader's own entry is skipped, whoever leads)."""

    at_s: float = 0.0
    order: tuple[str, ...] = ()

    def validate(self, path: str) -> None:
        _non_negative(f"{path}.at_s", self.at_s)
        if len(set(self.order)) != len(self.order):
            raise ScenarioError(f"{path}.order", f"names an agent twice: {list(self.order)}")


@dataclass(frozen=True)
class FormationSpec:
    """The formation the followers hold behind the leader."""

    kind: str = "triangle"
    """triangle (the paper's, 3 agents) | wedge | line_abreast | line_trail | polygon | slots."""
    d_leader_follower_m: float = 0.5
    """Triangle: leader-follower distance (m)."""
    d_follower_follower_m: float = 0.5
    """Triangle: follower-follower distance (m)."""
    spacing_m: float = 0.5
    """Wedge, lines, polygon: distance between neighbouring slots (m)."""
    slots: tuple[tuple[float, ...], ...] = ()
    """Kind "slots": one (y, z) offset from the leader per follower, in agent order (m)."""
    changes: tuple[FormationChange, ...] = ()
    """Timed reassignments of the slots (scenarios/swap.toml: f1 and f2 swap at 4 s), in
    increasing ``at_s``."""
    options: dict[str, Any] = field(default_factory=dict)
    """A plug-in formation's own settings (a TOML table), handed to its factory as
    ``options=`` and checked by its ``validate_options``; the built-in kinds take none."""

    def validate(self, path: str) -> None:
        _registered(f"{path}.kind", self.kind, FORMATIONS)
        _positive(f"{path}.d_leader_follower_m", self.d_leader_follower_m)
        _positive(f"{path}.d_follower_follower_m", self.d_follower_follower_m)
        _positive(f"{path}.spacing_m", self.spacing_m)
        if self.kind == "triangle" and self.d_leader_follower_m <= self.d_follower_follower_m / 2:
            raise ScenarioError(
                f"{path}.d_leader_follower_m",
                "must exceed d_follower_follower_m / 2 for a triangle",
            )
        for i, slot in enumerate(self.slots):
            if len(slot) not in (2, 3):
                raise ScenarioError(f"{path}.slots[{i}]", f"needs (y, z) or (x, y, z), got {list(slot)}")
        times = [c.at_s for c in self.changes]
        if times != sorted(times):
            raise ScenarioError(f"{path}.changes", f"at_s must increase, got {times}")
        _check_options(path, FORMATIONS, self.kind, self.options)


@dataclass(frozen=True)
class AgentsSpec:
    """Who flies: agent ids and which one leads."""

    ids: tuple[str, ...] = ("leader", "f1", "f2")
    leader: str = "leader"
    """An id from ``ids``, or "random" to draw one from the scenario seed (paper, assumption ii)."""

    def validate(self, path: str) -> None:
        if len(self.ids) < 2:
            raise ScenarioError(f"{path}.ids", f"needs at least 2 agents, got {len(self.ids)}")
        seen: set[str] = set()
        for agent in self.ids:
            if not agent or not agent.replace("_", "").replace("-", "").isalnum():
                raise ScenarioError(f"{path}.ids", f"agent id {agent!r} must be alphanumeric, '-' or '_'")
            if agent in seen:
                raise ScenarioError(f"{path}.ids", f"duplicate agent id {agent!r}")
            seen.add(agent)
        if self.leader != "random" and self.leader not in self.ids:
            raise ScenarioError(f"{path}.leader", f"{self.leader!r} is not among the agents {list(self.ids)}")


@dataclass(frozen=True)
class SolverSpec:
    """Ipopt settings of every agent's OCP, and the faster method of each role."""

    leader_method: str = "ipopt"
    """The leader's OCP is a convex QP: "ipopt" (the paper's solver), "piqp" (CasADi's
    qpsol with the PIQP interior-point QP solver) or "daqp" (the QP condensed to its inputs,
    solved by the DAQP active-set solver; not with a soft roll bound); Ipopt when the fast
    one fails, counted."""
    follower_method: str = "ipopt"
    """"ipopt", "gn" (Gauss-Newton SQP on the problem condensed to its inputs, each QP by
    DAQP; not with a soft roll bound) or "sqp" (CasADi's sqpmethod, its QPs by PIQP), both
    warm-started from the shifted plan; Ipopt when the fast one fails, counted."""
    plan_model: str = "linear"
    """The model every OCP plans on (agents/plan_model.py): "linear", the paper's hover
    linearisation (exact ZOH), or "nonlinear", the planar quadrotor by RK4 (nonlinear
    MPC: Ipopt, or "rti" for a method; the condensed and QP methods take the linear one only)."""
    plan_substeps: int = 1
    """RK4 steps per control interval of the nonlinear planning model."""
    move_block: int = 1
    """Move blocking: each free input of an OCP is held over this many control intervals
    (1: a move per interval).  A window twice as long with blocks of 2 has the same number
    of free moves (docs/results.md "The horizon as a lever")."""
    max_iter: int = 200
    cold_max_iter: int = 1000
    """Ipopt's iteration cap on a cold solve (an OCP's first, or its first after a reset: no
    shifted plan to start from).  Far from its place the first solve needs more than a
    warm one (attitude-bound f1 10 m off its slot: over 200), and a capped one flies the
    fail-safe."""
    tol: float = 1e-8
    max_wall_time_s: float = 0.5
    """Time cap on one solve (s); past it the agent applies its safe control."""
    linear_solver: str = "mumps"
    compiled: bool = False
    """Evaluate the OCPs from C generated by CasADi and compiled with ``cc``, cached on disk
    (agents/compiled.py); the same solutions as CasADi's virtual machine (tests), a first
    start a few seconds longer per problem shape."""

    def validate(self, path: str) -> None:
        _registered(f"{path}.leader_method", self.leader_method, LEADER_METHODS)
        _registered(f"{path}.follower_method", self.follower_method, FOLLOWER_METHODS)
        _one_of(f"{path}.plan_model", self.plan_model, PLAN_MODELS)
        for name in ("max_iter", "cold_max_iter", "plan_substeps", "move_block"):
            if getattr(self, name) < 1:
                raise ScenarioError(f"{path}.{name}", f"must be >= 1, got {getattr(self, name)}")
        _require(path, self, positive=("tol", "max_wall_time_s"))


@dataclass(frozen=True)
class RuntimeSpec:
    """Distributed runtime timing."""

    step_deadline_s: float = 2.0
    """Lockstep: how long the plant waits for a step's controls before the failsafe (s)."""
    start_timeout_s: float = 60.0
    """How long the plant waits for every participant before step 0 (s)."""

    def validate(self, path: str) -> None:
        _require(path, self, positive=("step_deadline_s", "start_timeout_s"))


@dataclass(frozen=True)
class LinksSpec:
    """Fault study: lossy, late links for measurements, controls and plans."""

    drop_probability: float = 0.0
    """Fraction of those messages each sender loses (seeded)."""
    delay_ms: float = 0.0
    """Added latency of every message that gets through (ms)."""

    def validate(self, path: str) -> None:
        if not 0.0 <= self.drop_probability <= 1.0:
            raise ScenarioError(
                f"{path}.drop_probability", f"must be in [0, 1], got {self.drop_probability!r}"
            )
        _non_negative(f"{path}.delay_ms", self.delay_ms)


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle: in the plane a disc in the YZ-plane (a pillar seen end on); in
    space a sphere, or a vertical cylinder (a pillar) through (x, y) of every height."""

    kind: str = "disc"
    """disc (planar) | sphere | cylinder (spatial)."""
    x_m: float = 0.0
    """In space: the centre's (sphere) or the axis's (cylinder) x (m)."""
    y_m: float = 0.0
    z_m: float = 0.0
    """The centre's height (disc, sphere; a cylinder has every height) (m)."""
    radius_m: float = 0.1

    def validate(self, path: str) -> None:
        _one_of(f"{path}.kind", self.kind, OBSTACLE_KINDS)
        _positive(f"{path}.radius_m", self.radius_m)

    def centres(self, positions: np.ndarray) -> np.ndarray:
        """The point each of ``positions`` (K, d) is measured from (m), (K, d): a disc's
        centre (y, z) in the plane, a sphere's (x, y, z), a vertical cylinder's axis at
        each position's own height."""
        positions = np.asarray(positions, dtype=float)
        k, d = positions.shape
        if d == 2:
            return np.tile([self.y_m, self.z_m], (k, 1))
        centre = np.tile([self.x_m, self.y_m, self.z_m], (k, 1))
        if self.kind == "cylinder":
            centre[:, 2] = positions[:, 2]
        return centre

    def clearance_m(self, positions: np.ndarray) -> np.ndarray:
        """How far each of ``positions`` (K, d) is outside the obstacle's surface (m; < 0
        inside), (K,)."""
        return (
            np.linalg.norm(np.asarray(positions, dtype=float) - self.centres(positions), axis=-1)
            - self.radius_m
        )


@dataclass(frozen=True)
class SafetySpec:
    """Separation between agents (agents/separation.py, docs/architecture.md "Separation")."""

    separation_m: float = 0.3
    """Least centre-to-centre distance every agent keeps from every other (m; the default,
    and paper.toml's, about twice a Crazyflie-class vehicle's 0.13 m span); 0 leaves the
    separation constraint out, and with it the other agents' plans an agent needs
    (``--separation 0``: the paper's problem as published)."""
    confidence_sigmas: float = 4.0
    """The constraint is tightened by this many standard deviations of the two agents'
    combined position uncertainty along the separating normal (their filters' covariances,
    each broadcast with its plan): a chance constraint."""
    leader_confidence_sigmas: float = 2.0
    """The leader's own tightening (standard deviations): the leader has right of way, the
    followers yield by ``confidence_sigmas``, and the leader keeps only this much margin
    beyond ``separation_m`` (a swarm whose leader yields as much as its followers drifts
    off the reference: docs/results.md "Separation")."""
    right_of_way: bool = True
    """Priority-based separation: against an agent of lower priority (after it in the
    succession order, the current leader first) that can give way to it (its plans believed:
    not silent, not suspect), an agent keeps only ``inner_m``, untightened; the lower one
    carries the separation, tightened by ``yield_confidence_sigmas``, so separation costs
    the leader nothing (docs/results.md "Right of way").  Off: every agent keeps the
    separation from every other, followers by ``confidence_sigmas``."""
    priority: str = "leader"
    """With ``right_of_way``, who outranks whom: "leader" (the leader before every
    follower, the followers alike: among themselves each keeps ``confidence_sigmas``) or
    "succession" (the leader, then the succession order: f1 before f2 ...; the last
    follower then gives way to everyone, at a cost to its formation: docs/results.md
    "Right of way")."""
    inner_m: float = 0.15
    """With ``right_of_way``: the least distance (m) a higher-priority agent keeps from a
    lower one that gives way to it."""
    yield_confidence_sigmas: float = 6.0
    """With ``right_of_way``: the tightening (standard deviations) of an agent giving way to
    a higher one it believes; against suspects, silent agents and obstacles an agent keeps
    ``confidence_sigmas`` (the leader ``leader_confidence_sigmas``)."""
    activation_m: float = 0.5
    """A horizon step's half-plane is posed only where the predicted distance comes within
    this much of the tightened separation (m); farther ones are left out (on demand)."""
    reach_m: float = 2.0
    """An other agent is followed (its plans subscribed to, decoded, checked and kept clear
    of) once the relative sensor reads it within this range (m), from two steps later (its
    plans then sure to come), until it reads it ``REACH_RELEASE`` times as far or not at all;
    those within it at the start are followed from the start.  0, or no relative sensor
    (``sensors.relative_range_m = 0``): every other agent, always.  Beyond the relative
    sensor's range no agent is read, so the smaller of the two rules."""
    nearest_others: int = 8
    """The most other agents an OCP carries separation rows for: those with a posed row,
    the nearest over the horizon first; the rest are left out of that solve and counted
    (the problem's size is then independent of the swarm's).  Obstacles come on top."""
    penalty: float = 100.0
    """Weight of the exact penalty on the separation's slack s >= 0: w (s + s^2), per other
    agent (1/m, 1/m^2); large enough that a feasible problem's optimum keeps the constraint."""
    rotation_rad: float = 0.0
    """Every half-plane's normal is turned by this angle (rad, counter-clockwise in the
    YZ-plane) from the line between the two agents: two agents meeting head on both give way
    the same way round (a right-hand rule; what the turned half-plane admits still keeps the
    separation).  Off by default: it cost a follower beside a lying neighbour its formation
    and did not bring the swap back faster (docs/results.md, "Separation")."""
    gate_probability: float = 0.9999
    """A neighbour's broadcast position fails the check when its chi-square (2 dof) against
    the relative sensor's reading exceeds this quantile."""
    suspect_after: int = 5
    """Consecutive failed checks that make a neighbour suspect (then held at its sensed
    position, not its plan, for the separation and the formation terms)."""
    relative_gain: float = 0.3
    """Weight of each new reading in the filtered offset between a neighbour's plan and
    where the relative sensor sees it (0-1]."""
    silent_growth_m_s: float = 0.2
    """A plan's position uncertainty grows by this much per second of its age (m/s): an
    agent that broadcasts nothing is still avoided, ever more widely, up to
    ``silent_sigma_max_m``.  While the relative sensor reads it, it is avoided where it is
    sensed instead."""
    guard_sensed: bool = False
    """Keep clear of every other agent's sensed track too, not only of its believed plan:
    at each horizon step of whichever of the two comes closer to one's own plan.  A liar is
    then avoided where it flies before it is found suspect (docs/results.md "A lying
    rammer"); off, an agent whose plans are believed is kept clear of where they say."""
    track_growth_m_s: float = 0.0
    """A sensed track's position uncertainty (a suspect's, a silent agent's: extrapolated
    at its sensed velocity) grows by this much per second ahead over the horizon (m/s), up
    to ``silent_sigma_max_m``: a track that may turn is avoided more widely the farther
    ahead.  0: the same uncertainty at every step (a suspect that flies its slot beside
    one's own keeps the formation; docs/results.md "A lying rammer")."""
    silent_sigma_max_m: float = 0.2
    """The most a silent agent's position uncertainty grows to (m): more would push the
    others far off their course for an agent that is in all likelihood hovering in place."""

    def validate(self, path: str) -> None:
        if not abs(self.rotation_rad) < np.pi / 2:
            raise ScenarioError(
                f"{path}.rotation_rad", f"must be within (-pi/2, pi/2), got {self.rotation_rad!r}"
            )
        if not 0.5 < self.gate_probability < 1.0:
            raise ScenarioError(
                f"{path}.gate_probability", f"must be in (0.5, 1), got {self.gate_probability!r}"
            )
        if self.relative_gain > 1.0:
            raise ScenarioError(f"{path}.relative_gain", f"must be in (0, 1], got {self.relative_gain!r}")
        _one_of(f"{path}.priority", self.priority, ("succession", "leader"))
        if self.right_of_way and self.separation_m > 0 and not 0 <= self.inner_m <= self.separation_m:
            raise ScenarioError(
                f"{path}.inner_m", f"must be in [0, separation_m = {self.separation_m}], got {self.inner_m!r}"
            )
        _require(
            path,
            self,
            positive=("penalty", "suspect_after", "relative_gain", "nearest_others"),
            non_negative=(
                "separation_m",
                "confidence_sigmas",
                "leader_confidence_sigmas",
                "yield_confidence_sigmas",
                "activation_m",
                "reach_m",
                "silent_growth_m_s",
                "track_growth_m_s",
                "silent_sigma_max_m",
                "obstacle_clearance_m",
            ),
        )

    obstacles: tuple[Obstacle, ...] = ()
    """Static discs every agent keeps clear of by ``obstacle_clearance_m`` beyond their
    radius (scenarios/pillar.toml), with or without the separation between agents."""
    obstacle_clearance_m: float = 0.15
    """Least distance kept from an obstacle's edge (m), tightened by ``confidence_sigmas``
    of the agent's own position estimate (an obstacle is where the map says, the agent
    only where its filter says)."""

    @property
    def enabled(self) -> bool:
        return self.separation_m > 0


@dataclass(frozen=True)
class Scenario:
    """One mission.  ``agents.leader`` is always a concrete id once loaded."""

    name: str = "paper"
    seed: int = 2024
    time: TimeSpec = field(default_factory=TimeSpec)
    vehicle: VehicleSpec = field(default_factory=VehicleSpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    cost: CostSpec = field(default_factory=CostSpec)
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    formation: FormationSpec = field(default_factory=FormationSpec)
    agents: AgentsSpec = field(default_factory=AgentsSpec)
    solver: SolverSpec = field(default_factory=SolverSpec)
    runtime: RuntimeSpec = field(default_factory=RuntimeSpec)
    links: LinksSpec = field(default_factory=LinksSpec)
    sensors: SensorsSpec = field(default_factory=SensorsSpec)
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    plant: PlantSpec = field(default_factory=PlantSpec)
    safety: SafetySpec = field(default_factory=SafetySpec)

    @property
    def layout(self) -> Layout:
        """Where the position and the rest sit in every agent's state (common/layout.py)."""
        return self.vehicle.layout

    def sensor_model(self) -> SensorModel:
        """Every agent's sensors under this scenario's noise."""
        return self.sensors.model(self.noise, self.layout)

    def relative_sensor(self) -> RelativeSensor | SpatialRelativeSensor:
        """Every agent's relative sensor to the others under this scenario's noise: range
        and bearing in the plane, range, azimuth and elevation in space."""
        sigma = tuple(self.sensors.relative_sigma)
        if self.layout.kind == "spatial":
            return SpatialRelativeSensor(
                self.sensors.relative_range_m, (sigma[0], sigma[1], sigma[2]), self.noise.localisation
            )
        return RelativeSensor(self.sensors.relative_range_m, (sigma[0], sigma[1]), self.noise.localisation)

    @property
    def leader(self) -> str:
        return self.agents.leader

    @property
    def followers(self) -> tuple[str, ...]:
        return tuple(a for a in self.agents.ids if a != self.agents.leader)

    def formation_order(self, t_s: float = 0.0) -> tuple[str, ...]:
        """The order in which the agents take the slots at time ``t_s`` (s): ``agents.ids``
        until the first of ``formation.changes``, then each change's ``order``."""
        order = self.agents.ids
        for change in self.formation.changes:
            if t_s + 1e-9 >= change.at_s:
                order = change.order
        return order

    def formation_geometry(self, leader: str | None = None, t_s: float = 0.0) -> Formation:
        """Slots and distance graph for these agents, around ``leader`` (default: the scenario's),
        as they stand at time ``t_s`` (s; ``formation.changes``).

        The followers take the slots in scenario order (or a change's), so every agent derives
        the same formation for the same leader and time (after a handover, too).
        """
        lead = leader or self.leader
        followers = tuple(a for a in self.formation_order(t_s) if a != lead)
        f = self.formation
        try:
            return build_formation(
                f.kind,
                lead,
                followers,
                spacing_m=f.spacing_m,
                d_leader_follower_m=f.d_leader_follower_m,
                d_follower_follower_m=f.d_follower_follower_m,
                slots=tuple(tuple(s) for s in f.slots),
                options=f.options,
            )
        except ValueError as exc:
            raise ScenarioError("formation", str(exc).removeprefix("formation: ")) from None

    def succession(self) -> tuple[str, ...]:
        """Who leads after whom: the scenario's agents in order, starting at its leader."""
        ids = self.agents.ids
        i = ids.index(self.leader)
        return ids[i:] + ids[:i]

    def initial_states(self) -> dict[str, np.ndarray]:
        """Leader on the reference state at t = 0; followers on their slots at its velocity."""
        ref0 = self.reference.trajectory().state(0.0)
        geometry = self.formation_geometry()
        out = {}
        for agent in self.agents.ids:
            x0 = ref0.copy()
            x0[list(self.layout.position)] += geometry.offset(agent)
            out[agent] = x0
        return out


def _check_options(path: str, registry: Registry, name: str, options: dict[str, Any]) -> None:
    """A plug-in's ``options`` checked by its factory's ``validate_options(options, path)``
    (which raises ScenarioError naming the key); a factory without one takes none."""
    if not options:
        return
    factory = registry.load(name)
    check = getattr(factory, "validate_options", None)
    if check is None:
        raise ScenarioError(
            f"{path}.options", f"{registry.kind} {name!r} takes no options, got {sorted(options)}"
        )
    try:
        check(dict(options), f"{path}.options")
    except ScenarioError:
        raise
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{path}.options", str(exc)) from None


def _check_type(path: str, hint: Any, value: Any) -> Any:
    """Coerce ``value`` to the field type ``hint`` or raise a ScenarioError naming ``path``."""
    origin = typing.get_origin(hint)
    if origin is tuple:
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        if not isinstance(value, list | tuple):
            raise ScenarioError(path, f"expected a list, got {type(value).__name__}")
        return tuple(_check_type(f"{path}[{i}]", item, v) for i, v in enumerate(value))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(path, f"expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(path, f"must be finite, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(path, f"expected an integer, got {type(value).__name__} {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(path, f"expected true or false, got {type(value).__name__} {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(path, f"expected a string, got {type(value).__name__} {value!r}")
        return value
    if origin is dict:
        if not isinstance(value, dict):
            raise ScenarioError(path, f"expected a table, got {type(value).__name__} {value!r}")
        return dict(value)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _build(hint, value, path)
    raise TypeError(f"unsupported scenario field type {hint!r} at {path}")  # a bug, not bad input


def _build(cls: type, table: Any, path: str) -> Any:
    if not isinstance(table, dict):
        raise ScenarioError(path or "<root>", f"expected a table, got {type(table).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in table:
        if key not in names:
            raise ScenarioError(_join(path, key), f"unknown key (known: {', '.join(sorted(names))})")
    values = {k: _check_type(_join(path, k), hints[k], v) for k, v in table.items()}
    obj = cls(**values)
    if hasattr(obj, "validate"):
        obj.validate(path)
    return obj


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


SPATIAL_DEFAULTS: dict[str, Any] = {
    "vehicle.ixx_kg_m2": 1.657171e-5,
    "noise.process_gain_diag": [1.0] * 12,
    "noise.localisation_gain_diag": [1.0] * 3 + [0.0] * 9,
    "cost.q_diag": [1.0] * 3,
    "cost.r_diag": [1.0, 1e4, 1e4, 1e4],
    "cost.p_diag": [1.0] * 12,
    "cost.attitude_diag": [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
    "cost.attitude_about": "reference",
    "sensors.imu_sigma": [0.01] * 3 + [0.02] * 3,
    "sensors.relative_sigma": [0.05] * 3,
    "reference.kind": "helix",
    "formation.kind": "cone",
}
"""What a ``vehicle.kind = "spatial"`` scenario takes for a key it leaves out, where the
plane's default would not fit (scenarios/helix.toml sets each and says why): a
Crazyflie 2.x's roll inertia, every per-state and per-input list sized for 12 states and
4 inputs, a reference and a formation drawn in space."""


def with_spatial_defaults(raw: dict[str, Any]) -> dict[str, Any]:
    """``raw`` with :data:`SPATIAL_DEFAULTS` filled in where it leaves them out, when its
    vehicle flies in space (unchanged otherwise)."""
    vehicle = raw.get("vehicle")
    if not (isinstance(vehicle, dict) and vehicle.get("kind") == "spatial"):
        return raw
    out = _deep_copy(raw)
    for dotted, value in SPATIAL_DEFAULTS.items():
        section, key = dotted.split(".")
        table = out.setdefault(section, {})
        if isinstance(table, dict):
            table.setdefault(key, _deep_copy(value))
    return out


def from_dict(raw: dict[str, Any]) -> Scenario:
    """Validate a raw (TOML-shaped) dict into a Scenario; resolves ``agents.leader = "random"``;
    a spatial vehicle's lists default to space's (:data:`SPATIAL_DEFAULTS`)."""
    scenario: Scenario = _build(Scenario, with_spatial_defaults(raw), "")
    if scenario.agents.leader == "random":
        rng = np.random.default_rng(scenario.seed)
        leader = scenario.agents.ids[int(rng.integers(len(scenario.agents.ids)))]
        scenario = dataclasses.replace(scenario, agents=dataclasses.replace(scenario.agents, leader=leader))
    _check_dimensions(scenario)  # the agents fit the formation, in the vehicle's dimension
    for i, change in enumerate(scenario.formation.changes):
        if sorted(change.order) != sorted(scenario.agents.ids):
            raise ScenarioError(
                f"formation.changes[{i}].order",
                f"must name every agent once ({list(scenario.agents.ids)}), got {list(change.order)}",
            )
    _check_estimator(scenario)
    _check_condensed_methods(scenario)
    _check_separation_methods(scenario)
    _check_plan_methods(scenario)
    steps, block = scenario.time.horizon_steps, scenario.solver.move_block
    if block > steps:
        raise ScenarioError("solver.move_block", f"must be at most the window's {steps} steps, got {block}")
    return scenario


def _check_dimensions(scenario: Scenario) -> None:
    """Every per-state, per-input and per-axis list sized for the vehicle's layout, and what
    does not fly in its dimension yet refused by name."""
    layout = scenario.layout
    sizes = {f"cost.{k}": n for k, n in scenario.cost.sizes(layout).items()}
    sizes |= {"noise.process_gain_diag": layout.nx, "noise.localisation_gain_diag": layout.nx}
    sizes["sensors.imu_sigma"] = len(layout.imu)
    sizes["sensors.relative_sigma"] = layout.dim  # the range, then one angle in the plane, two in space
    for dotted, n in sizes.items():
        section, name = dotted.split(".")
        values = getattr(getattr(scenario, section), name)
        if len(values) != n:
            raise ScenarioError(
                dotted,
                f"needs {n} entries for a {layout.kind} vehicle ({layout.nx} states), got {len(values)}",
            )
    for i, device in enumerate(scenario.sensors.devices):
        for j, name in enumerate(device.states):
            if name not in layout.state_names:
                raise ScenarioError(
                    f"sensors.devices[{i}].states[{j}]",
                    f"{name!r} is not a {layout.kind} state ({', '.join(layout.state_names)})",
                )
    drawn_for = REFERENCE_KINDS[scenario.reference.kind]
    if drawn_for != layout.kind:
        raise ScenarioError(
            "reference.kind",
            f"{scenario.reference.kind!r} is drawn for a {drawn_for} vehicle, not a {layout.kind} one",
        )
    geometry = scenario.formation_geometry()  # raises if the agents do not fit it
    dims = {len(geometry.offset(a)) for a in scenario.agents.ids}
    if dims != {layout.dim}:
        raise ScenarioError(
            "formation.kind",
            f"{scenario.formation.kind!r} places slots in {sorted(dims)} dimensions; "
            f"a {layout.kind} vehicle flies in {layout.dim}",
        )
    for i, obstacle in enumerate(scenario.safety.obstacles):
        if obstacle.kind not in OBSTACLES_IN[layout.kind]:
            raise ScenarioError(
                f"safety.obstacles[{i}].kind",
                f"a {layout.kind} vehicle flies among {' or '.join(OBSTACLES_IN[layout.kind])} obstacles, "
                f"not {obstacle.kind!r}",
            )
    if layout.kind == "spatial" and scenario.safety.rotation_rad != 0:
        raise ScenarioError(
            "safety.rotation_rad", "the normals are turned in the plane only: set it to 0 in space"
        )


def _check_separation_methods(scenario: Scenario) -> None:
    """CasADi's sqpmethod stalls on soft rows (the separation's: Search_Direction_Becomes_Too_Small
    on recorded problems; the stoppable terminal box's: fast failures on every problem), so
    it flies only without them."""
    if scenario.solver.follower_method != "sqp":
        return
    if scenario.safety.enabled:
        raise ScenarioError(
            "solver.follower_method",
            "'sqp' cannot keep the separation constraint (safety.separation_m = "
            f"{scenario.safety.separation_m}): use 'gn' or 'ipopt', or set safety.separation_m = 0",
        )
    if scenario.cost.terminal_set != "none":
        raise ScenarioError(
            "solver.follower_method",
            f"'sqp' cannot keep the {scenario.cost.terminal_set} terminal box (cost.terminal_set): "
            "use 'gn' or 'ipopt', or set cost.terminal_set = \"none\"",
        )


LINEAR_PLAN_METHODS = {"leader": ("piqp", "daqp"), "follower": ("sqp", "gn")}
"""The methods that take the linear planning model only: QP solvers, and the condensed
methods (their condensing is built once, on constant dynamics)."""


def _check_plan_methods(scenario: Scenario) -> None:
    """A method that cannot plan on the nonlinear model says so at the start."""
    if scenario.solver.plan_model == "linear":
        return
    for role, methods in LINEAR_PLAN_METHODS.items():
        method = getattr(scenario.solver, f"{role}_method")
        if method in methods:
            raise ScenarioError(
                f"solver.{role}_method",
                f"{method!r} plans on the linear model only (solver.plan_model = "
                f"{scenario.solver.plan_model!r}): use 'rti' or 'ipopt'",
            )


def _check_condensed_methods(scenario: Scenario) -> None:
    """The condensed methods take the dynamics as their only constraints (agents/condensed.py)."""
    if scenario.cost.roll_bound_rad <= 0:
        return
    for role, method, instead in (("leader", "daqp", "piqp"), ("follower", "gn", "sqp")):
        if getattr(scenario.solver, f"{role}_method") == method:
            raise ScenarioError(
                f"solver.{role}_method",
                f"{method!r} condenses the OCP to its inputs and cannot keep the soft roll bound "
                f"(cost.roll_bound_rad = {scenario.cost.roll_bound_rad}): use {instead!r} or 'ipopt'",
            )


def _check_estimator(scenario: Scenario) -> None:
    try:
        sensors = scenario.sensor_model()
    except ValueError as exc:
        raise ScenarioError("sensors", str(exc).removeprefix("sensors: ")) from None
    if scenario.estimator.kind == "none" and sensors.unobserved:
        raise ScenarioError(
            "estimator.kind",
            f"'none' flies on the raw measurement, but sensors.set = {scenario.sensors.set!r} does not "
            f"measure {', '.join(sensors.unobserved)}: use 'kalman' or sensors.set = 'full_state'",
        )


def to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a TOML-shaped dict (tuples as lists); ``from_dict`` inverts it."""

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        return value

    return plain(dataclasses.asdict(scenario))


def load(path: str | Path = DEFAULT_SCENARIO, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read a TOML scenario, apply ``overrides`` (dotted keys, e.g. ``{"noise.kind": "none"}``)."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(str(p), "no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(p), f"not valid TOML: {exc}") from None
    return from_dict(apply_overrides(raw, overrides or {}))


def apply_overrides(raw: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``raw`` with dotted-key overrides applied (``None`` values are skipped)."""
    out = _deep_copy(raw)
    for dotted, value in overrides.items():
        if value is None:
            continue
        *parents, leaf = dotted.split(".")
        table = out
        for part in parents:
            table = table.setdefault(part, {})
        table[leaf] = value
    return out


def _deep_copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _deep_copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_deep_copy(v) for v in value]
    return value
