"""Trials per minute of `spatialpend tune` for each built-in controller, and the share of time spent outside the
scorecard's simulations (Optuna's ask, sample and tell, the journal, the workers' start).

Each controller's study runs N trials of the default scorecard (configs/sweeps/benchmark.yaml, compiled engine)
on 1 and on 2 worker processes. The overhead is 1 - (seconds in the scorecard, summed over trials) / (workers x
the study's wall time); the target is at most 10 %. The baseline of the ratio is the same N designs (the first
study's trials) scored one after another without Optuna, measured in the same run (after one untimed scorecard;
a trial's scorecard costs what its design makes of it: a loop that diverges ends its runs early). Each worker
process loads the compiled kernel once, inside the study's wall time: that start is part of the overhead, as is
a worker left idle while the other finishes the last trial.
Run: .venv/bin/python benchmarks/bench_tune.py [--trials 10] [--controllers lqr lqg sosmc] [--workers 1 2] [--quick]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from spatialpend_cli import sweeps
from spatialpend_cli.config import DEFAULT_SWEEPS_DIR
from spatialpend_cli.control import CONTROLLERS
from spatialpend_cli.sweeps.tuning import space as tuning_space
from spatialpend_cli.sweeps.tuning import study
from spatialpend_cli.sweeps.tuning.scoring import Scorecard

SPEC = DEFAULT_SWEEPS_DIR / "benchmark.yaml"
OVERHEAD_TARGET = 0.10


def run_study(scorecard: Scorecard, trials: int, workers: int) -> tuple[float, float, list[dict[str, float]]]:
    """(wall seconds, seconds in the scorecard summed over trials, each finished trial's values) of one study."""
    space = CONTROLLERS[scorecard.controller].tunables
    with tempfile.TemporaryDirectory() as folder:
        journal = Path(folder) / study.JOURNAL
        study.prepare(journal, scorecard.controller, tuning_space.default_values(space, scorecard.base))
        plan = study.StudyPlan(str(journal), scorecard.controller, tuple(space), trials, None, 0, scorecard)
        start = time.perf_counter()
        study.optimise(plan, workers)
        wall = time.perf_counter() - start
        done = [t for t in study.trials_of(journal, scorecard.controller) if study.finished(t)]
    return wall, sum(t.user_attrs["scorecard_s"] for t in done), [dict(t.params) for t in done]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--controllers", nargs="+", default=["lqr", "lqg", "sosmc"])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--quick", action="store_true", help="the scorecard's --quick levels and seeds")
    args = parser.parse_args()
    spec = sweeps.load_spec(SPEC, "benchmark")
    if args.quick:
        spec = type(spec).model_validate({**spec.model_dump(), **sweeps.quick_sweep_update(spec)})
    base = sweeps.load_base_config(SPEC, spec, None, ["simulation.engine=compiled"])
    for controller in args.controllers:
        scorecard = Scorecard(spec, base, controller)
        scorecard.scores(base)             # untimed: the kernel's load and first call are in neither side
        studies = {workers: run_study(scorecard, args.trials, workers) for workers in args.workers}
        designs = next(iter(studies.values()))[2]
        start = time.perf_counter()
        for values in designs:             # the baseline: the first study's designs again, one process, no Optuna
            scorecard(values)
        plain = time.perf_counter() - start
        print(f"{controller:<6} baseline: the {len(designs)} designs' scorecards in {plain:6.1f} s "
              f"({60 * len(designs) / plain:5.1f} per minute, one process)", flush=True)
        for workers, (wall, inside, done) in studies.items():
            overhead = 1 - inside / (workers * wall)
            verdict = "meets" if overhead <= OVERHEAD_TARGET else "misses"
            print(f"{controller:<6} workers={workers}: {len(done)} trials in {wall:6.1f} s = {60 * len(done) / wall:5.1f} "
                  f"trials per minute ({wall / plain:.2f} x the baseline's time); outside the scorecard {overhead:5.1%} "
                  f"({verdict} the {OVERHEAD_TARGET:.0%} target)", flush=True)


if __name__ == "__main__":
    main()
