"""The rig as Gymnasium environments: `spatialpend/SpatialPendulum-v0`, single and vectorised
(docs/gymnasium.md). Needs the `gymnasium` extra; importing spatialpend_cli does not import this.

Importing this package registers the id; `gymnasium.make("spatialpend_cli.envs:spatialpend/SpatialPendulum-v0")`
imports it for you (Gymnasium's `module:id` convention).
"""
from __future__ import annotations

import gymnasium

ENV_ID = "spatialpend/SpatialPendulum-v0"


def register_envs() -> None:
    """Register ENV_ID (the single env and its native vector env) with Gymnasium, once."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point="spatialpend_cli.envs.single:SpatialPendulumEnv",
                           vector_entry_point="spatialpend_cli.envs.vector:SpatialPendulumVectorEnv")


register_envs()
