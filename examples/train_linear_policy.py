"""Train a linear policy u = -K (obs - x_e) for the rig from scratch with CMA-ES, on the vector env.

Every generation evaluates the whole CMA-ES population in one vector env: sub-environment
4 c + e runs candidate c on episode e, the scorecard's task from the four corners of the tilt
(alpha_0, beta_0 = +-3 deg), the same episodes for every candidate and generation, so the fitness
is deterministic; the scorecard then judges the policy on plants, sensors and pushes it never saw. A candidate's fitness is its mean return (envs/task.py:
the LQR's quadratic cost, and a penalty per second an episode falls short). The gains are searched
in units that make every entry of order one: K_ij = theta_ij * bound_i / scale_j, with bound the
action bound and scale a typical magnitude of observation j (OBSERVATION_SCALE); theta starts at 0, or at the gains of --start.

Writes the best gains as a policy module (a one-layer control.NetworkPolicy, so it runs compiled) to --out, to be scored
on the robustness scorecard beside the built-in controllers (docs/gymnasium.md).

    pip install 'spatialpend[gymnasium,train]'
    python examples/train_linear_policy.py [--duration 3] [--generations 120] [--popsize 16] [--tilt 3]
                                           [--sigma 0.1] [--start policy.py] [--out trained_policy.py]
"""
from __future__ import annotations

import argparse
import runpy
import time
from pathlib import Path

import cma
import gymnasium
import numpy as np

from spatialpend_cli.control.network import Layer, NetworkPolicy, policy_module_text
from spatialpend_cli.envs import ENV_ID

# typical magnitudes of [theta2, s5, alpha, beta] (rad, m) and their rates (rad/s, m/s) in a recovery (the crank
# and slider wander far more than the pendulum tilts)
OBSERVATION_SCALE = np.array([0.5, 0.1, 0.05, 0.05, 0.5, 0.1, 0.5, 0.5])

DOC = """A linear policy u = -K (obs - x_e) trained by examples/train_linear_policy.py ({summary}).

Score it beside the built-in controllers, at the period and actuator bounds it was trained with (LQR
designed for that period):
    spatialpend benchmark --quick --controllers lqr,{path}:TrainedLinearPolicy \\
        --set simulation.control_period_s={period!r} --set lqr.design=discrete \\
        --set simulation.tau2_max_Nm={bound[0]!r} --set simulation.f5_max_N={bound[1]!r}
"""


def linear_policy(gains: np.ndarray, x_e: np.ndarray) -> NetworkPolicy:
    """u = -K (obs - x_e) as a one-layer network (observation_mean x_e), so it runs compiled."""
    return NetworkPolicy([Layer(-gains, np.zeros(len(gains)), "identity")], observation_mean=x_e)


def mean_returns(envs, gains: np.ndarray, tilts: np.ndarray, x_e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean return, fraction of episodes survived) per candidate, gains (candidates, 2, 8), each on
    the episodes starting at `tilts` (episodes, 2) [alpha_0, beta_0] in deg."""
    n, episodes = envs.num_envs, len(tilts)
    per_env = np.repeat(gains, episodes, axis=0)                   # (n, 2, 8)
    obs, _ = envs.reset(seed=0)
    for e, (alpha0, beta0) in enumerate(tilts):                    # episode e of every candidate
        mask = np.arange(n) % episodes == e
        obs, _ = envs.reset(options={"alpha0_deg": alpha0, "beta0_deg": beta0, "reset_mask": mask})
    returns, running, survived = np.zeros(n), np.ones(n, dtype=bool), np.ones(n, dtype=bool)
    while running.any():
        actions = -np.einsum("nij,nj->ni", per_env, obs - x_e)
        actions = np.where(running[:, None], actions, 0.0)       # the ended ones are being reset: ignored
        obs, reward, terminated, truncated, _ = envs.step(actions)
        returns += np.where(running, reward, 0.0)
        survived &= ~(running & terminated)
        running &= ~(terminated | truncated)
    return returns.reshape(-1, episodes).mean(axis=1), survived.reshape(-1, episodes).mean(axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=None, help="config file (default: the package's default.yaml)")
    parser.add_argument("--duration", type=float, default=3.0,
                        help="episode length, s (default: the scorecard's 3 s hold; a policy trained on shorter "
                             "episodes may drift away after them)")
    parser.add_argument("--generations", type=int, default=120)
    parser.add_argument("--popsize", type=int, default=16)
    parser.add_argument("--tilt", type=float, default=3.0,
                        help="the episodes start at alpha_0, beta_0 = +-tilt deg, the four corners (default: the "
                             "scorecard's 3 deg on both)")
    parser.add_argument("--sigma", type=float, default=0.1, help="CMA-ES initial step in the scaled gains")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--start", type=Path, default=None,
                        help="a policy module this script wrote: continue from its gains instead of zero")
    parser.add_argument("--out", type=Path, default=Path("trained_policy.py"))
    args = parser.parse_args()

    tilts = args.tilt * np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    envs = gymnasium.make_vec(ENV_ID, num_envs=args.popsize * len(tilts), vectorization_mode="vector_entry_point",
                              config=args.config, overrides=[f"simulation.duration_s={args.duration}"])
    task = envs.unwrapped.task
    scale = task.action_bound[:, None] / OBSERVATION_SCALE[None, :]     # (2, 8)
    start_gains = (np.zeros(scale.shape) if args.start is None else
                   -np.array(runpy.run_path(str(args.start))["POLICY"]["layers"][0]["weight"]))
    es = cma.CMAEvolutionStrategy((start_gains / scale).ravel(), args.sigma,
                                  {"popsize": args.popsize, "seed": args.seed, "verbose": -9})
    began = time.perf_counter()
    best = (-np.inf, None, 0.0)
    for generation in range(args.generations):
        thetas = np.array(es.ask())
        fitness, survived = mean_returns(envs, thetas.reshape(-1, 2, 8) * scale, tilts, task.x_e)
        es.tell(list(thetas), list(-fitness))
        i = int(np.argmax(fitness))
        if fitness[i] > best[0]:
            best = (fitness[i], thetas[i].reshape(2, 8) * scale, survived[i])
        print(f"generation {generation + 1:3d}: best return {fitness[i]:+.4f} (episodes survived {survived[i]:.0%}), "
              f"mean {fitness.mean():+.4f}, {time.perf_counter() - began:6.1f} s")
    elapsed = time.perf_counter() - began
    steps = args.generations * envs.num_envs * task.max_episode_steps
    summary = (f"{args.generations} generations of {args.popsize} x {len(tilts)} episodes, {elapsed:.0f} s, "
               f"best mean return {best[0]:+.4f}, episodes survived {best[2]:.0%}")
    doc = DOC.format(summary=summary, path=args.out.as_posix(), period=task.period, bound=task.action_bound.tolist())
    args.out.write_text(policy_module_text(linear_policy(best[1], task.x_e), "TrainedLinearPolicy", "trained_linear", doc))
    print(f"{summary}; at most {steps:.3g} environment steps")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
