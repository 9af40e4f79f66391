"""The `none` controller: zero actuator command, so the open-loop plant can be checked."""
from __future__ import annotations

import numpy as np

from spatialpend_cli import dynamics
from spatialpend_cli.control.base import StatelessController


class ZeroInput(StatelessController):
    """u = 0 for every run."""

    name = "none"

    @classmethod
    def from_config(cls, cfg) -> "ZeroInput":
        return cls()

    def design(self) -> dict:
        return {}

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return np.zeros((y.shape[0], dynamics.N_U))
