"""The open-loop controllers: `none` (zero actuator command, so the open-loop plant can be checked) and
ExternalCommand (the command a caller sets between segments of a run: a Gymnasium env's action)."""
from __future__ import annotations

import numpy as np

from spatialpend_cli.control.base import StatelessController
from spatialpend_cli.model import dynamics


class ZeroInput(StatelessController):
    """u = 0 for every run."""

    name = "none"
    compiled_law = "spatialpend_cli.control.open_loop_compiled:ZERO_LAW"   # control/base.py

    @classmethod
    def from_config(cls, cfg) -> "ZeroInput":
        return cls()

    def design(self) -> dict:
        return {}

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return np.zeros((y.shape[0], dynamics.N_U))


class ExternalCommand:
    """c_k = z[:2]: the command held in the internal state, which only the caller changes.

    Its internal state is the command [tau2, f5] (N m, N), zero unless the simulation is started with
    ``initial_internal`` or the caller writes it between segments (engine.Stepper: ``stepper.state.z``);
    the law, the rig (delay, rate limit, saturation) and the statuses apply to it as to any command.
    """

    name = "external"
    n_internal = dynamics.N_U
    integrates_internal = False
    compiled_law = "spatialpend_cli.control.open_loop_compiled:HELD_LAW"

    @classmethod
    def from_config(cls, cfg) -> "ExternalCommand":
        return cls()

    def design(self) -> dict:
        return {}

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        return np.zeros((y0.shape[0], dynamics.N_U))

    def internal_update(self, y, command, applied, internal: np.ndarray) -> np.ndarray:
        return internal

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return np.zeros_like(internal)

    def state_estimate(self, internal: np.ndarray) -> None:
        return None

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return internal[:, : dynamics.N_U].copy()
