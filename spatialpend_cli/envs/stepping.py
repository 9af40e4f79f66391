"""A batch of episodes of one task on the compiled engine, advanced one control period per call with the
commands from outside as the loop's input (sim.start's Stepper: `advance(1, commands)`).

Each run is its own episode: its own plant, noise streams, rig memory and start, so the vector
environment restarts runs one at a time (Stepper.restart: the run's impulses, noise and first
instant counted from its own start). The batch keeps one clock, whose runs never reach the
Stepper's duration: the env truncates. The observation at each instant is what a full-state law
would see there (Stepper.seen, with the noise the kernel is then handed), computed before the
command is known: that is what the policy sees.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from spatialpend_cli import sim
from spatialpend_cli.control import ZeroInput
from spatialpend_cli.model import dynamics

from spatialpend_cli.sim.compiled_engine import FastCall

from .task import Episode, RigTask, compiled_step_outcomes

RUNNING = sim.RUNNING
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
        self.observation = self._stepper.seen          # both written in place by the Stepper
        self.k = self._stepper.steps_since_start
        # after each step (advance): the command applied over it, its end and its reward per run
        self.outcome = (np.zeros((n, dynamics.N_U)), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), np.zeros(n))
        self._commands = np.zeros((n, 1, dynamics.N_U))      # the rows of runs not stepped are not read
        self._outcomes = FastCall(compiled_step_outcomes())   # task.outcomes on this batch's arrays
        self._outcome_arguments = (*task.outcome_constants, *self.outcome)
        # the Stepper's arrays the outcomes read (written in place): codes, steps, states, applied commands
        self._step_arrays = (self._stepper.codes, self.k, self._stepper.x, self._stepper.applied())

    @property
    def x(self) -> np.ndarray:
        return self._stepper.x

    @property
    def code(self) -> np.ndarray:
        return self._stepper.codes

    def start(self, rows: Sequence[int], episodes: Sequence[Episode]) -> None:
        """Begin a new episode in each of `rows` and sense its first instant (self.observation)."""
        rows = np.asarray(rows, dtype=int)
        plants = [self.task.plant(episode.plant_factors) for episode in episodes]
        for row, plant in zip(rows, plants):
            self.plants[row] = plant
        self._stepper.restart(rows, x0=np.array([e.x0 for e in episodes], dtype=float),
                              seeds=[e.noise_seed for e in episodes], plant=plants)

    def advance(self, stepped: np.ndarray, commands: np.ndarray) -> None:
        """One control period of the runs marked in `stepped` (n,) bool under `commands` (n, 2) (the other runs
        must have ended; their rows are not read), then their observation and steps, and `outcome`
        (RigTask.outcomes: the commands applied over the step, after delay, slew limit and saturation,
        terminated, truncated, rewards; zeros in the rows not stepped)."""
        self._commands[:, 0] = commands
        self._stepper.advance(1, self._commands)
        self._outcomes.call(*self._step_arrays, stepped, *self._outcome_arguments)
