"""The protocol every controller follows, and the pieces they share.

A controller maps what it sees to the actuator command u = [tau2, f5] (dynamics.INPUT_NAMES).
It may carry an internal state (the Kalman filter's estimate, eqs 22-24); the simulator
integrates that state inside the same RK4 step as the plant (eqs 28-30), so a controller is a
pair of pure array functions:

    u    = output(t, y, x, internal)               # (n, 2); NaN rows where the law is undefined
    dz/dt = internal_derivative(y, u, internal)    # (n, n_internal)

y (n, 4) is the measured output [theta2, s5, alpha, beta] (dynamics.OUTPUT_NAMES) and x (n, 8) the
full state as a full-state controller sees it (the true state with the measurement noise on its
position part). Output-feedback controllers read only y. A NaN row of u means the law cannot be
evaluated there (a near-singular M_pa or M_pp); the simulator ends that run as
``left_workspace``.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np


class Controller(Protocol):
    """What the simulator needs from a controller (see the module docstring)."""

    name: str
    n_internal: int

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        """Internal state at t = 0, shape (n, n_internal), from the first measurement y0."""

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        """Actuator command u (n, 2)."""

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        """Time derivative of the internal state (n, n_internal)."""

    def state_estimate(self, internal: np.ndarray) -> np.ndarray | None:
        """The controller's estimate of the full state (n, 8), or None if it keeps none."""

    def design(self) -> dict:
        """The designed quantities (gains, closed-loop eigenvalues) as plain lists and floats."""




class StatelessController:
    """Mixin for controllers without internal state."""

    n_internal = 0

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        return np.zeros((y0.shape[0], 0))

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return np.zeros((y.shape[0], 0))

    def state_estimate(self, internal: np.ndarray) -> None:
        return None
