"""Train a policy for the rig with Stable-Baselines3's PPO on the balance task, and write it as a policy file.

The balance task (envs/task.py: 10 ms control, 3 s episodes, actions over [-1, 1] of 1 N m and
10 N, float32) runs as SB3's VecEnv through the adapter (envs/sb3.py), under VecMonitor and
VecNormalize (observations and rewards normalised by running statistics). After training, the
deterministic policy (the Gaussian's mean) is exported with the observation statistics as a
control.NetworkPolicy and evaluated on the compiled engine: 36 episodes of the task from a 6 x 6
grid of initial tilts over +-3 deg (the four corners, the scorecard's start, included), each
balanced if it runs its 3 s without falling. The file it writes (--out) is a controller for
`simulate`, `benchmark` and `roa` (`--controller <file>:PPOPolicy`, at the task's control period
and actuator bounds: the commands in its docstring).

    pip install 'spatialpend[rl]'
    python examples/train_ppo.py [--steps 300000] [--seed 0] [--envs 8] [--out ppo_policy.py]

PPO's settings are SB3's defaults but for a rollout of 8 x 256 steps and an initial action std of
exp(-2) = 0.14 (as the RL Zoo's for MuJoCo's balance tasks: log_std_init -2); VecNormalize as the Zoo's.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

EVALUATION_TILTS_DEG = np.linspace(-3.0, 3.0, 6)


def evaluation(policy, task) -> dict:
    """The policy on the compiled engine from the EVALUATION_TILTS_DEG grid of (alpha_0, beta_0): statuses."""
    from spatialpend_cli import config, sim

    cfg = task.config
    configs = [config.with_sections(cfg, {"disturbance": {"alpha0_deg": float(a), "beta0_deg": float(b)}}, "evaluation")
               for a in EVALUATION_TILTS_DEG for b in EVALUATION_TILTS_DEG]
    plan = sim.Plan.single(policy, sim.simulated_plant(cfg), task.settings,
                           sim.disturbances_from_configs(configs, np.asarray(cfg.equilibrium_q())))
    status = sim.simulate(plan, "compiled", record=False).status
    return {"episodes": len(status), "balanced": int(np.isin(status, ["stabilised", "unsettled"]).sum()),
            "stabilised": int((status == "stabilised").sum())}


POLICY_DOC = '''A policy trained by examples/train_ppo.py: {summary}.

Run it at the balance task's control period and actuator bounds, beside an LQR designed for that period:
    spatialpend simulate --controller {path}:PPOPolicy {settings}
    spatialpend benchmark --quick --controllers lqr,{path}:PPOPolicy {settings} --set lqr.design=discrete
'''


def task_settings(task) -> str:
    s = task.config.simulation
    return (f"--set simulation.control_period_s={s.control_period_s!r} --set simulation.tau2_max_Nm={s.tau2_max_Nm!r} "
            f"--set simulation.f5_max_N={s.f5_max_N!r}")


def arguments(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=None, help="config file or shipped config name (default: default.yaml)")
    parser.add_argument("--steps", type=int, default=300_000, help="environment steps of training")
    parser.add_argument("--envs", type=int, default=8, help="sub-environments of the vector env")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-steps", type=int, default=256, help="PPO's rollout per sub-environment")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--learning-rate", type=float, default=3e-4)
    parser.add_argument("--log-std-init", type=float, default=-2.0, help="initial log std of the Gaussian policy")
    parser.add_argument("--gae-lambda", type=float, default=0.95)
    parser.add_argument("--verbose", type=int, default=0, help="SB3's progress table per rollout (1)")
    parser.add_argument("--out", type=Path, default=Path("ppo_policy.py"))
    return parser.parse_args(argv)


def ppo_model(args: argparse.Namespace):
    """(PPO model, its VecNormalize(VecMonitor(adapter)) envs, the adapter) of the arguments, seeded."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from spatialpend_cli.envs.sb3 import sb3_vec_env

    torch.set_num_threads(1)               # a 64 x 64 network: threads cost more than they give
    raw = sb3_vec_env(args.envs, args.config, task="balance")
    envs = VecNormalize(VecMonitor(raw), gamma=0.99)
    envs.seed(args.seed)
    model = PPO("MlpPolicy", envs, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.epochs,
                learning_rate=args.learning_rate, gamma=0.99, gae_lambda=args.gae_lambda,
                policy_kwargs={"log_std_init": args.log_std_init, "net_arch": [64, 64]}, seed=args.seed,
                device="cpu", verbose=args.verbose)
    return model, envs, raw


def exported(model, envs, raw):
    """The model's deterministic policy as a control.NetworkPolicy (envs/sb3.py)."""
    from spatialpend_cli.envs.sb3 import network_policy

    return network_policy(model, envs, raw.task, name="ppo_policy")


def main() -> None:
    args = arguments()
    from spatialpend_cli.control.network import policy_module_text

    model, envs, raw = ppo_model(args)
    began = time.perf_counter()
    model.learn(args.steps)
    seconds = time.perf_counter() - began
    policy = exported(model, envs, raw)
    result = evaluation(policy, raw.task)
    summary = (f"PPO, seed {args.seed}, {model.num_timesteps} steps in {seconds:.0f} s ({model.num_timesteps / seconds:.0f} "
               f"steps/s); balanced {result['balanced']} of {result['episodes']} evaluation episodes "
               f"({result['stabilised']} stabilised)")
    doc = POLICY_DOC.format(summary=summary, path=args.out.as_posix(), settings=task_settings(raw.task))
    args.out.write_text(policy_module_text(policy, "PPOPolicy", "ppo_policy", doc))
    print(summary)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
