"""The spatial pendulum on the PRRRR linkage as a Gymnasium environment (docs/gymnasium.md).

One step is one control period of the rig: the action [tau2, f5] is the command of that instant
(or that command over the action bounds, where the task normalises its actions), passed through
the config's delay, slew limit and saturation and held while the plant takes the period's RK4
steps of simulation.dt_s with the config's disturbances (as `spatialpend simulate` runs it).
Tasks, spaces, reward, episode draws and the control period: envs/task.py.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import gymnasium
import numpy as np
from gymnasium import error

from spatialpend_cli import sim

from . import spaces
from .rendering import EpisodeRenderer
from .stepping import RUNNING, EpisodeBatch
from .task import RigTask, rig_task

STATUS_NAMES = ("running", *sim.STATUSES)   # indexed by status code - RUNNING (RUNNING is -1)


def status_name(code: int) -> str:
    return STATUS_NAMES[int(code) - RUNNING]


def step_info(task: RigTask, batch: EpisodeBatch, rows, applied: np.ndarray | None) -> dict:
    """The info of runs `rows` (arrays, first axis the run): the true state, the time, the status and
    the command applied over the step."""
    info = {"state": batch.x[rows], "time_s": batch.k[rows] * task.settings.dt,
            "status": np.array(STATUS_NAMES)[batch.code[rows] - RUNNING]}
    if applied is not None:
        info["applied_command"] = applied
    return info


class TaskSpec:
    """Mixin: `spec.max_episode_steps` is the task's episode length, whatever makes the env (gymnasium.make
    sets a spec without one: the limit is the env's own, not a TimeLimit wrapper's)."""

    task: RigTask
    _spec = None

    @property
    def spec(self):
        return self._spec

    @spec.setter
    def spec(self, value):
        self._spec = None if value is None else dataclasses.replace(value, max_episode_steps=self.task.max_episode_steps)


class SpatialPendulumEnv(TaskSpec, gymnasium.Env):
    """The rig of `config` (a path, a shipped config's name such as "rig", a Config, or None:
    configs/default.yaml) with `overrides` (--set style, e.g. ["sensors.delay_samples=1"]) applied;
    `task_options` are envs/task.rig_task's keywords (task, control_period_s, episode_s,
    action_bounds, normalised_actions, dtype, initial_tilt_deg, plant_spread, randomised_parameters,
    reward_weights, termination_penalty, alive_bonus)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, config=None, overrides: Sequence[str] = (), render_mode: str | None = None, **task_options):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise error.UnsupportedMode(f"render_mode {render_mode!r} (one of {self.metadata['render_modes']})")
        self.render_mode = render_mode
        self.task = rig_task(config, overrides, **task_options)
        self.observation_space = spaces.observation_space(self.task)
        self.action_space = spaces.action_space(self.task)
        self._batch = EpisodeBatch(self.task, 1)
        self._stepped = np.ones(1, dtype=bool)
        self._episode = None
        self._done = True
        self._renderer = EpisodeRenderer(self.task) if render_mode is not None else None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._episode = self.task.draw_episode(self.np_random, options)
        self._batch.start([0], [self._episode])
        self._done = False
        if self._renderer is not None:
            self._renderer.start(self._batch.plants[0], self._batch.x[0])
        info = self._info(None) | {"plant_factors": dict(self._episode.plant_factors)}
        return self._batch.observation[0].astype(self.task.dtype), info

    def step(self, action):
        if self._done:
            raise error.ResetNeeded("call reset() before the first step()" if self._episode is None else
                                    "the episode has ended: call reset() before step()")
        batch = self._batch
        batch.advance(self._stepped, self.task.commands(spaces.checked_commands(action, None)))
        applied, terminated, truncated, rewards = batch.outcome
        terminated, truncated = bool(terminated[0]), bool(truncated[0])
        self._done = terminated or truncated
        if self._renderer is not None:
            self._renderer.add(batch.x[0], status_name(batch.code[0]))
        return (batch.observation[0].astype(self.task.dtype), float(rewards[0]), terminated, truncated,
                self._info(applied[0].copy()))

    def _info(self, applied: np.ndarray | None) -> dict:
        batch = self._batch
        info = {"state": batch.x[0].copy(), "time_s": int(batch.k[0]) * self.task.settings.dt,
                "status": STATUS_NAMES[int(batch.code[0]) - RUNNING]}
        if applied is not None:
            info["applied_command"] = applied
        return info

    def render(self):
        """The animation's frame (figures.animation.MechanismFigure) of the episode so far, RGB uint8."""
        if self._renderer is None:
            gymnasium.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        return self._renderer.frame()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
