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
from spatialpend_cli.envs.task import BALANCE_ALIVE_BONUS  # noqa: E402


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

    from spatialpend_cli.control.base import has_compiled_law

    pytest.importorskip("cma")
    out = tmp_path / "policy.py"
    example = Path(__file__).resolve().parent.parent / "examples" / "train_linear_policy.py"
    monkeypatch.setattr(sys, "argv", [str(example), "--generations", "2", "--popsize", "3",
                                      "--out", str(out)])
    runpy.run_path(str(example), run_name="__main__")
    cfg = config.load_config()
    policy = build_controller(f"{out}:TrainedLinearPolicy", cfg)    # conftest restores the registry after
    assert has_compiled_law(type(policy))                            # a NetworkPolicy: the scorecard runs it compiled
    x = np.tile(dynamics.equilibrium_state(cfg.equilibrium_q()), (3, 1))
    np.testing.assert_array_equal(policy.output(0.0, x[:, :4], x, np.zeros((3, 0))), np.zeros((3, 2)))


def test_the_balance_task_is_sized_for_a_learner():
    """10 ms and 3 s (300 steps, in spec.max_episode_steps as gymnasium.make gives it), float32 spaces, actions
    over [-1, 1] applied in units of the bounds, a bounded reward that the bounds do not change."""
    from spatialpend_cli.envs import BALANCE_ENV_ID

    env = gymnasium.make(BALANCE_ENV_ID)
    task = env.unwrapped.task
    assert env.spec.max_episode_steps == task.max_episode_steps == 300 and task.period == pytest.approx(0.01)
    assert env.observation_space.dtype == env.action_space.dtype == np.float32
    assert env.action_space.low.tolist() == [-1.0, -1.0] and env.action_space.high.tolist() == [1.0, 1.0]
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32
    obs, reward, *_, info = env.step(np.array([0.5, -0.25], dtype=np.float32))
    np.testing.assert_allclose(info["applied_command"], [0.5 * 1.0, -0.25 * 10.0])     # the bounds 1 N m, 10 N
    assert 0.0 <= reward <= task.period * BALANCE_ALIVE_BONUS
    wider = SpatialPendulumEnv(task="balance", action_bounds=(2.0, 20.0)).task
    fall = np.deg2rad(task.config.simulation.fall_angle_deg)
    x = np.tile(task.x_e, (5, 1))
    x[1, 2] = fall / 2                                   # a quarter of the bonus lost
    x[2, 2] = x[2, 3] = -fall / 2                        # half
    x[3, 3] = 2 * fall                                   # beyond the fall angle: nothing, and no penalty
    x[4, 4], x[4, 5] = 100.0, 5.0                        # a spinning crank, a fast slider: the full bonus
    u = np.array([[0.0, 0.0], [0.5, 5.0], [1.0, -10.0], [0.0, 0.0], [-1.0, 10.0]])
    running = sim.RUNNING
    code = np.array([running, running, running, sim.STATUS_CODES["fell"], running])
    k = np.array([100, 100, 100, 150, task.settings.n_steps])    # plant steps since the start: the last out of time
    expected = task.period * BALANCE_ALIVE_BONUS * np.array([1.0, 0.75, 0.5, 0.0, 1.0])
    for t in (task, wider):
        applied, terminated, truncated, rewards = t.outcomes(code, k, x, u, np.ones(5, dtype=bool))
        np.testing.assert_allclose(rewards, expected, rtol=1e-12, atol=1e-15)
        assert terminated.tolist() == [False, False, False, True, False]
        assert truncated.tolist() == [False, False, False, False, True] and np.array_equal(applied, u)
        applied, terminated, truncated, rewards = t.outcomes(code, k, x, u, np.array([True, False, True, False, True]))
        assert rewards[1] == rewards[3] == 0.0 and not terminated.any() and truncated.tolist()[-1]
        assert np.array_equal(applied[[1, 3]], np.zeros((2, 2)))
    for bad in (0.0, -1.0, float("nan"), float("inf"), "x"):
        with pytest.raises(ValueError, match="^alive_bonus must be"):
            SpatialPendulumEnv(task="balance", alive_bonus=bad)
    paper = SpatialPendulumEnv().task                   # the paper's penalty is the largest cost rate: it scales
    assert SpatialPendulumEnv(action_bounds=(2.0, 20.0)).task.termination_penalty < paper.termination_penalty
    assert gymnasium.make(ENV_ID).spec.max_episode_steps == paper.max_episode_steps == 1000


def test_the_vector_envs_reset_info_holds_each_episodes_plant_factors():
    envs = SpatialPendulumVectorEnv(3, plant_spread=0.2, overrides=["simulation.duration_s=0.01"])
    singles = [SpatialPendulumEnv(plant_spread=0.2, overrides=["simulation.duration_s=0.01"]) for _ in range(3)]
    _, info = envs.reset(seed=2)
    assert info["_plant_factors"].all()
    for i, env in enumerate(singles):
        assert info["plant_factors"][i] == env.reset(seed=2 + i)[1]["plant_factors"] != {}
    for _ in range(envs.task.max_episode_steps):
        envs.step(np.zeros((3, 2)))
    _, _, _, _, info = envs.step(np.zeros((3, 2)))       # every sub-environment restarts here (next-step autoreset)
    assert info["_plant_factors"].all()
    for i, env in enumerate(singles):
        assert info["plant_factors"][i] == env.reset()[1]["plant_factors"]
    _, _, _, _, info = envs.step(np.zeros((3, 2)))
    assert not info["_plant_factors"].any()


def test_shipped_configs_are_found_by_name_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rig = config.load_config(config.RIG_CONFIG)
    for name in ("rig", "rig.yaml", "configs/rig.yaml"):
        assert SpatialPendulumEnv(name).task.config.sensors == rig.sensors, name
    (tmp_path / "rig.yaml").write_text("extends: default.yaml\nsensors:\n  delay_samples: 3\n")
    assert SpatialPendulumEnv("rig.yaml").task.config.sensors.delay_samples == 3       # a user's own file first
    with pytest.raises(config.ConfigError, match="nothing_here"):
        SpatialPendulumEnv("nothing_here")


def test_stepping_before_reset_says_so():
    with pytest.raises(error.ResetNeeded, match=r"call reset\(\) before the first step\(\)"):
        SpatialPendulumEnv().step(np.zeros(2))
    with pytest.raises(error.ResetNeeded, match=r"call reset\(\) before the first step\(\)"):
        SpatialPendulumVectorEnv(2).step(np.zeros((2, 2)))
    env = SpatialPendulumEnv(overrides=["simulation.duration_s=0.002"])
    env.reset(seed=0)
    env.step(np.zeros(2))
    env.step(np.zeros(2))
    with pytest.raises(error.ResetNeeded, match="the episode has ended"):
        env.step(np.zeros(2))


def test_the_vector_env_renders_the_sub_environment_asked_for():
    options = dict(task="balance", initial_tilt_deg=3.0)
    envs = SpatialPendulumVectorEnv(3, render_mode="rgb_array", render_env=2, **options)
    single = SpatialPendulumEnv(render_mode="rgb_array", **options)
    envs.reset(seed=0)
    single.reset(seed=2)
    actions = np.random.default_rng(0).uniform(-0.2, 0.2, (5, 3, 2))
    for a in actions:
        envs.step(a)
        single.step(a[2])
    np.testing.assert_array_equal(envs.render(), single.render())
    with pytest.raises(ValueError, match="render_env"):
        SpatialPendulumVectorEnv(3, render_mode="rgb_array", render_env=3)


def test_record_video_writes_a_video(tmp_path):
    pytest.importorskip("moviepy", reason="RecordVideo needs moviepy and its ffmpeg")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(SpatialPendulumEnv(render_mode="rgb_array", task="balance", episode_s=0.2), str(tmp_path),
                      episode_trigger=lambda episode: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
        done = terminated or truncated
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
