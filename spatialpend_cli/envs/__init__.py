"""The rig as Gymnasium environments (docs/gymnasium.md): `spatialpend/SpatialPendulum-v0`, the paper's
task at a rig's 1 kHz, and `spatialpend/SpatialPendulumBalance-v0`, the task sized for a learner
(envs/task.py: TASKS), each single and vectorised; envs/sb3.py adapts the vector env to Stable-Baselines3.
Needs the `gymnasium` extra; importing spatialpend_cli does not import this.

Importing this package registers the ids; `gymnasium.make("spatialpend_cli.envs:spatialpend/SpatialPendulum-v0")`
imports it for you (Gymnasium's `module:id` convention).
"""
from __future__ import annotations

import gymnasium

ENV_ID = "spatialpend/SpatialPendulum-v0"
BALANCE_ENV_ID = "spatialpend/SpatialPendulumBalance-v0"
TASK_IDS = {ENV_ID: "paper", BALANCE_ENV_ID: "balance"}


def register_envs() -> None:
    """Register the ids of TASK_IDS (each a single env and its native vector env) with Gymnasium, once."""
    for env_id, task in TASK_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="spatialpend_cli.envs.single:SpatialPendulumEnv",
                               vector_entry_point="spatialpend_cli.envs.vector:SpatialPendulumVectorEnv",
                               kwargs={"task": task})


register_envs()
