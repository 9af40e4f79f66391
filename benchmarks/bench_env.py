"""Environment steps per second of the rig's Gymnasium envs, against the envs a user would otherwise batch.

At 1, 64 and 1024 environments, each stepped with small random actions (autoresets included):
- ours: the native vector env (spatialpend/SpatialPendulum-v0 by vector_entry_point), one
  batched call per step, at the env's default 1 kHz control (ten RK4 steps of 0.1 ms per step);
- Gymnasium's SyncVectorEnv over our single env (one Python env per sub-environment);
- Gymnasium's SyncVectorEnv over MuJoCo's InvertedDoublePendulum-v5 (skipped with the reason where
  MuJoCo or gymnasium[mujoco] is missing).
Each figure is the best of `--repeats` timings of at least `--seconds` each (at least two vector
steps); the ratios are of figures measured in this run. Targets at 1024 environments: ours at
least 20x the SyncVectorEnv of our env, and above MuJoCo's.

    python benchmarks/bench_env.py [--seconds 1.0] [--repeats 2] [--envs 1,64,1024]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402

from spatialpend_cli.sim import compiled_engine  # noqa: E402
from spatialpend_cli.envs import ENV_ID  # noqa: E402
from spatialpend_cli.envs.single import SpatialPendulumEnv  # noqa: E402


def steps_per_second(envs, seconds: float, repeats: int) -> float:
    """Environment steps per second (sub-environment steps) of a vector env under small random actions."""
    rng = np.random.default_rng(0)
    high = np.asarray(envs.single_action_space.high, dtype=float)
    actions = [rng.uniform(-0.05, 0.05, envs.action_space.shape) * high for _ in range(16)]
    envs.reset(seed=0)
    envs.step(actions[0])                    # first call outside the timing
    best = 0.0
    for _ in range(repeats):
        steps, start = 0, time.perf_counter()
        while steps < 2 or time.perf_counter() - start < seconds:
            envs.step(actions[steps % len(actions)])
            steps += 1
        best = max(best, steps * envs.num_envs / (time.perf_counter() - start))
    envs.close()
    return best


def mujoco_envs(n: int):
    try:
        return gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("InvertedDoublePendulum-v5")] * n), ""
    except (gymnasium.error.DependencyNotInstalled, ImportError) as exc:
        return None, f"skipped: {exc}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--envs", default="1,64,1024")
    args = parser.parse_args()
    compiled_engine.load_kernel()
    print(f"environment steps per second (best of {args.repeats} x >= {args.seconds:g} s; {compiled_engine.threads()} engine "
          "threads); ours at 1 kHz control, 10 RK4 steps of 0.1 ms per environment step")
    print(f"{'envs':>6} {'ours (vector)':>14} {'Sync(ours)':>12} {'Sync(MuJoCo IDP)':>17} {'ours/Sync':>10} {'ours/MuJoCo':>12}")
    for n in (int(v) for v in args.envs.split(",")):
        ours = steps_per_second(gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point"),
                                args.seconds, args.repeats)
        sync = steps_per_second(gymnasium.vector.SyncVectorEnv([SpatialPendulumEnv] * n), args.seconds, args.repeats)
        mujoco, why = mujoco_envs(n)
        anchor = steps_per_second(mujoco, args.seconds, args.repeats) if mujoco is not None else np.nan
        print(f"{n:>6} {ours:>14.0f} {sync:>12.0f} {anchor:>17.0f} {ours / sync:>10.1f} {ours / anchor:>12.2f} {why}")


if __name__ == "__main__":
    main()
