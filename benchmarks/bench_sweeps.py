"""Wall time of every default sweep (configs/sweeps/*.yaml), alone and all together, with 1 and 2 workers.

Target: all default sweeps together under 5 minutes on the 2-core machine. The baseline
of the ratio is the same sweeps with 1 worker. Each run writes into a temporary folder.
Run: .venv/bin/python benchmarks/bench_sweeps.py [--workers 1 2] [--only impulse noise ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from spatialpend_cli import sweeps
from spatialpend_cli.config import DEFAULT_SWEEPS_DIR
from spatialpend_cli.output import RunFolder

SPECS = DEFAULT_SWEEPS_DIR
TARGET_S = 300.0


def time_sweep(kind: str, workers: int, root: Path) -> tuple[float, int]:
    """Seconds for one default sweep and the number of runs it simulated."""
    path = SPECS / f"{kind}.yaml"
    spec = sweeps.load_spec(path, kind)
    base = sweeps.load_base_config(path, spec)
    folder = RunFolder.create(root, f"{kind}-{workers}", command=kind)
    runs = []
    start = time.perf_counter()
    sweeps.run_sweep(spec, base, folder, workers=workers, progress=runs.append)
    return time.perf_counter() - start, sum(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--only", nargs="+", choices=list(sweeps.SWEEPS), default=list(sweeps.SWEEPS))
    args = parser.parse_args()
    totals = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in args.workers:
            total = 0.0
            for kind in args.only:
                seconds, runs = time_sweep(kind, workers, Path(tmp))
                total += seconds
                print(f"{kind:<14} workers={workers}: {seconds:7.1f} s  ({runs} runs)", flush=True)
            totals[workers] = total
            verdict = "meets" if total < TARGET_S else "misses"
            print(f"{'all together':<14} workers={workers}: {total:7.1f} s  ({verdict} the {TARGET_S:.0f} s target)",
                  flush=True)
    if 1 in totals:
        for workers, total in totals.items():
            if workers != 1:
                print(f"speed-up with {workers} workers over 1: {totals[1] / total:.2f}x")


if __name__ == "__main__":
    main()
