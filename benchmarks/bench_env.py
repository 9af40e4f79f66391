"""Environment steps per second of the rig's Gymnasium envs, against the envs a user would otherwise batch.

At 1, 64 and 1024 environments, each stepped with small random actions (autoresets included):
- ours: the native vector env (spatialpend/SpatialPendulum-v0 by vector_entry_point), one
  batched call per step, at the env's default 1 kHz control (ten RK4 steps of 0.1 ms per step);
- Gymnasium's SyncVectorEnv over our single env (one Python env per sub-environment);
- Gymnasium's SyncVectorEnv over MuJoCo's InvertedDoublePendulum-v5 (skipped with the reason where
  MuJoCo or gymnasium[mujoco] is missing).
Each figure is the best of `--repeats` timings of at least `--seconds` each (at least two vector
steps); the ratios are of figures measured in this run. Beside them, the compiled kernel's time for
the same plant steps: the same runs (the env's config and start, the `none` loop) integrated by
sim.simulate in one call over as many control periods under held commands, per period; "env/kernel"
is the native vector env's time per step over it (the env's overhead: checks, observation, reward,
bookkeeping, the Stepper's per-period call), and "single/kernel" the single env's. A single env steps
one period per kernel call, and a call has a cost of its own (numba unboxing the run's some 30 arrays):
"single/calls" is its step over the time of those calls themselves (each timed as the env makes it),
what the env adds to them. Last, the time of a rendered frame (render_mode="rgb_array", the kept
figure).

Targets (issue #30) at 1024 environments: env/kernel <= 1.3 and ours >= 15x MuJoCo's; the single env's
step <= 2x its kernel time (single/calls); a frame <= 30 ms.

    python benchmarks/bench_env.py [--seconds 1.0] [--repeats 2] [--envs 1,64,1024] [--frames 30]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402

from spatialpend_cli import sim  # noqa: E402
from spatialpend_cli.sim import compiled_engine  # noqa: E402
from spatialpend_cli.envs import ENV_ID  # noqa: E402
from spatialpend_cli.envs.single import SpatialPendulumEnv  # noqa: E402
from spatialpend_cli.control import ZeroInput  # noqa: E402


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


def kernel_seconds_per_period(n: int, seconds: float, repeats: int, periods: int = 200) -> float:
    """The compiled kernel's time per control period of n runs of the env's task (its plant, rig, config's
    start and control period, the `none` loop the env steps) integrated in one sim.simulate call under held small commands (best of repeats)."""
    task = SpatialPendulumEnv().task
    rng = np.random.default_rng(0)
    dist = sim.disturbances_from_configs([task.config] * n, np.asarray(task.config.equilibrium_q()))
    settings = dataclasses.replace(task.settings, n_steps=periods * task.settings.control_steps)
    plan = sim.Plan.single(ZeroInput(), task.plant({}), settings, dist)
    commands = rng.uniform(-0.05, 0.05, (n, periods, 2)) * task.action_bound
    sim.simulate(plan, record=False, commands=commands)                   # first call outside the timing
    best = np.inf
    for _ in range(repeats):
        calls, start = 0, time.perf_counter()
        while calls < 1 or time.perf_counter() - start < seconds:
            sim.simulate(plan, record=False, commands=commands)
            calls += 1
        best = min(best, (time.perf_counter() - start) / (calls * periods))
    return best


def single_step_seconds(seconds: float, repeats: int, kernel_timer: bool = False) -> float:
    """The single env's time per step under small random actions (resets outside the timing); with
    kernel_timer, the time its kernel calls took per step instead (each call of the compiled kernel that the
    env's Stepper makes, timed on its own)."""
    env = SpatialPendulumEnv()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, (16, 2)) * env.task.action_bound
    in_kernel = [0.0]
    if kernel_timer:
        env.reset(seed=0)
        for action in actions[:3]:                # the Stepper's FastCall finds the kernel's machine code
            env.step(action)
        fast = env.unwrapped._batch._stepper._kernel
        kernel = fast.call

        def timed_kernel(*args):
            start = time.perf_counter()
            taken = kernel(*args)
            in_kernel[0] += time.perf_counter() - start
            return taken

        fast.call = timed_kernel
    best = np.inf
    for _ in range(repeats):
        env.reset(seed=0)
        steps, spent, in_kernel[0] = 0, 0.0, 0.0
        while steps < 2 or spent < seconds:
            start = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(actions[steps % 16])
            spent += time.perf_counter() - start
            steps += 1
            if terminated or truncated:
                env.reset()
        best = min(best, (in_kernel[0] if kernel_timer else spent) / steps)
    return best


def frame_seconds(frames: int) -> float:
    """Mean time of a rendered frame over an episode's first `frames` steps (the first frame, which builds the
    figure, outside)."""
    env = SpatialPendulumEnv(render_mode="rgb_array", task="balance")
    env.reset(seed=0)
    env.render()
    spent = 0.0
    for _ in range(frames):
        env.step(np.zeros(2, dtype=np.float32))
        start = time.perf_counter()
        env.render()
        spent += time.perf_counter() - start
    env.close()
    return spent / frames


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
    parser.add_argument("--frames", type=int, default=30)
    args = parser.parse_args()
    compiled_engine.load_kernel()
    print(f"environment steps per second (best of {args.repeats} x >= {args.seconds:g} s; {compiled_engine.threads()} engine "
          f"threads; load {os.getloadavg()[0]:.1f}); ours at 1 kHz control, 10 RK4 steps of 0.1 ms per environment step")
    print(f"{'envs':>6} {'ours (vector)':>14} {'Sync(ours)':>12} {'Sync(MuJoCo IDP)':>17} {'ours/Sync':>10} {'ours/MuJoCo':>12} "
          f"{'step us':>9} {'kernel us':>10} {'env/kernel':>11}")
    for n in (int(v) for v in args.envs.split(",")):
        ours = steps_per_second(gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point"),
                                args.seconds, args.repeats)
        kernel = kernel_seconds_per_period(n, args.seconds, args.repeats)
        sync = steps_per_second(gymnasium.vector.SyncVectorEnv([SpatialPendulumEnv] * n), args.seconds, args.repeats)
        mujoco, why = mujoco_envs(n)
        anchor = steps_per_second(mujoco, args.seconds, args.repeats) if mujoco is not None else np.nan
        step = n / ours
        print(f"{n:>6} {ours:>14.0f} {sync:>12.0f} {anchor:>17.0f} {ours / sync:>10.1f} {ours / anchor:>12.2f} "
              f"{step * 1e6:>9.0f} {kernel * 1e6:>10.0f} {step / kernel:>11.2f} {why}")
    single, calls = single_step_seconds(args.seconds, args.repeats), single_step_seconds(args.seconds, args.repeats, True)
    kernel = kernel_seconds_per_period(1, args.seconds, args.repeats)
    print(f"single env: {single * 1e6:.1f} us a step; its kernel calls {calls * 1e6:.1f} us a step: single/calls "
          f"{single / calls:.2f} (target <= 2); the kernel's period in one long call {kernel * 1e6:.1f} us: "
          f"single/kernel {single / kernel:.2f}")
    print(f"render: {frame_seconds(args.frames) * 1e3:.1f} ms a frame (target <= 30); load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
