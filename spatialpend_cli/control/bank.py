"""Several controllers in one batch: each run belongs to one group, and every call of the contract
(control.base) goes to each group's controller with that group's rows.

This lets one batched simulation compare designs or control periods (the rig sweeps evaluate all
candidates of a bisection round in one call). The internal states of the groups are stored side
by side in one (n, max n_internal) array, each group using its leading columns. With a single
controller every call passes straight through, so a one-group batch is the plain controller.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from spatialpend_cli.control.base import Controller
from spatialpend_cli.model import dynamics


class ControllerBank:
    """The controllers of a batch; `group` (n,) arguments say which one each row belongs to."""

    def __init__(self, controllers: Sequence[Controller]):
        if not controllers:
            raise ValueError("a ControllerBank needs at least one controller")
        self.controllers = list(controllers)
        self.n_internal = max(c.n_internal for c in self.controllers)
        self._groups_key, self._groups_split = None, []

    def _groups(self, group: np.ndarray) -> list[tuple[np.ndarray, Controller]]:
        """(rows, controller) of each group present (runs end, instants differ); kept while `group` is
        unchanged, since the engine calls the bank a dozen times a step with the same groups."""
        key = group.tobytes()
        if key != self._groups_key:
            self._groups_key = key
            self._groups_split = [(np.flatnonzero(group == g), self.controllers[g]) for g in np.unique(group)]
        return self._groups_split

    def _padded(self, group: np.ndarray, width: int, call) -> np.ndarray:
        """Rows of call(rows, controller) for each group, written into an (n, width) array."""
        out = np.zeros((group.shape[0], width))
        for rows, controller in self._groups(group):
            if width == self.n_internal and controller.n_internal == 0:
                continue                     # no internal state: nothing to update or integrate
            value = call(rows, controller)
            out[rows, : value.shape[1]] = value
        return out

    def _own(self, z: np.ndarray, rows: np.ndarray, controller: Controller) -> np.ndarray:
        return z[rows, : controller.n_internal]

    def initial_internal(self, group: np.ndarray, y0: np.ndarray) -> np.ndarray:
        if len(self.controllers) == 1:
            return self.controllers[0].initial_internal(y0)
        return self._padded(group, self.n_internal, lambda rows, c: c.initial_internal(y0[rows]))

    def internal_update(self, group, y, command, applied, z) -> np.ndarray:
        if len(self.controllers) == 1:
            return self.controllers[0].internal_update(y, command, applied, z)
        return self._padded(group, self.n_internal, lambda rows, c: c.internal_update(
            y[rows], command[rows], applied[rows], self._own(z, rows, c)))

    def output(self, group, t: float, y, x, z) -> np.ndarray:
        if len(self.controllers) == 1:
            return self.controllers[0].output(t, y, x, z)
        return self._padded(group, dynamics.N_U, lambda rows, c: c.output(t, y[rows], x[rows], self._own(z, rows, c)))

    def internal_derivative(self, group, y, u, z) -> np.ndarray:
        if len(self.controllers) == 1:
            return self.controllers[0].internal_derivative(y, u, z)
        out = np.zeros((group.shape[0], self.n_internal))
        for rows, c in self._groups(group):   # a state that only jumps (integrates_internal False) has zero derivative
            if c.n_internal and getattr(c, "integrates_internal", True):
                out[rows, : c.n_internal] = c.internal_derivative(y[rows], u[rows], self._own(z, rows, c))
        return out

    @property
    def estimates_state(self) -> bool:
        """True if any controller keeps a state estimate (the others' rows are then NaN)."""
        return any(c.state_estimate(np.zeros((1, c.n_internal))) is not None for c in self.controllers)

    def state_estimate(self, group, z) -> np.ndarray | None:
        if len(self.controllers) == 1:
            return self.controllers[0].state_estimate(z)
        out = np.full((group.shape[0], dynamics.N_X), np.nan)
        for rows, controller in self._groups(group):
            estimate = controller.state_estimate(self._own(z, rows, controller))
            if estimate is not None:
                out[rows] = estimate
        return out

    def designs(self) -> list[dict]:
        return [c.design() for c in self.controllers]

