"""Wall time of the rig sweeps (control_period, delay, quantisation; configs/sweeps/), each alone and together.

Target: the three together under 2 minutes on the 2-core machine. Every bisection round
(or the quantisation grid) is one batched simulate_groups call of all its candidates; the baseline
of the ratio is the same number of runs simulated one call per run, estimated from the time of a
one-run call of the sweep's first run measured in this process. Each sweep writes into a temporary folder.
Run: .venv/bin/python benchmarks/bench_rig_sweeps.py [--only delay ...] [--quick] [--keep DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from spatialpend_cli import sweeps
from spatialpend_cli.config import DEFAULT_SWEEPS_DIR
from spatialpend_cli.sim import simulate_groups
from spatialpend_cli.output import RunFolder

KINDS = ("control_period", "delay", "quantisation")
TARGET_S = 120.0


def one_run_seconds(kind: str, spec, base) -> float:
    """Seconds of a single-run simulate call of the sweep's kind of run (its first design, at its duration)."""
    from spatialpend_cli.sweeps.cases import build_config, run_settings

    config = build_config(base, run_settings(spec))
    start = time.perf_counter()
    simulate_groups([config], record=False)
    return time.perf_counter() - start


def time_sweep(kind: str, root: Path, quick: bool) -> tuple[float, int, float]:
    """(seconds, runs simulated, seconds of one run alone) for one shipped rig sweep."""
    path = DEFAULT_SWEEPS_DIR / f"{kind}.yaml"
    spec = sweeps.load_spec(path, kind)
    if quick:
        spec = type(spec).model_validate({**spec.model_dump(), **sweeps.quick_sweep_update(spec)})
    base = sweeps.load_base_config(path, spec)           # with the spec's config_overrides
    folder = RunFolder.create(root, kind, command=kind)
    runs: list[int] = []
    start = time.perf_counter()
    sweeps.run_sweep(spec, base, folder, progress=runs.append)
    seconds = time.perf_counter() - start
    return seconds, sum(runs), one_run_seconds(kind, spec, base)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=KINDS, default=list(KINDS))
    parser.add_argument("--quick", action="store_true", help="the --quick versions of the specs")
    parser.add_argument("--keep", type=Path, help="write the sweeps' run folders here instead of a temporary folder")
    args = parser.parse_args()
    total = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for kind in args.only:
            seconds, runs, single = time_sweep(kind, args.keep or Path(tmp), args.quick)
            total += seconds
            print(f"{kind:<15} {seconds:7.1f} s  ({runs} runs; one call per run would take ~{runs * single:.0f} s, "
                  f"{runs * single / seconds:.1f}x longer)", flush=True)
    verdict = "meets" if total < TARGET_S else "misses"
    print(f"{'all together':<15} {total:7.1f} s  ({verdict} the {TARGET_S:.0f} s target)", flush=True)


if __name__ == "__main__":
    main()
