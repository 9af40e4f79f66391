"""The Gymnasium environments of the rig: Gymnasium's checker, the LQR through the env equal to
`spatialpend simulate`, the vector env equal to single envs, bad actions refused."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium import error  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from spatialpend_cli import config, simulate  # noqa: E402
from spatialpend_cli.control import build_controller  # noqa: E402
from spatialpend_cli.envs import ENV_ID  # noqa: E402
from spatialpend_cli.envs.single import SpatialPendulumEnv  # noqa: E402


# LQR designed for the sampled loop at the env's 1 ms (the continuous design needs <= 0.5 ms)
DISCRETE_LQR = ["lqr.design=discrete"]
CONFIGS = [pytest.param(None, id="default"), pytest.param(config.RIG_CONFIG, id="rig")]


@pytest.mark.parametrize("path", CONFIGS)
def test_gymnasium_env_checker_passes(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")      # its advice on unbounded observations and unnormalised actions
        check_env(SpatialPendulumEnv(path))


def _lqr_policy(env_config):
    lqr = build_controller("lqr", env_config)
    x_e = simulate.dynamics.equilibrium_state(env_config.equilibrium_q())
    return lambda obs: -(obs - x_e) @ lqr.K_r.T


def _simulated_states(cfg, alpha0, beta0, seed):
    run = config.with_sections(cfg, {"simulation": {"controller": "lqr", "record_interval_s": cfg.simulation.control_period_s},
                                     "disturbance": {"alpha0_deg": alpha0, "beta0_deg": beta0, "seed": seed}}, "test")
    result = simulate.simulate_configs([run])
    return result.x[0], result.status[0]


@pytest.mark.parametrize("path", CONFIGS)
def test_the_lqr_through_the_env_is_spatialpend_simulate(path):
    env = SpatialPendulumEnv(path, DISCRETE_LQR)
    policy = _lqr_policy(env.task.config)
    options = {"alpha0_deg": 1.5, "beta0_deg": -1.0, "noise_seed": 7}
    obs, info = env.reset(seed=0, options=options)
    states, done = [info["state"]], False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        states.append(info["state"])
        done = terminated or truncated
    expected, status = _simulated_states(env.task.config, 1.5, -1.0, 7)
    expected = expected[np.isfinite(expected).all(axis=1)]
    assert len(states) == len(expected)
    np.testing.assert_allclose(np.array(states), expected, rtol=0, atol=1e-9)
    assert terminated == (status in ("fell", "left_workspace", "diverged"))
