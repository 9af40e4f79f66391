"""PPO on the balance task (examples/train_ppo.py, its defaults) for several seeds: how many environment steps
each needs until its deterministic policy balances every one of the 36 evaluation episodes (the 6 x 6 grid of
initial tilts over +-3 deg, the scorecard's four corners included) on the compiled engine, with the wall time and
the training's steps per second.

The policy is exported and evaluated every --every steps (a rollout's multiple: the evaluation runs between PPO's
updates and costs no training steps); a seed stops at its first policy that balances all 36, or at --steps.
Target (issue #30): all 36 for at least 4 of 5 seeds within 300k steps. Not a test: five seeds took 117 s as two
processes on a quiet 2-core machine (each seed 26-44 s of training, 49k-82k steps: docs/gymnasium.md).

    python benchmarks/bench_train.py [--seeds 0,1,2,3,4] [--steps 300000] [--every 16384] [--workers 1]
"""
from __future__ import annotations

import argparse
import os
import runpy
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "train_ppo.py"


def train_seed(seed: int, steps: int, every: int) -> dict:
    """One seed's training: the evaluations along the way and the time spent training (evaluations excluded)."""
    from stable_baselines3.common.callbacks import BaseCallback

    example = runpy.run_path(str(EXAMPLE))
    args = example["arguments"]([f"--seed={seed}", f"--steps={steps}"])
    model, envs, raw = example["ppo_model"](args)
    history, clock = [], {"training": 0.0, "since": time.perf_counter()}

    class Evaluate(BaseCallback):
        """Between PPO's updates, every `every` steps: evaluate; stop once all episodes are balanced."""

        solved = False

        def _on_rollout_start(self) -> None:
            done = self.model.num_timesteps
            if done and done // every > len(history):
                clock["training"] += time.perf_counter() - clock["since"]
                result = example["evaluation"](example["exported"](self.model, envs, raw), raw.task)
                history.append((done, result["balanced"]))
                self.solved = result["balanced"] == result["episodes"]
                clock["since"] = time.perf_counter()

        def _on_step(self) -> bool:
            return not self.solved

    model.learn(steps, callback=Evaluate())
    clock["training"] += time.perf_counter() - clock["since"]
    final = example["evaluation"](example["exported"](model, envs, raw), raw.task)
    stopped = bool(history) and history[-1][1] == final["episodes"]   # in the rollout after it: the same policy
    if not stopped and (not history or history[-1][0] != model.num_timesteps):
        history.append((model.num_timesteps, final["balanced"]))
    solved = next((n for n, balanced in history if balanced == final["episodes"]), None)
    return {"seed": seed, "steps": model.num_timesteps, "seconds": clock["training"], "solved_at": solved,
            "history": history, "episodes": final["episodes"]}


def row(r: dict) -> str:
    along = ", ".join(f"{n // 1000}k:{b}" for n, b in r["history"])
    solved = "-" if r["solved_at"] is None else f"{r['solved_at']}"
    return f"{r['seed']:>4} {r['steps']:>8} {solved:>10} {r['seconds']:>8.0f} {r['steps'] / r['seconds']:>8.0f}  {along}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--every", type=int, default=16_384, help="steps between evaluations (8 envs x 256 x 8)")
    parser.add_argument("--workers", type=int, default=1, help="seeds trained at once (processes)")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"PPO on the balance task, {len(seeds)} seeds, <= {args.steps} steps each, evaluated every {args.every} "
          f"steps on 36 episodes; {args.workers} seed(s) at once; load before: {os.getloadavg()[0]:.1f}")
    began = time.perf_counter()
    print(f"{'seed':>4} {'steps':>8} {'all 36 at':>10} {'train s':>8} {'steps/s':>8}  balanced along the way", flush=True)
    if args.workers > 1:
        from joblib import Parallel, delayed

        results = Parallel(n_jobs=args.workers)(delayed(train_seed)(s, args.steps, args.every) for s in seeds)
        for r in results:
            print(row(r))
    else:
        results = []
        for seed in seeds:                     # each seed's line as it ends: a run of five takes a while
            results.append(train_seed(seed, args.steps, args.every))
            print(row(results[-1]), flush=True)
    good = sum(r["solved_at"] is not None for r in results)
    print(f"{good} of {len(results)} seeds balanced all 36 episodes within {args.steps} steps (target: 4 of 5); "
          f"wall {time.perf_counter() - began:.0f} s; load after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
