"""Wall time of the robustness scorecard (`spatialpend benchmark`): --quick, the default scorecard and
a 1000-draw Monte Carlo at one spread, for three controllers, with 1 and 2 workers.

Targets (configs/sweeps/benchmark.yaml, lqr + lqg + sosmc on the 2-core machine): the default scorecard
under 120 s, --monte-carlo 1000 at one spread under 60 s, --quick under 20 s. The baseline of the
ratio is the same study with 1 worker, measured in the same run.
Run: .venv/bin/python benchmarks/bench_benchmark.py [--workers 1 2] [--only quick scorecard monte_carlo]
"""

from __future__ import annotations

import argparse
import time

from spatialpend_cli import sweeps
from spatialpend_cli.config import DEFAULT_SWEEPS_DIR
from spatialpend_cli.sweeps import ChunkRunner, benchmark

SPEC = DEFAULT_SWEEPS_DIR / "benchmark.yaml"
TARGETS_S = {"quick": 20.0, "scorecard": 120.0, "monte_carlo": 60.0}


def study_spec(study: str) -> benchmark.BenchmarkSpec:
    spec = sweeps.load_spec(SPEC, "benchmark")
    if study == "quick":
        return benchmark.quick_spec(spec)
    if study == "monte_carlo":
        return benchmark.with_options(spec, monte_carlo_runs=1000, spreads=[0.2])
    return spec


def time_study(study: str, workers: int) -> tuple[float, int, dict]:
    """Seconds, runs simulated and the overall scores (or success rates) of one study."""
    spec = study_spec(study)
    base = sweeps.load_base_config(SPEC, spec)
    runs = []
    start = time.perf_counter()
    output = benchmark.run_benchmark(spec, base, ChunkRunner(workers=workers, progress=runs.append))
    seconds = time.perf_counter() - start
    table = output.figures["monte_carlo" if study == "monte_carlo" else "scorecard"].data
    column = "success_rate" if study == "monte_carlo" else "overall"
    return seconds, sum(runs), dict(zip(table.controller, table[column].round(3)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--only", nargs="+", choices=list(TARGETS_S), default=list(TARGETS_S))
    args = parser.parse_args()
    times: dict[tuple[str, int], float] = {}
    for study in args.only:
        for workers in args.workers:
            seconds, runs, scores = time_study(study, workers)
            times[study, workers] = seconds
            verdict = "meets" if seconds < TARGETS_S[study] else "misses"
            print(f"{study:<12} workers={workers}: {seconds:7.1f} s  ({runs} runs; {verdict} the "
                  f"{TARGETS_S[study]:.0f} s target)  {scores}", flush=True)
        for workers in args.workers:
            if workers != 1 and (study, 1) in times:
                print(f"{study:<12} speed-up with {workers} workers over 1: "
                      f"{times[study, 1] / times[study, workers]:.2f}x", flush=True)


if __name__ == "__main__":
    main()
