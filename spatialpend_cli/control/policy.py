"""Any batched callable obs -> action as a stateless controller: a numpy function, a trained network's
predict, scored on the same sweeps and scorecard as the designed controllers.

A policy sees, at each control instant, what a full-state law sees (``observe="state"``: the
measured positions and the rates of sensors.velocity_source, x (n, 8) in dynamics.STATE_NAMES
order) or the measured output alone (``observe="output"``: y (n, 4)), and returns the command
u = [tau2, f5] (n, 2) in N m and N. It is numpy-only: an arbitrary Python callable cannot be
compiled, so a batch with a policy runs on the numpy engine (one notice). To score one by name,
subclass Policy with a ``from_config`` that builds it (for instance loading the network) and a
``name``, and pass ``package.module:Class`` or ``path/to/file.py:Class`` as the controller.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from spatialpend_cli.control.base import StatelessController
from spatialpend_cli.model import dynamics

OBSERVATIONS = ("state", "output")


class Policy(StatelessController):
    """u = policy(obs) for a batched callable `policy` (module docstring)."""

    name = "policy"

    def __init__(self, policy: Callable[[np.ndarray], np.ndarray], observe: str = "state", name: str | None = None):
        if observe not in OBSERVATIONS:
            raise ValueError(f"unknown observation {observe!r} ({' | '.join(OBSERVATIONS)})")
        self.policy, self.observe = policy, observe
        if name is not None:
            self.name = name

    def design(self) -> dict:
        return {"policy": getattr(self.policy, "__qualname__", type(self.policy).__name__), "observe": self.observe}

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        action = np.asarray(self.policy(x if self.observe == "state" else y), dtype=float)
        if action.shape != (y.shape[0], dynamics.N_U):
            raise ValueError(f"policy {self.name!r} returned an action of shape {action.shape} for {y.shape[0]} "
                             f"observations (expected ({y.shape[0]}, {dynamics.N_U}))")
        return action
