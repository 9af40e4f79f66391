"""A batch of episodes of one task on the compiled engine, advanced one control period per call with the
commands from outside as the loop's input (sim.start's Stepper: `advance(1, commands)`).

Each run is its own episode: its own plant, noise streams, rig memory and start, so the vector
environment restarts runs one at a time (Stepper.restart: the run's impulses, noise and first
instant counted from its own start). The batch keeps one clock, whose runs never reach the
Stepper's duration: the env truncates. The observation at each instant is what a full-state law
would see there (Stepper.observe, with the noise the kernel is then handed), computed before the
command is known: that is what the policy sees.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from spatialpend_cli import sim
from spatialpend_cli.control import ZeroInput
from spatialpend_cli.model import dynamics

from .task import Episode, RigTask

RUNNING = sim.RUNNING
ENDING_STATUSES = sim.ENDING_STATUSES
_ENDLESS_STEPS = 1 << 60           # the engine's duration: the env, not the engine, ends an episode in time


class EpisodeBatch:
    """n runs of `task`; `start` begins episodes, `advance` steps the running ones one control period."""

    def __init__(self, task: RigTask, n: int):
        self.task, self.n = task, n
        self.settings = task.settings
        dist = sim.disturbances_from_configs([task.config] * n, np.asarray(task.config.equilibrium_q()))
        self.plants = [task.plant({})] * n
        endless = dataclasses.replace(self.settings, n_steps=_ENDLESS_STEPS)
        self._stepper = sim.start(sim.Plan.single(ZeroInput(), self.plants[0], endless, dist), record=False)
        self.observation = np.zeros((n, dynamics.N_X))
        self.k = np.zeros(n, dtype=int)

    @property
    def x(self) -> np.ndarray:
        return self._stepper.x

    @property
    def code(self) -> np.ndarray:
        return self._stepper.codes

    @property
    def time_left(self) -> np.ndarray:
        """(n,) s of each run's episode after its last step."""
        return np.maximum(self.settings.n_steps - self.k, 0) * self.settings.dt

    def start(self, rows: Sequence[int], episodes: Sequence[Episode]) -> None:
        """Begin a new episode in each of `rows` and sense its first instant (self.observation)."""
        rows = np.asarray(rows, dtype=int)
        plants = [self.task.plant(episode.plant_factors) for episode in episodes]
        for row, plant in zip(rows, plants):
            self.plants[row] = plant
        self._stepper.restart(rows, x0=np.array([e.x0 for e in episodes], dtype=float),
                              seeds=[e.noise_seed for e in episodes], plant=plants)
        self._observe()

    def _observe(self) -> None:
        self.observation = self._stepper.observe()
        self.k = self._stepper.steps()

    def advance(self, rows: Sequence[int], commands: np.ndarray) -> np.ndarray:
        """One control period of the running runs `rows` under `commands` (len(rows), 2) (the other runs
        must have ended); returns the commands applied over it (after delay, slew limit and saturation)."""
        rows = np.asarray(rows, dtype=int)
        given = np.zeros((self.n, 1, dynamics.N_U))
        given[rows, 0] = commands
        self._stepper.advance(1, given)
        self._observe()
        return self._stepper.applied()[rows]
