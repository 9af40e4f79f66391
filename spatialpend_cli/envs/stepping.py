"""A batch of episodes of one task, advanced one control period per call with commands from outside.

Each run is its own episode (its own step count, plant, noise streams and rig memory), so the
vector environment resets runs one at a time. The rules are simulate.py's (docs/RIG.md): at each
control instant sense (the observation), take the command, pass it through the delay, slew limit
and saturation, then integrate the control period's RK4 steps with the impulses and the held
noise; a run ends frozen on `fell`, `left_workspace` or `diverged`.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from spatialpend_cli import dynamics, rig, simulate
from spatialpend_cli.disturbances import NoiseStreams, disturbances_from_configs, impulse_force

from .task import Episode, RigTask

RUNNING = simulate.RUNNING_CODE
ENDING_STATUSES = (simulate.FELL, simulate.LEFT_WORKSPACE, simulate.DIVERGED)


class _NoInternalState:
    """The command comes from outside: no controller state for the RK4 step to integrate."""

    @staticmethod
    def internal_derivative(group, y, u, z):
        return np.zeros((y.shape[0], 0))


class EpisodeBatch:
    """n runs of `task`; `start` begins episodes, `advance` steps the running ones one control period."""

    def __init__(self, task: RigTask, n: int):
        self.task, self.n = task, n
        self.settings = task.settings
        self.rig = self.settings.rig.take(np.zeros(n, dtype=int))
        q_e = np.asarray(task.config.equilibrium_q())
        self.dist = disturbances_from_configs([task.config] * n, q_e)
        self.noise = NoiseStreams(self.dist)
        self.x = np.tile(task.x_e, (n, 1))
        self.k = np.zeros(n, dtype=int)                 # each run's plant step
        self.code = np.full(n, RUNNING)
        self.plants = [task.plant({})] * n
        self.plant = dynamics.per_run_plant(self.plants)
        self.rig_state = rig.initial_rig_state(np.zeros((n, dynamics.N_Q)), self.rig.max_delay)
        self.actuator = np.zeros((n, dynamics.N_U))
        self.measurement = np.zeros((n, dynamics.N_Q))
        self.observation = np.zeros((n, dynamics.N_X))

    @property
    def time_left(self) -> np.ndarray:
        """(n,) s of each run's episode after its last step (its end time where it ended)."""
        return np.maximum(self.settings.n_steps - self.k, 0) * self.settings.dt

    def start(self, rows: Sequence[int], episodes: Sequence[Episode]) -> None:
        """Begin a new episode in each of `rows` and sense its first instant (self.observation)."""
        rows = np.asarray(rows, dtype=int)
        for row, episode in zip(rows, episodes):
            self.x[row] = episode.x0
            self.plants[row] = self.task.plant(episode.plant_factors)
            self.noise.restart(row, episode.noise_seed)
        self.plant = dynamics.per_run_plant(self.plants)
        self.k[rows], self.code[rows] = 0, RUNNING
        _, measurement = self.noise.at(rows, np.zeros(len(rows), dtype=int))
        y0 = rig.quantise(self.x[rows, : dynamics.N_Q] + measurement, self.rig.quantum[rows])
        fresh = rig.initial_rig_state(y0, self.rig.max_delay)
        for name in ("y_previous", "rate", "held", "command", "applied", "effort"):
            getattr(self.rig_state, name)[rows] = getattr(fresh, name)
        self._sense(rows)

    def _sense(self, rows: np.ndarray) -> None:
        periods = self.k[rows] // self.settings.control_steps
        self.actuator[rows], self.measurement[rows] = self.noise.at(rows, periods)
        _, seen, state = rig.sense(self.rig.take(rows), self.rig_state.take(rows), self.x[rows], self.measurement[rows])
        self.observation[rows] = seen
        self.rig_state.y_previous[rows], self.rig_state.rate[rows] = state.y_previous, state.rate

    def advance(self, rows: Sequence[int], commands: np.ndarray) -> np.ndarray:
        """One control period of the running runs `rows` under `commands` (len(rows), 2); returns the
        commands applied over it (after delay, slew limit and saturation), (len(rows), 2)."""
        rows = np.asarray(rows, dtype=int)
        s, dt = self.settings, self.settings.dt
        rig_rows = self.rig.take(rows)
        applied, state = rig.actuate(rig_rows, self.rig_state.take(rows), np.asarray(commands, dtype=float), s.u_max)
        x, effort, plant = self.x[rows], state.effort, self.plant.select(rows)
        code = np.full(len(rows), RUNNING)
        steps = np.full(len(rows), s.control_steps)
        z = np.zeros((len(rows), 0))
        windows, torque = self.dist.impulse_windows[rows], self.dist.impulse_torque[rows]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            for j in range(s.control_steps):
                t = ((self.k[rows] + j) * dt)[:, None]
                impulse = impulse_force(windows, torque, t, dt)
                x_next, _, effort_next, undefined = simulate.rk4_step(
                    _NoInternalState, None, plant, x, z, effort, applied, self.actuator[rows], impulse,
                    self.measurement[rows], rig_rows, dt)
                step_code = simulate.classify(x_next, z, undefined, s, plant)
                running = code == RUNNING
                finite = np.isfinite(x_next).all(axis=1)
                x = np.where((running & finite)[:, None], x_next, x)   # an ended run keeps its last finite state
                effort = np.where(running[:, None], effort_next, effort)
                code = np.where(running, step_code, code)
                steps[running & (code != RUNNING)] = j + 1
        self.x[rows], self.code[rows] = x, code
        self.k[rows] += steps                           # a run that ended: its end step
        for name in ("held", "command", "applied"):
            getattr(self.rig_state, name)[rows] = getattr(state, name)
        self.rig_state.effort[rows] = effort
        self._sense(rows)
        return applied
