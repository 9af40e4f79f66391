"""The rig's native vector environment as a Stable-Baselines3 VecEnv, and a trained SB3 policy as a
control.NetworkPolicy (docs/gymnasium.md, Training with Stable-Baselines3). Needs the `rl` extra;
imported only where asked for (neither spatialpend_cli nor spatialpend_cli.envs imports it).

SB3 resets a finished sub-environment within the step it ended and hands its last observation
over in the info (``terminal_observation``), with ``TimeLimit.truncated`` True where the episode
ran out of time rather than ending by a status; Gymnasium's next-step autoreset of the native env
(envs/vector.py) is mapped onto that by resetting the finished ones (``options["reset_mask"]``) at
once, so sub-environment i is SB3's DummyVecEnv's env i (a SpatialPendulumEnv) step for step.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from spatialpend_cli.control.network import ACTIVATIONS, Layer, NetworkPolicy

from .task import RigTask
from .vector import SpatialPendulumVectorEnv


class SB3VecEnv(VecEnv):
    """`envs` (a SpatialPendulumVectorEnv) as an SB3 VecEnv. The sub-environments share one set of
    attributes (the vector env's): get_attr and env_method answer with the vector env's, once per index,
    and set_attr sets it for all; reset options (set_options) are one dict for every sub-environment."""

    def __init__(self, envs: SpatialPendulumVectorEnv):
        self.envs = envs
        super().__init__(envs.num_envs, envs.single_observation_space, envs.single_action_space)
        self._actions = None

    @property
    def task(self) -> RigTask:
        return self.envs.task

    def reset(self):
        if any(options != self._options[0] for options in self._options):
            raise ValueError("reset options must be the same for every sub-environment")
        seeds = None if all(seed is None for seed in self._seeds) else list(self._seeds)
        obs, info = self.envs.reset(seed=seeds, options=self._options[0] or None)
        self.reset_infos = _per_env(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.envs.step(self._actions)
        dones = terminated | truncated
        infos = [{"TimeLimit.truncated": bool(cut)} for cut in truncated & ~terminated]
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["status"] = str(info["status"][i])
            first, reset_info = self.envs.reset(options={"reset_mask": dones})
            obs[dones] = first[dones]
            resets = _per_env(reset_info, self.num_envs)
            for i in np.flatnonzero(dones):
                self.reset_infos[i] = resets[i]
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.envs.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        """The one sub-environment the vector env renders (its render_env)."""
        return [self.envs.render()]

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self.envs, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        if len(list(self._get_indices(indices))) != self.num_envs:
            raise ValueError(f"{attr_name}: the sub-environments share their attributes; set it for all of them")
        setattr(self.envs, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        result = getattr(self.envs, method_name)(*method_args, **method_kwargs)
        return [result] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))


def _per_env(info: dict, n: int) -> list[dict]:
    """The vector env's info (arrays with `_key` masks) as one dict per sub-environment."""
    return [{key: value[i] for key, value in info.items() if not key.startswith("_") and info[f"_{key}"][i]}
            for i in range(n)]


def sb3_vec_env(num_envs: int, config=None, overrides: Sequence[str] = (), **task_options) -> SB3VecEnv:
    """SB3VecEnv of a new SpatialPendulumVectorEnv (its arguments; task="balance" for the learner's task)."""
    return SB3VecEnv(SpatialPendulumVectorEnv(num_envs, config, overrides, **task_options))


_ACTIVATION_MODULES = {"Tanh": "tanh", "ReLU": "relu", "Identity": "identity"}


def network_policy(model, normalization: VecNormalize | None, task: RigTask, name: str | None = None) -> NetworkPolicy:
    """The deterministic policy of an SB3 actor-critic `model` (PPO, A2C: an MlpPolicy's policy network and
    action net) as a NetworkPolicy: observation statistics of `normalization` (None: none), actions clipped
    to the action space and scaled to N m and N by `task`'s action bounds where it normalises them.
    ValueError for a policy of another form (a squashed output, a feature extractor that is not a flatten,
    an activation outside ACTIVATIONS)."""
    import torch

    policy = model.policy
    if getattr(policy, "squash_output", False) or type(policy.features_extractor).__name__ != "FlattenExtractor":
        raise ValueError("network_policy: only an MlpPolicy without squashed output (a Gaussian policy's mean)")
    layers, pending = [], None
    for module in [*policy.mlp_extractor.policy_net, policy.action_net]:
        if isinstance(module, torch.nn.Linear):
            if pending is not None:
                layers.append(Layer(*pending, "identity"))
            pending = (module.weight.detach().double().numpy(), module.bias.detach().double().numpy())
        elif type(module).__name__ in _ACTIVATION_MODULES and pending is not None:
            layers.append(Layer(*pending, _ACTIVATION_MODULES[type(module).__name__]))
            pending = None
        else:
            raise ValueError(f"network_policy: a {type(module).__name__} layer (Linear and {', '.join(ACTIVATIONS)})")
    layers.append(Layer(*pending, "identity"))
    space = policy.action_space
    scale = task.action_bound if task.normalised_actions else 1.0
    statistics = {}
    if normalization is not None and normalization.norm_obs:
        rms = normalization.obs_rms
        statistics = dict(observation_mean=rms.mean, observation_std=np.sqrt(rms.var + normalization.epsilon),
                          observation_clip=normalization.clip_obs)
    return NetworkPolicy(layers, action_low=np.asarray(space.low, float), action_high=np.asarray(space.high, float),
                         action_scale=scale, name=name, **statistics)
