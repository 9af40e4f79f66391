"""Wall time of the quick scorecard with a policy given as weights beside LQR, against LQR beside LQG, in one run:
`spatialpend benchmark --quick --controllers lqr,<policy>` over `--controllers lqr,lqg` (target, issue #30: at
most 1.5x, the policy running compiled like the built-in laws).

The policy is --policy FILE:Class (a module examples/train_ppo.py writes), else a network of a PPO policy's
shape written here: 8 -> 64 -> 64 -> 2, tanh hidden layers, observation normalisation and clipped actions,
that carries the discrete LQR in the linear range of two of its units (so it balances like LQR and its runs are as
long as LQR's: a policy that falls at once would make the scorecard look cheap). Both commands run at the balance
task's control period and actuator bounds (envs/task.py), alternated --repeats times after a first run of each
(the compiling and the disk cache outside the timing); the best of each is compared.

    python benchmarks/bench_policy.py [--policy ppo_policy.py:PPOPolicy] [--repeats 2]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from spatialpend_cli import config, sim
from spatialpend_cli.cli import app
from spatialpend_cli.control import NetworkPolicy, build_controller
from spatialpend_cli.control.network import policy_module_text
from spatialpend_cli.model import dynamics

SETTINGS = ["simulation.control_period_s=0.01", "simulation.tau2_max_Nm=1.0", "simulation.f5_max_N=10.0",
            "lqr.design=discrete"]


def lqr_shaped_network(hidden: int = 64, seed: int = 0) -> NetworkPolicy:
    cfg = config.load_config(config.DEFAULT_CONFIG, SETTINGS)
    rng = np.random.default_rng(seed)
    K = build_controller("lqr", cfg).K_r
    x_e = dynamics.equilibrium_state(cfg.equilibrium_q())
    std, bound = np.array([0.2, 0.05, 0.05, 0.05, 0.5, 0.2, 0.5, 0.5]), np.array([1.0, 10.0])
    first = np.vstack([-K * std / bound[:, None], rng.normal(0.0, 0.3, (hidden - 2, 8))])
    second = np.vstack([np.eye(2, hidden), rng.normal(0.0, 0.1, (hidden - 2, hidden))])
    last = np.hstack([np.eye(2), rng.normal(0.0, 1e-3, (2, hidden - 2))])
    return NetworkPolicy([{"weight": first, "bias": np.zeros(hidden), "activation": "tanh"},
                          {"weight": second, "bias": np.zeros(hidden), "activation": "identity"},
                          {"weight": last, "bias": np.zeros(2), "activation": "identity"}],
                         observation_mean=x_e, observation_std=std, observation_clip=10.0,
                         action_low=-1.0, action_high=1.0, action_scale=bound)


def run(controllers: str) -> tuple[float, str, int]:
    """Seconds, output and the run-steps the engines took (sim.steps_taken) of one quick scorecard."""
    args = ["benchmark", "--quick", "--controllers", controllers, *[a for s in SETTINGS for a in ("--set", s)]]
    steps, start = sim.steps_taken(), time.perf_counter()
    result = CliRunner().invoke(app, args)
    seconds, steps = time.perf_counter() - start, sim.steps_taken() - steps
    if result.exit_code != 0:
        raise SystemExit(f"spatialpend {' '.join(args)} failed:\n{result.output}")
    return seconds, result.output, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=None)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        policy = args.policy
        if policy is None:
            path = Path(folder) / "lqr_shaped_policy.py"
            path.write_text(policy_module_text(lqr_shaped_network(), "LqrShapedPolicy", "lqr_shaped_policy",
                                               "A network of a PPO policy's shape carrying the discrete LQR."))
            policy = f"{path}:LqrShapedPolicy"
        pairs = {"lqr,lqg": "lqr,lqg", "lqr,<policy>": f"lqr,{policy}"}
        best, steps = {}, {}
        for name, controllers in pairs.items():             # first runs: compiling, caches
            _, output, _ = run(controllers)
            print(f"{name}: {output.strip().splitlines()[-1] if 'numpy engine' not in output else output}")
        for _ in range(args.repeats):
            for name, controllers in pairs.items():
                seconds, _, steps[name] = run(controllers)
                best[name] = min(best.get(name, np.inf), seconds)
    print(f"benchmark --quick, best of {args.repeats}: lqr,lqg {best['lqr,lqg']:.1f} s, lqr,<policy> "
          f"{best['lqr,<policy>']:.1f} s: ratio {best['lqr,<policy>'] / best['lqr,lqg']:.2f} (target <= 1.5); "
          f"load {os.getloadavg()[0]:.1f}")
    print("per million run-steps (the controllers' runs last differently long): " + ", ".join(
        f"{name} {best[name] / steps[name] * 1e6:.2f} s ({steps[name]} steps)" for name in best))


if __name__ == "__main__":
    main()
