"""The rig's native vector environment: every sub-environment of a step in one batched call.

`gymnasium.make_vec("spatialpend/SpatialPendulum-v0", num_envs=N, vectorization_mode="vector_entry_point")`
(the default for this id). Sub-environment i is SpatialPendulumEnv stepped with the same actions
and seeds: reset(seed=s) seeds it with s + i (a list gives each its own), its episodes are drawn
from its own Generator (tilt, plant factors, noise seed: envs/task.py), and Gymnasium's next-step
autoreset restarts it on the step after it ended (that step ignores its action and returns the
new episode's first observation, reward 0, and the new episode's `plant_factors`). `options` of
reset apply to every sub-environment reset; `options["reset_mask"]` resets only those marked. The
info holds per-run arrays, each with Gymnasium's `_key` mask. With render_mode="rgb_array" it
renders sub-environment 0 (`render_env`: another).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import error
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import spaces
from .rendering import EpisodeRenderer
from .single import SpatialPendulumEnv, TaskSpec, status_name, step_info
from .stepping import EpisodeBatch
from .task import rig_task


class SpatialPendulumVectorEnv(TaskSpec, VectorEnv):
    """num_envs sub-environments of the rig of `config` (the arguments as for SpatialPendulumEnv)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": SpatialPendulumEnv.metadata["render_modes"],
                "render_fps": SpatialPendulumEnv.metadata["render_fps"]}

    def __init__(self, num_envs: int, config=None, overrides: Sequence[str] = (), render_mode: str | None = None,
                 render_env: int = 0, **task_options):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} (one of {self.metadata['render_modes']})")
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.num_envs = int(num_envs)
        if not 0 <= int(render_env) < self.num_envs:
            raise ValueError(f"render_env must be a sub-environment (0 to {self.num_envs - 1}), got {render_env}")
        self.render_mode, self.render_env = render_mode, int(render_env)
        self.task = rig_task(config, overrides, **task_options)
        self.single_observation_space = spaces.observation_space(self.task)
        self.single_action_space = spaces.action_space(self.task)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._batch = EpisodeBatch(self.task, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._factors = np.array([{} for _ in range(self.num_envs)], dtype=object)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._started = False
        self._renderer = EpisodeRenderer(self.task) if render_mode is not None else None

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        seeds = [None if seed is None else seed + i for i in range(self.num_envs)] if seed is None or isinstance(
            seed, (int, np.integer)) else list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} sub-environments")
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(self.num_envs, dtype=bool)))
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},) with a True")
        if not self._started and not mask.all():
            raise ValueError("the first reset must reset every sub-environment")
        rows = np.flatnonzero(mask)
        for i in rows:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        self._start(rows, options)
        self._autoreset[rows] = False
        self._started = True
        return self._observation(), self._info(rows, None, rows)

    def step(self, actions):
        if not self._started:
            raise error.ResetNeeded("call reset() before the first step()")
        # the actions of sub-environments that reset now are ignored; the others are checked before any step
        commands = self.task.commands(spaces.checked_commands(actions, self.num_envs, used=~self._autoreset))
        restarting = np.flatnonzero(self._autoreset)
        self._batch.advance(~self._autoreset, commands)
        applied, terminated, truncated, rewards = (part.copy() for part in self._batch.outcome)
        if len(restarting):
            self._start(restarting, {})
        self._autoreset = terminated | truncated
        if self._renderer is not None and self.render_env not in restarting:
            self._renderer.add(self._batch.x[self.render_env], status_name(self._batch.code[self.render_env]))
        return (self._observation(), rewards, terminated, truncated,
                self._info(np.arange(self.num_envs), applied, restarting))

    def render(self):
        """The frame of sub-environment `render_env`'s episode so far (SpatialPendulumEnv.render)."""
        return None if self._renderer is None else self._renderer.frame()

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()

    def _observation(self) -> np.ndarray:
        return self._batch.observation.astype(self.task.dtype)

    def _start(self, rows: np.ndarray, options: dict) -> None:
        episodes = [self.task.draw_episode(self._rngs[i], options) for i in rows]
        self._batch.start(rows, episodes)
        for row, episode in zip(rows, episodes):
            self._factors[row] = dict(episode.plant_factors)
        if self._renderer is not None and self.render_env in rows:
            self._renderer.start(self._batch.plants[self.render_env], self._batch.x[self.render_env])

    def _info(self, rows: np.ndarray, applied: np.ndarray | None, started: np.ndarray) -> dict:
        """Per-run arrays of every sub-environment (rows: those the info is about, `started` those whose
        episode began now, with their plant factors), with `_key` masks."""
        every = np.arange(self.num_envs)
        info = step_info(self.task, self._batch, every, applied)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[rows] = True
        began = np.zeros(self.num_envs, dtype=bool)
        began[started] = True
        return info | {f"_{key}": mask for key in list(info)} | {"plant_factors": self._factors.copy(),
                                                                  "_plant_factors": began}
