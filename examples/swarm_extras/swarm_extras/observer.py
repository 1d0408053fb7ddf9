"""An estimator plug-in: a fixed-gain (Luenberger) observer.

The gain is the Kalman filter's steady-state gain, computed once; each step is then one
prediction and one correction with that gain, no covariance recursion.  The covariance it
reports is the steady state's (the filter's, once converged).
"""

from __future__ import annotations

import numpy as np

from quad_formation import NX, Estimate, Hold, Scenario, input_over, kalman_filter


class FixedGainObserver:
    """``x+ = A x + B u + c``, corrected by ``L (y - C x+)``; L from the filter's Riccati solution."""

    def __init__(self, scenario: Scenario, x0: np.ndarray) -> None:
        kf = kalman_filter(scenario, x0)
        if kf.estimates_disturbance:  # the bias rows would need a gain of their own
            raise ValueError(
                "estimator fixed_gain: no disturbance estimate (estimator.disturbance_sigma = 0)"
            )
        self.A, self.B, self.c, self.C = kf.A, kf.B, kf.c, kf.C
        p = kf.steady_state_prediction()
        self.L = kf.gain(p)
        ikc = np.eye(NX) - self.L @ self.C
        self._var = np.diag(ikc @ p @ ikc.T + self.L @ kf.R @ self.L.T).copy()
        self._x0 = np.asarray(x0, dtype=float)
        self.x: np.ndarray | None = None

    def restart(self, y: np.ndarray) -> None:
        """Joining in flight: the measured states from the reading (least squares), the rest 0."""
        self._x0 = np.linalg.lstsq(self.C, np.asarray(y, dtype=float), rcond=None)[0]
        self.x = None

    def step(
        self,
        y: np.ndarray,
        applied: np.ndarray | None,
        intervals: int = 1,
        hold: Hold | None = None,
        later: np.ndarray | None = None,
        flown: bool = True,
    ) -> Estimate:
        """Predict over ``intervals`` (applied, then the plan's later rows, then the hold), then
        correct with reading ``y`` (m,); a fixed gain, so ``flown`` changes nothing."""
        if self.x is None:
            x = self._x0
        else:
            x = self.x
            rows = np.zeros((0, 2)) if later is None else later
            for i in range(intervals):
                x = self.A @ x + self.B @ input_over(i, applied, rows, hold, x) + self.c
        innovation = np.asarray(y, dtype=float) - self.C @ x
        self.x = x + self.L @ innovation
        return Estimate(self.x.copy(), self._var.copy(), innovation)


def fixed_gain(scenario: Scenario, x0: np.ndarray) -> FixedGainObserver:
    """The entry point: ``estimator.kind = "fixed_gain"``."""
    return FixedGainObserver(scenario, x0)
