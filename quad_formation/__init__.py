"""quad-formation's public surface for extensions: what an estimator, formation, cost
term or solve method plug-in needs, in one import (docs/extending.md)::

    import quad_formation as qf

    def diamond(leader, followers, *, spacing_m, **_) -> qf.Formation:
        return qf.from_offsets(leader, followers, [...])

Everything here keeps its name and meaning across releases; the modules it comes from
are the implementation and may move.  Units are SI throughout: states
``[y, vy, z, vz, phi, dphi]`` (m, m/s, m, m/s, rad, rad/s), inputs ``[u1, u2]`` (N, N m).
"""

import common  # noqa: F401  one BLAS thread per process (common/__init__.py)
from agents.estimator import Estimate, Estimator, KalmanFilter, input_over, kalman_filter
from agents.methods import Solve, SolveMethod
from agents.problem import CostTerm, CostTermFactory, TermValue, Trajectory
from common.formation import Formation, FormationFactory, from_offsets
from common.hold import Hold
from common.model import (
    ATTITUDE,
    DPHI,
    INPUT_NAMES,
    INPUT_UNITS,
    NU,
    NX,
    PHI,
    POSITION,
    STATE_NAMES,
    STATE_UNITS,
    VY,
    VZ,
    DiscreteModel,
    QuadrotorParams,
    Y,
    Z,
    continuous_model,
    discretise,
    nonlinear_step,
)
from common.scenario import CostTermSpec, Scenario, ScenarioError

__all__ = [
    "ATTITUDE",
    "DPHI",
    "INPUT_NAMES",
    "INPUT_UNITS",
    "NU",
    "NX",
    "PHI",
    "POSITION",
    "STATE_NAMES",
    "STATE_UNITS",
    "VY",
    "VZ",
    "CostTerm",
    "CostTermFactory",
    "CostTermSpec",
    "DiscreteModel",
    "Estimate",
    "Estimator",
    "Formation",
    "FormationFactory",
    "Hold",
    "KalmanFilter",
    "QuadrotorParams",
    "Scenario",
    "ScenarioError",
    "Solve",
    "SolveMethod",
    "TermValue",
    "Trajectory",
    "Y",
    "Z",
    "continuous_model",
    "discretise",
    "from_offsets",
    "input_over",
    "kalman_filter",
    "nonlinear_step",
]
