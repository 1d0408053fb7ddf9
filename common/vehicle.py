"""What the OCP, the plant and the estimators ask of a vehicle, whatever its dimension.

The planar quadrotor's parameters (common/model.py ``QuadrotorParams``) and the quadrotor
in space's (common/spatial_model.py ``SpatialParams``) both give it; a scenario's
``vehicle.kind`` picks one (common/scenario.py ``VehicleSpec.params``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from common.layout import Layout

if TYPE_CHECKING:
    from common.model import ContinuousModel


class Vehicle(Protocol):
    """One vehicle's physics and limits, SI units."""

    mass_kg: float
    gravity_m_s2: float

    @property
    def layout(self) -> Layout:
        """Its state and input (common/layout.py)."""
        ...

    @property
    def hover_thrust_n(self) -> float: ...

    @property
    def hover_input(self) -> np.ndarray:
        """The input (nu,) that holds it level at rest (N, N m)."""
        ...

    @property
    def input_map(self) -> np.ndarray:
        """G (nu, nu), ``u = G v``: the solver's O(1) inputs ``v`` to ``u`` (N, N m)."""
        ...

    @property
    def scaled_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of ``v``, a box."""
        ...

    def input_margins(self) -> np.ndarray:
        """How far each input may move from hover on its own (nu,) (N, N m)."""
        ...

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """``u`` within what the vehicle can give (N, N m)."""
        ...

    def hover_model(self, noise_gain: np.ndarray | None = None) -> ContinuousModel:
        """The hover linearisation ``x' = A x + B u + c + K w``."""
        ...

    def rates(self, x, u, sin=np.sin, cos=np.cos, tan=np.tan) -> list:
        """xdot of the nonlinear vehicle, for numpy or CasADi arithmetic."""
        ...

    def jacobian(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """d(xdot)/dx (nx, nx) at ``x`` under ``u``."""
        ...


@dataclass(frozen=True)
class InputMap:
    """``u = G v``: a vehicle's inputs (N, N m) from the solver's O(1) ones, both ways.
    Build it with :meth:`of`; in the plane G is the bounds' diagonal and each input is
    scaled on its own, to the bit as a product and a quotient."""

    matrix: np.ndarray
    """G (nu, nu)."""
    scale: np.ndarray | None
    """G's diagonal when G is diagonal (each input its own scale), else None."""

    @staticmethod
    def of(matrix: np.ndarray) -> InputMap:
        """The map of ``matrix`` (a vehicle's ``input_map``)."""
        g = np.asarray(matrix, dtype=float)
        diagonal = np.diag(g)
        return InputMap(g, diagonal if np.array_equal(np.diag(diagonal), g) else None)

    def inputs(self, scaled: np.ndarray) -> np.ndarray:
        """Inputs (..., nu) (N, N m) of the scaled ones ``v``: ``G v``."""
        return scaled * self.scale if self.scale is not None else scaled @ self.matrix.T

    def scaled(self, inputs: np.ndarray) -> np.ndarray:
        """The scaled inputs (..., nu) of ``inputs``: ``G^-1 u``."""
        if self.scale is not None:
            return inputs / self.scale
        return np.linalg.solve(self.matrix, np.asarray(inputs, dtype=float).T).T
