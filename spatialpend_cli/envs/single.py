"""The spatial pendulum on the PRRRR linkage as a Gymnasium environment (docs/gymnasium.md).

One step is one control period of the rig: the action [tau2, f5] is the command of that instant,
passed through the config's delay, slew limit and saturation and held while the plant takes the
period's RK4 steps of simulation.dt_s with the config's disturbances (as `spatialpend simulate`
runs it). Spaces, reward, episode draws and the control period: envs/task.py.
"""
from __future__ import annotations

from collections.abc import Sequence

import gymnasium
import numpy as np
from gymnasium import error

from spatialpend_cli import sim

from . import spaces
from .stepping import ENDING_STATUSES, RUNNING, EpisodeBatch
from .task import RigTask, rig_task

RENDER_TILT_SCALE = 5.0           # the drawn pendulum's tilt is exaggerated this much (named in the frame)
STATUS_NAMES = np.array(["running", *sim.STATUSES])   # indexed by status code - RUNNING (RUNNING is -1)
ENDING = np.isin(np.arange(len(STATUS_NAMES)) + RUNNING, [sim.STATUS_CODES[s] for s in ENDING_STATUSES])


def status_name(code: int) -> str:
    return str(STATUS_NAMES[code - RUNNING])


def step_outcome(task: RigTask, code: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(terminated, truncated) per run after a step: ended by a status, or out of time."""
    terminated = ENDING[code - RUNNING]
    return terminated, ~terminated & (k >= task.settings.n_steps)


def step_info(task: RigTask, batch: EpisodeBatch, rows: np.ndarray, applied: np.ndarray | None) -> dict:
    """The info of runs `rows` (arrays, first axis the run): the true state, the time, the status and
    the command applied over the step."""
    info = {"state": batch.x[rows].copy(), "time_s": batch.k[rows] * task.settings.dt,
            "status": STATUS_NAMES[batch.code[rows] - RUNNING]}
    if applied is not None:
        info["applied_command"] = applied
    return info


def _first(info: dict) -> dict:
    """The info of a single env from the batch's (its one run)."""
    return {key: value[0].item() if value[0].ndim == 0 else value[0] for key, value in info.items()}


class SpatialPendulumEnv(gymnasium.Env):
    """The rig of `config` (a path, a Config, or None: configs/default.yaml) with `overrides`
    (--set style, e.g. ["sensors.delay_samples=1"]) applied; `task_options` are envs/task.rig_task's
    keywords (control_period_s, initial_tilt_deg, plant_spread, randomised_parameters,
    reward_weights, termination_penalty)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, config=None, overrides: Sequence[str] = (), render_mode: str | None = None, **task_options):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise error.UnsupportedMode(f"render_mode {render_mode!r} (one of {self.metadata['render_modes']})")
        self.render_mode = render_mode
        self.task = rig_task(config, overrides, **task_options)
        self.observation_space = spaces.observation_space(self.task)
        self.action_space = spaces.action_space(self.task)
        self._batch = EpisodeBatch(self.task, 1)
        self._episode = None
        self._done = True
        self._states: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._episode = self.task.draw_episode(self.np_random, options)
        self._batch.start([0], [self._episode])
        self._done = False
        self._states = [self._batch.x[0].copy()]
        info = _first(step_info(self.task, self._batch, np.array([0]), None))
        return self._batch.observation[0].copy(), info | {"plant_factors": dict(self._episode.plant_factors)}

    def step(self, action):
        if self._done:
            raise error.ResetNeeded("the episode has ended: call reset() before step()")
        command = spaces.checked_commands(action, None)
        applied = self._batch.advance([0], command[None])[0]
        terminated, truncated = (bool(v[0]) for v in step_outcome(self.task, self._batch.code, self._batch.k))
        self._done = terminated or truncated
        x = self._batch.x[0].copy()
        reward = float(self.task.reward(x[None], applied[None], np.array([terminated]), self._batch.time_left[:1])[0])
        if self.render_mode is not None:
            self._states.append(x)
        info = _first(step_info(self.task, self._batch, np.array([0]), applied[None]))
        return self._batch.observation[0].copy(), reward, terminated, truncated, info

    def render(self):
        """The animation's frame (animation.mechanism_frame) of the episode so far, RGB uint8."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        from spatialpend_cli.figures import animation

        states = np.array(self._states)
        plant = self._batch.plants[0]
        linkage, pendulum = animation.mechanism_frames(states, plant, RENDER_TILT_SCALE)
        lo, hi = self.task.settings.s5_range
        rail = np.array([[0.0, lo, 0.0], [0.0, hi, 0.0]])
        t = np.arange(len(states)) * self.task.period
        title = f"spatialpend/SpatialPendulum-v0: {status_name(self._batch.code[0])}"
        return animation.mechanism_frame(t, linkage, pendulum, np.degrees(states[:, 2:4]), rail, title=title,
                                         tilt_scale=RENDER_TILT_SCALE)
