"""The open-loop controller `none`: zero actuator command, so the open-loop plant can be checked (and the law
under the loop's input commands, sim.Stepper.advance(periods, commands): a Gymnasium env's actions)."""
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
