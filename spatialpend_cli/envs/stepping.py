"""A batch of episodes of one task on the compiled engine, advanced one control period per call with
commands from outside (control.ExternalCommand: the command held in the controller's internal state).

Each run is its own episode: its own plant row, noise streams, rig memory and start, so the vector
environment restarts runs one at a time. The batch keeps one clock (the engine's Stepper, whose
runs never reach its duration: the env truncates); a run started at period P sees its impulse
windows shifted by P periods and its noise from its own period 0, so it runs as an episode started
alone at t = 0 (the delay line and the control instants depend on the period only modulo the
delay and the control steps). The observation at each instant is what the kernel senses there
(rig.sense on the kernel's state, with the noise it is then handed), computed before the command
is known: that is what the policy sees.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from spatialpend_cli import engine, rig, simulate
from spatialpend_cli.control import ExternalCommand
from spatialpend_cli.disturbances import NoiseStreams, disturbances_from_configs
from spatialpend_cli.engine import kernel
from spatialpend_cli.model import dynamics, dynamics_compiled as engine_plant

from .task import Episode, RigTask

RUNNING = simulate.RUNNING_CODE
ENDING_STATUSES = (simulate.FELL, simulate.LEFT_WORKSPACE, simulate.DIVERGED)
_ENDLESS_STEPS = 1 << 60           # the engine's duration: the env, not the engine, ends an episode in time


class _PeriodNoise:
    """The noise of the coming control period, per run, as the engine's Stepper reads noise streams
    (one period per draw): each run's own, at its own period, set by the batch before each advance."""

    def __init__(self, n: int, noise: NoiseStreams):
        self.actuator_on, self.measurement_on = noise.actuator_on, noise.measurement_on
        self.actuator = np.zeros((n, 1, dynamics.N_U))
        self.measurement = np.zeros((n, 1, dynamics.N_Q))

    def period(self, p: int) -> tuple[np.ndarray, np.ndarray]:
        return self.actuator[:, 0], self.measurement[:, 0]


class EpisodeBatch:
    """n runs of `task`; `start` begins episodes, `advance` steps the running ones one control period."""

    def __init__(self, task: RigTask, n: int):
        self.task, self.n = task, n
        self.settings = task.settings
        self.rig = self.settings.rig.take(np.zeros(n, dtype=int))
        self.dist = disturbances_from_configs([task.config] * n, np.asarray(task.config.equilibrium_q()))
        self.noise = NoiseStreams(self.dist)
        self._period_noise = _PeriodNoise(n, self.noise)
        self.plants = [task.plant({})] * n
        endless = dataclasses.replace(self.settings, n_steps=_ENDLESS_STEPS)
        self._stepper = engine.start(ExternalCommand(), self.plants[0], endless, self.dist, self._period_noise,
                                     record=False)
        self._started = np.zeros(n, dtype=int)          # the period each run's episode started at
        self.observation = np.zeros((n, dynamics.N_X))
        self.k = np.zeros(n, dtype=int)
        self._runs = np.arange(n)

    @property
    def x(self) -> np.ndarray:
        return self._stepper.state.x

    @property
    def code(self) -> np.ndarray:
        return self._stepper.state.code

    def _count_steps(self) -> None:
        """self.k: each run's plant steps since its episode started (its end step where it ended)."""
        cs, state = self.settings.control_steps, self._stepper.state
        now = (self._stepper.period - self._started) * cs
        ended = np.rint(state.end_time / self.settings.dt).astype(int) - self._started * cs
        self.k = np.where(state.code == RUNNING, now, ended)

    @property
    def time_left(self) -> np.ndarray:
        """(n,) s of each run's episode after its last step."""
        return np.maximum(self.settings.n_steps - self.k, 0) * self.settings.dt

    def start(self, rows: Sequence[int], episodes: Sequence[Episode]) -> None:
        """Begin a new episode in each of `rows` and sense its first instant (self.observation)."""
        rows = np.asarray(rows, dtype=int)
        stepper, period = self._stepper, self._stepper.period
        x0 = np.array([e.x0 for e in episodes], dtype=float).reshape(len(rows), dynamics.N_X)
        for row, episode in zip(rows, episodes):
            self.plants[row] = self.task.plant(episode.plant_factors)
            stepper.rows[row] = engine_plant.plant_rows(self.plants[row], 1)[0]
            self.noise.restart(row, episode.noise_seed)
        stepper.windows[rows] = self.dist.impulse_windows[rows] + period * self.task.period
        self._started[rows] = period
        _, measurement = self.noise.at(rows, np.zeros(len(rows), dtype=int))
        y0 = rig.quantise(x0[:, : dynamics.N_Q] + measurement, self.rig.quantum[rows])
        fresh = kernel.RunState.start(x0, np.zeros((len(rows), dynamics.N_U)), y0, self.rig.max_delay,
                                      stepper.settings.duration, self.settings.settle_tolerance)
        for name, value in fresh._asdict().items():
            getattr(stepper.state, name)[rows] = value
        self._sense()
        self._count_steps()

    def _sense(self) -> None:
        """The observation of every run at the instant it is at, with the noise the kernel gets there
        (a run that has ended is sensed at its last state)."""
        state = self._stepper.state
        actuator, measurement = self.noise.at(self._runs, self._stepper.period - self._started)
        self._period_noise.actuator[:, 0], self._period_noise.measurement[:, 0] = actuator, measurement
        before = rig.RigState(state.y, state.rates, None, None, None, None)
        _, self.observation, _ = rig.sense(self.rig, before, state.x, measurement)

    def advance(self, rows: Sequence[int], commands: np.ndarray) -> np.ndarray:
        """One control period of the running runs `rows` under `commands` (len(rows), 2) (the other runs
        must have ended); returns the commands applied over it (after delay, slew limit and saturation)."""
        rows = np.asarray(rows, dtype=int)
        state = self._stepper.state
        state.z[rows] = commands
        self._stepper.advance(1)
        self._sense()
        self._count_steps()
        return state.u[rows].copy()
