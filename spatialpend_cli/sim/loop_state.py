"""The loop's state at a control instant t_k, one packed row per run: what a run is, whole, between periods.

    s_k = [x_k, z_k, m_k]

    x_k   (8)             the plant's state at t_k (dynamics.STATE_NAMES)
    z_k   (n_internal)    the controller's internal state after its jump at t_k: what its law uses at t_k
                          (the LQG's estimate x_hat - x_e, the commands a delay-aware law keeps in flight)
    m_k   (rig.memory_size(D))  the rig's memory before it senses at t_k (rig.py: the last measurement
                          and filtered rate, the commands in flight, the last applied command, the lag's
                          output), D commands in flight

A run started from s_k at its first instant senses, computes c_k = output(t_k, ...) from z_k (no jump
there), actuates and integrates the period, exactly as the run that reached s_k goes on; a fresh run
starts from `LoopLayout.start` (z_0 = initial_internal(y_0), m = rig.initial_memory(y_0)). Both engines
start from this layout and give it back between periods (their Stepper's loop_state); the region of
attraction's xi is its deviation from the equilibrium's, in the parts that reach the future
(`LoopLayout.deviation`). Nothing else packs or unpacks it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spatialpend_cli.model import dynamics
import spatialpend_cli.sim.rig as rig_model


@dataclass(frozen=True)
class LoopLayout:
    """Where x, z and the rig's memory sit in a packed loop state (module docstring)."""

    n_internal: int
    delay: int                       # D, the commands in flight the memory holds

    @property
    def size(self) -> int:
        return dynamics.N_X + self.n_internal + rig_model.memory_size(self.delay)

    @property
    def internal(self) -> slice:
        return slice(dynamics.N_X, dynamics.N_X + self.n_internal)

    @property
    def memory(self) -> slice:
        return slice(dynamics.N_X + self.n_internal, self.size)

    def pack(self, x: np.ndarray, z: np.ndarray, memory: np.ndarray) -> np.ndarray:
        """(n, size) of plant states x (n, 8), internal states z and the rig's memories."""
        state = np.hstack([x, z, memory]).astype(float)
        if state.shape[1] != self.size:
            raise ValueError(f"a loop state of {state.shape[1]} entries for a layout of {self.size} "
                             f"(8 + {self.n_internal} internal + {rig_model.memory_size(self.delay)} memory)")
        return state

    def split(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, z, memory) of loop states (n, size), as copies."""
        state = np.asarray(state, dtype=float)
        if state.ndim != 2 or state.shape[1] != self.size:
            raise ValueError(f"loop states of shape {state.shape}: the loop's state is (n, {self.size}) "
                             f"(8 + {self.n_internal} internal + {rig_model.memory_size(self.delay)} memory)")
        return (state[:, : dynamics.N_X].copy(), state[:, self.internal].copy(), state[:, self.memory].copy())

    def start(self, x0: np.ndarray, z0: np.ndarray, y0: np.ndarray) -> np.ndarray:
        """The state of fresh runs at t = 0: x0, the controller's z0, and the rig's memory before the first
        instant (y_-1 = y_0, everything else zero)."""
        return self.pack(x0, z0, rig_model.initial_memory(y0, self.delay))

    def names(self, internal: list[str]) -> list[str]:
        """The names of the entries: the plant's, the internal state's (`internal`), the rig memory's."""
        return [*dynamics.STATE_NAMES, *internal, *rig_model.memory_names(self.delay)]

    def equilibrium(self, x_e: np.ndarray) -> np.ndarray:
        """(size,) the loop at rest at x_e: z = 0 (the estimate's deviation, no command in flight), the last
        measurement q_e and no command."""
        memory = rig_model.initial_memory(x_e[None, : dynamics.N_Q], self.delay)
        return self.pack(x_e[None], np.zeros((1, self.n_internal)), memory)[0]

    def in_use(self, rig: rig_model.RigSettings) -> np.ndarray:
        """The entries that reach the loop's future on `rig`: x, z and the memory parts in use
        (RigSettings.parts_in_use); the others are overwritten or unread before they act."""
        columns = rig_model.memory_columns(self.delay)
        start = self.memory.start
        memory = [np.arange(start + columns[p].start, start + columns[p].stop) for p in rig.parts_in_use()]
        return np.concatenate([np.arange(self.memory.start), *memory]).astype(int)

    def deviation(self, state: np.ndarray, x_e: np.ndarray, rig: rig_model.RigSettings) -> np.ndarray:
        """xi: loop states (n, size) as their deviation from the equilibrium's, in the entries in use on `rig`."""
        return (state - self.equilibrium(x_e))[:, self.in_use(rig)]

    def from_deviation(self, xi: np.ndarray, x_e: np.ndarray, rig: rig_model.RigSettings) -> np.ndarray:
        """deviation's inverse: the loop states of deviations xi, the entries not in use at the equilibrium's."""
        state = np.tile(self.equilibrium(x_e), (xi.shape[0], 1))
        state[:, self.in_use(rig)] += xi
        return state
