"""The Gymnasium environments of the rig: Gymnasium's checker, the LQR through the env equal to
`spatialpend simulate`, the vector env equal to single envs, bad actions refused."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium import error  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from spatialpend_cli import config, sim  # noqa: E402
from spatialpend_cli.model import dynamics  # noqa: E402
from spatialpend_cli.control import build_controller  # noqa: E402
from spatialpend_cli.envs import ENV_ID  # noqa: E402
from spatialpend_cli.envs.single import SpatialPendulumEnv  # noqa: E402
from spatialpend_cli.envs.vector import SpatialPendulumVectorEnv  # noqa: E402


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
    x_e = dynamics.equilibrium_state(env_config.equilibrium_q())
    return lambda obs: -(obs - x_e) @ lqr.K_r.T


def _simulated_states(cfg, alpha0, beta0, seed):
    run = config.with_sections(cfg, {"simulation": {"controller": "lqr", "record_interval_s": cfg.simulation.control_period_s},
                                     "disturbance": {"alpha0_deg": alpha0, "beta0_deg": beta0, "seed": seed}}, "test")
    result = sim.simulate_configs([run])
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


def test_the_lqr_through_the_vector_env_is_spatialpend_simulate():
    envs = SpatialPendulumVectorEnv(2, None, [*DISCRETE_LQR, "simulation.duration_s=0.5"])
    policy = _lqr_policy(envs.task.config)
    obs, info = envs.reset(seed=0, options={"alpha0_deg": 1.5, "beta0_deg": -1.0, "noise_seed": 7})
    states = [info["state"]]
    for _ in range(envs.task.max_episode_steps):
        obs, reward, terminated, truncated, info = envs.step(policy(obs))
        states.append(info["state"])
    assert truncated.all() and not terminated.any()
    expected, status = _simulated_states(envs.task.config, 1.5, -1.0, 7)
    assert status == "stabilised"
    for i in range(2):
        np.testing.assert_allclose(np.array(states)[:, i], expected, rtol=0, atol=1e-9)


def _random_actions(env, n_steps, n_envs, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n_steps, n_envs, 2)) * env.task.action_bound * 0.3


@pytest.mark.parametrize("path", CONFIGS)
def test_n_sub_environments_are_n_single_envs(path):
    """Random actions end episodes at different steps: the autoreset, the per-env seeds and the
    plant factors drawn per episode must all line up with single envs stepped alike."""
    n, n_steps = 3, 130
    options = dict(config=path, overrides=["simulation.dt_s=5e-4", "simulation.duration_s=0.1"], control_period_s=2e-3,
                   initial_tilt_deg=10.0, plant_spread=0.2)
    envs = SpatialPendulumVectorEnv(n, **options)
    singles = [SpatialPendulumEnv(**options) for _ in range(n)]
    actions = _random_actions(envs, n_steps, n, 1)
    obs, info = envs.reset(seed=5)
    expected = [env.reset(seed=5 + i) for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, [o for o, _ in expected])
    ended, episodes = np.zeros(n, dtype=bool), np.zeros(n, dtype=int)
    for step in range(n_steps):
        obs, reward, terminated, truncated, info = envs.step(actions[step])
        for i, env in enumerate(singles):
            if ended[i]:                      # next-step autoreset: the vector env restarts it now
                single_obs, single_info = env.reset()
                single = (single_obs, 0.0, False, False, single_info)
                episodes[i] += 1
            else:
                single = env.step(actions[step, i])
            np.testing.assert_allclose(obs[i], single[0], rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(reward[i], single[1], rtol=1e-9, atol=1e-12)
            assert (terminated[i], truncated[i]) == single[2:4]
            np.testing.assert_allclose(info["state"][i], single[4]["state"], rtol=1e-9, atol=1e-12)
        ended = terminated | truncated
    assert (episodes >= 2).all()              # every sub-environment went through autoresets


def test_a_bad_action_raises_and_leaves_every_sub_environment_as_it_was():
    envs = SpatialPendulumVectorEnv(3)
    obs, _ = envs.reset(seed=0)
    reference = SpatialPendulumVectorEnv(3)
    reference.reset(seed=0)
    good = np.zeros((3, 2))
    for bad in (np.array([[0.0, 0.0], [np.nan, 0.0], [0.0, 0.0]]), np.zeros((2, 2)), np.zeros(6), [["a", "b"]] * 3,
                np.array([[0.0, np.inf]] * 3)):
        with pytest.raises(error.InvalidAction):
            envs.step(bad)
    np.testing.assert_array_equal(envs.step(good)[0], reference.step(good)[0])
    env = SpatialPendulumEnv()
    env.reset(seed=0)
    for bad in (np.array([np.nan, 0.0]), np.zeros(3), np.zeros((1, 2)), "x"):
        with pytest.raises(error.InvalidAction):
            env.step(bad)
    env.step(np.zeros(2))


def test_make_and_make_vec_by_id():
    env = gymnasium.make(ENV_ID, config=config.RIG_CONFIG, overrides=["sensors.delay_samples=2"])
    assert env.unwrapped.task.config.sensors.delay_samples == 2
    assert env.unwrapped.task.period == 1e-3 and env.action_space.high.tolist() == [0.5, 10.0]
    envs = gymnasium.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, SpatialPendulumVectorEnv) and envs.observation_space.shape == (4, 8)
    assert SpatialPendulumEnv().task.period == 1e-3                 # the default config's 0.1 ms is no policy rate
    assert SpatialPendulumEnv(None, ["simulation.control_period_s=5e-4"]).task.period == 5e-4


def test_render_draws_the_animation_frame():
    env = SpatialPendulumEnv(render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(20):
        env.step(np.array([0.0, 1.0]))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == first.shape == (368, 800, 3)
    assert (frame != first).any()


def test_the_package_and_its_help_never_import_gymnasium():
    import subprocess
    import sys

    code = ("import sys, spatialpend_cli, spatialpend_cli.cli\n"
            "from typer.testing import CliRunner\n"
            "assert CliRunner().invoke(spatialpend_cli.cli.app, ['--help']).exit_code == 0\n"
            "assert 'gymnasium' not in sys.modules, 'gymnasium was imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_training_example_writes_a_policy_the_controller_registry_builds(tmp_path, monkeypatch):
    import runpy
    import sys
    from pathlib import Path

    pytest.importorskip("cma")
    out = tmp_path / "policy.py"
    example = Path(__file__).resolve().parent.parent / "examples" / "train_linear_policy.py"
    monkeypatch.setattr(sys, "argv", [str(example), "--generations", "2", "--popsize", "3",
                                      "--out", str(out)])
    runpy.run_path(str(example), run_name="__main__")
    cfg = config.load_config()
    from spatialpend_cli.control import CONTROLLERS

    registered = dict(CONTROLLERS)
    try:
        policy = build_controller(f"{out}:TrainedLinearPolicy", cfg)
    finally:                                   # the registry as it was for the other tests
        CONTROLLERS.clear()
        CONTROLLERS.update(registered)
    x = np.tile(dynamics.equilibrium_state(cfg.equilibrium_q()), (3, 1))
    np.testing.assert_array_equal(policy.output(0.0, x[:, :4], x, np.zeros((3, 0))), np.zeros((3, 2)))
