"""Where each quantity sits in a vehicle's state and input: the one place the dimension of
the flight is read from.

A vehicle (common/model.py's planar quadrotor, common/spatial_model.py's quadrotor in
space) names its :class:`Layout`; the OCP, the estimators, the sensors, the plant and the
metrics take their sizes and their rows from it instead of from a module's constants, so
one code path flies the YZ-plane (the paper: 6 states, 2 inputs, positions in 2D) and
space (12 states, 4 inputs, positions in 3D).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Layout:
    """The state's and the input's layout of one kind of vehicle (indices into them)."""

    kind: str
    """``"planar"`` or ``"spatial"`` (``vehicle.kind`` of a scenario)."""
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    position: tuple[int, ...]
    """Gamma: the position's states (m), in the order of a formation's offsets."""
    velocity: tuple[int, ...]
    """Their rates (m/s), in the same order."""
    attitude: tuple[int, ...]
    """The attitude's angles and body rates (rad, rad/s) that ``cost.attitude_diag`` weighs."""
    tilt: tuple[int, ...]
    """The angles that tilt the thrust (rad): what a roll bound and the hold level out."""
    stop: tuple[int, ...]
    """What the stoppable terminal box bounds (agents/terminal.py): speeds, tilt and rates."""
    process_noise: tuple[int, ...]
    """The rate rows where process noise w enters (m/s^2, rad/s^2)."""
    imu: tuple[int, ...]
    """What an IMU reads: the attitude and the body rates (rad, rad/s)."""
    reach: tuple[tuple[int, int], ...]
    """(input, position state) pairs: the input that moves the vehicle along that axis at
    hover (thrust along z; in the plane the torque along y, in space tau_x along y and
    tau_y along x), what agents/terminal.py's reach design raises each input's weight by."""

    @property
    def nx(self) -> int:
        """States."""
        return len(self.state_names)

    @property
    def nu(self) -> int:
        """Inputs."""
        return len(self.input_names)

    @property
    def dim(self) -> int:
        """The position's dimension: 2 in the plane, 3 in space."""
        return len(self.position)

    def index(self, name: str) -> int:
        """The index of state ``name`` (ValueError naming the known ones otherwise)."""
        try:
            return self.state_names.index(name)
        except ValueError:
            raise ValueError(
                f"unknown state {name!r}: the {self.kind} states are {self.state_names}"
            ) from None


PLANAR = Layout(
    kind="planar",
    state_names=("y", "vy", "z", "vz", "phi", "dphi"),
    state_units=("m", "m/s", "m", "m/s", "rad", "rad/s"),
    input_names=("u1", "u2"),
    input_units=("N", "N m"),
    position=(0, 2),
    velocity=(1, 3),
    attitude=(4, 5),
    tilt=(4,),
    stop=(1, 3, 4, 5),
    process_noise=(1, 3, 5),
    imu=(4, 5),
    reach=((0, 2), (1, 0)),
)
"""The paper's planar quadrotor (common/model.py): ``[y, y', z, z', phi, phi']``, ``[u1, u2]``."""

SPATIAL = Layout(
    kind="spatial",
    state_names=("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r"),
    state_units=("m",) * 3 + ("m/s",) * 3 + ("rad",) * 3 + ("rad/s",) * 3,
    input_names=("T", "tau_x", "tau_y", "tau_z"),
    input_units=("N", "N m", "N m", "N m"),
    position=(0, 1, 2),
    velocity=(3, 4, 5),
    attitude=(6, 7, 8, 9, 10, 11),
    tilt=(6, 7),
    stop=(3, 4, 5, 6, 7, 8, 9, 10, 11),
    process_noise=(3, 4, 5, 9, 10, 11),
    imu=(6, 7, 8, 9, 10, 11),
    reach=((0, 2), (1, 1), (2, 0)),
)
"""The quadrotor in space (common/spatial_model.py): position, velocity, Z-Y-X Euler
angles, body rates; collective thrust and three body torques."""

LAYOUTS = {layout.kind: layout for layout in (PLANAR, SPATIAL)}
"""By ``vehicle.kind``."""


def of_states(nx: int) -> Layout:
    """The layout whose state has ``nx`` entries (6: the plane, 12: space): how a state
    vector or a plan that carries no vehicle tells its own layout."""
    for layout in LAYOUTS.values():
        if layout.nx == nx:
            return layout
    raise ValueError(f"no vehicle has {nx} states (known: {sorted(v.nx for v in LAYOUTS.values())})")
