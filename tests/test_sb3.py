"""The Stable-Baselines3 adapter (envs/sb3.py): SB3's checker on the env it vectorises, the adapter equal to
SB3's DummyVecEnv of single envs across terminations and truncations, PPO trained through it, and the
exported policy equal to SB3's deterministic predict."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize  # noqa: E402

from spatialpend_cli import config  # noqa: E402
from spatialpend_cli.control import NetworkPolicy, build_controller  # noqa: E402
from spatialpend_cli.envs.sb3 import SB3VecEnv, network_policy, sb3_vec_env  # noqa: E402
from spatialpend_cli.envs.single import SpatialPendulumEnv  # noqa: E402

SHORT = dict(task="balance", episode_s=0.2, initial_tilt_deg=8.0, plant_spread=0.2)   # 20 steps, some falls


@pytest.mark.parametrize("task, advice", [("paper", {"symmetric and normalized Box", "dtype float64"}),
                                           ("balance", set())])
def test_sb3_check_env_passes_for_the_env_the_adapter_vectorises(task, advice):
    """The paper's task draws SB3's advice on its N m / N float64 actions; the balance task none."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(SpatialPendulumEnv(task=task))
    messages = [str(w.message) for w in caught]
    assert {a for a in advice if any(a in m for m in messages)} == advice
    assert len(messages) == len(advice), messages


def test_the_adapter_is_sb3s_dummy_vec_env_of_single_envs():
    """Random actions end episodes by falls and by time at different steps: the adapter resets them within the
    step (terminal_observation, TimeLimit.truncated) exactly as DummyVecEnv does with single envs."""
    n, n_steps = 4, 70
    ours = sb3_vec_env(n, **SHORT)
    theirs = DummyVecEnv([lambda: SpatialPendulumEnv(**SHORT)] * n)
    assert isinstance(ours, SB3VecEnv) and ours.observation_space == theirs.observation_space
    assert ours.action_space == theirs.action_space
    ours.seed(11)
    theirs.seed(11)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    assert [i["plant_factors"] for i in ours.reset_infos] == [i["plant_factors"] for i in theirs.reset_infos]
    actions = np.random.default_rng(3).uniform(-1.0, 1.0, (n_steps, n, 2)).astype(np.float32)
    seen = {"terminated": 0, "truncated": 0}
    for step in range(n_steps):
        obs, rewards, dones, infos = ours.step(actions[step])
        obs_, rewards_, dones_, infos_ = theirs.step(actions[step])
        np.testing.assert_allclose(obs, obs_, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(rewards, rewards_, rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(dones, dones_)
        for info, info_ in zip(infos, infos_):
            assert info["TimeLimit.truncated"] == info_.get("TimeLimit.truncated", False)
            assert ("terminal_observation" in info) == ("terminal_observation" in info_)
            if "terminal_observation" in info:
                np.testing.assert_allclose(info["terminal_observation"], info_["terminal_observation"], rtol=1e-6, atol=1e-7)
                seen["truncated" if info["TimeLimit.truncated"] else "terminated"] += 1
        for i in np.flatnonzero(dones):
            assert ours.reset_infos[i]["plant_factors"] == theirs.reset_infos[i]["plant_factors"]
    assert seen["terminated"] >= 2 and seen["truncated"] >= 2      # both kinds of end went through the reset


def _trained(n_envs: int = 8, steps: int = 4096, seed: int = 0):
    envs = VecNormalize(VecMonitor(sb3_vec_env(n_envs, task="balance")), gamma=0.99)
    envs.seed(seed)
    torch.set_num_threads(1)
    model = PPO("MlpPolicy", envs, n_steps=256, batch_size=256, n_epochs=2, seed=seed, device="cpu",
                policy_kwargs={"net_arch": [32, 32], "log_std_init": -1.0})
    initial = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(steps)
    return model, envs, initial


def test_ppo_trains_through_the_adapter_and_its_policy_exports_to_sb3s_predict():
    model, envs, initial = _trained()
    assert model.num_timesteps >= 4096
    assert any(not torch.equal(a, b) for a, b in zip(initial, model.policy.parameters()))    # it learnt
    episodes = list(model.ep_info_buffer)
    assert episodes and all(np.isfinite(e["r"]) and 1 <= e["l"] <= 300 for e in episodes)
    task = envs.venv.venv.task
    # raw observations from the task's region and beyond the normalisation's clip
    rng = np.random.default_rng(4)
    raw = task.x_e + rng.normal(0.0, 1.0, (200, 8)) * np.array([0.1, 0.02, 0.05, 0.05, 1.0, 0.2, 1.0, 1.0])
    raw[:5] *= 50.0
    # as trained (within the bounds), then an action net that drives many to the clip (a larger gain would also
    # scale SB3's float32 rounding past 1e-6)
    for gain in (1.0, 20.0):
        with torch.no_grad():
            model.policy.action_net.weight.mul_(gain)
        policy = network_policy(model, envs, task, name="ppo_test")
        expected, _ = model.predict(envs.normalize_obs(raw.astype(np.float32)), deterministic=True)
        ours = policy.output(0.0, raw[:, :4], raw, np.zeros((len(raw), 0))) / task.action_bound
        np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-6)
    assert [layer.activation for layer in policy.layers] == ["tanh", "tanh", "identity"]
    assert (np.abs(expected) == 1.0).any() and (np.abs(expected) < 1.0).any()   # the clip and the linear range


def test_network_policy_refuses_a_policy_it_cannot_export():
    envs = sb3_vec_env(2, task="balance")
    model = PPO("MlpPolicy", envs, n_steps=16, batch_size=16, device="cpu", use_sde=True,
                policy_kwargs={"squash_output": True})     # a tanh-squashed gSDE policy: its mean is no MLP's output
    with pytest.raises(ValueError, match="squashed"):
        network_policy(model, None, envs.task)


def test_the_vector_adapter_renders_one_sub_environment():
    envs = sb3_vec_env(3, task="balance", render_mode="rgb_array", render_env=1)
    envs.reset()
    envs.step(np.zeros((3, 2), dtype=np.float32))
    images = envs.get_images()
    assert len(images) == 1 and images[0].dtype == np.uint8 and images[0].ndim == 3


def test_the_ppo_example_writes_a_policy_the_compiled_engine_runs(tmp_path, monkeypatch):
    import runpy
    import sys
    from pathlib import Path

    out = tmp_path / "ppo_policy.py"
    example = Path(__file__).resolve().parent.parent / "examples" / "train_ppo.py"
    monkeypatch.setattr(sys, "argv", [str(example), "--steps", "512", "--envs", "4", "--n-steps", "128",
                                      "--batch-size", "128", "--epochs", "1", "--out", str(out)])
    runpy.run_path(str(example), run_name="__main__")
    assert "balanced" in out.read_text() and "PPOPolicy" in out.read_text()
    policy = build_controller(f"{out}:PPOPolicy", config.load_config())    # conftest restores the registry after
    assert isinstance(policy, NetworkPolicy) and policy.name == "ppo_policy"
