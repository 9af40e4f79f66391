"""The protocol every controller follows, and the pieces they share.

A controller maps what it sees to the actuator command u = [tau2, f5] (dynamics.INPUT_NAMES).
It is evaluated at the control instants t_k = k T and its command is held until the next (the
rig in between: rig.py). It may carry an internal state z (the Kalman filter's estimate, eqs
22-24; the commands a delay-aware law still has in flight), with a continuous part the simulator
integrates inside the same RK4 step as the plant (eqs 28-30) and a discrete part that jumps at
the instants. A controller is a set of pure array functions:

    z_0   = initial_internal(y_0)                          # the internal state at t = 0
    z_k   = internal_update(y_k, c_k-1, u_k-1, z)          # at each instant t_k, k >= 1, before output
    c_k   = output(t_k, y_k, x_k, z_k)                     # (n, 2); NaN rows where the law is undefined
    dz/dt = internal_derivative(y, u, z)                   # between instants (n, n_internal)

y (n, 4) is the measured output [theta2, s5, alpha, beta] (dynamics.OUTPUT_NAMES, after encoder
quantisation) and x (n, 8) the full state as a full-state controller sees it (the measured
positions and the rates of sensors.velocity_source). Output-feedback controllers read only y.
In internal_update, c_k-1 is the command the law computed at the previous instant and u_k-1 the
command applied to the plant over [t_k-1, t_k) (after delay, rate limit and saturation); in
internal_derivative, y is the measurement at the stage's state (with the held noise, quantised)
and u the applied command. A continuous design leaves internal_update the identity, a discrete
one leaves internal_derivative zero. A NaN row of u means the law cannot be evaluated there (a
near-singular M_pa or M_pp); the simulator ends that run as ``left_workspace``.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np


class Controller(Protocol):
    """What the simulator needs from a controller (see the module docstring)."""

    name: str
    n_internal: int
    # optional: integrates_internal = False says internal_derivative is zero (a discrete design), so a
    # batch of several controllers need not call it

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        """Internal state at t = 0, shape (n, n_internal), from the first measurement y0."""

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        """Actuator command u (n, 2)."""

    def internal_update(self, y: np.ndarray, command: np.ndarray, applied: np.ndarray,
                        internal: np.ndarray) -> np.ndarray:
        """The internal state after the jump at a control instant t_k, k >= 1 (identity if none)."""

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        """Time derivative of the internal state (n, n_internal) between control instants."""

    def state_estimate(self, internal: np.ndarray) -> np.ndarray | None:
        """The controller's estimate of the full state (n, 8), or None if it keeps none."""

    def design(self) -> dict:
        """The designed quantities (gains, closed-loop eigenvalues) as plain lists and floats."""




class StatelessController:
    """Mixin for controllers without internal state."""

    n_internal = 0

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        return np.zeros((y0.shape[0], 0))

    def internal_update(self, y: np.ndarray, command: np.ndarray, applied: np.ndarray,
                        internal: np.ndarray) -> np.ndarray:
        return internal

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return np.zeros((y.shape[0], 0))

    def state_estimate(self, internal: np.ndarray) -> None:
        return None
