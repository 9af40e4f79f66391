"""Benchmark of `spatialpend report`: per-stage wall time of a cold report and of a warm (reused) one.

Targets: the quick report under 20 s and the full reproduction under 60 s on the 2-core
machine, with the simulation kernel already compiled (`spatialpend` compiles it once per install
and says so); a second report with nothing changed in seconds. The baseline ratio printed is
cold / warm: what reuse by content hash saves.

    python benchmarks/bench_report.py            # quick, then full (about 1.5 minutes)
    python benchmarks/bench_report.py --quick    # quick only
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

os.environ.setdefault("MPLBACKEND", "Agg")

from spatialpend_cli.config import DEFAULT_CONFIG, load_config  # noqa: E402
from spatialpend_cli.cost import report_cost  # noqa: E402
from spatialpend_cli.engine import usable_cpus  # noqa: E402
from spatialpend_cli.report import quick_overrides, report_stages, run_report  # noqa: E402
from spatialpend_cli.results import RunFolder  # noqa: E402

TARGET_S = {True: 20.0, False: 60.0}


def timed_report(quick: bool, root: str, workers: int) -> tuple[float, float, list, float, int]:
    """(cold seconds, warm seconds, cold records, estimated and measured run-steps of the cold report) of
    two reports into one fresh folder."""
    cfg = load_config(DEFAULT_CONFIG)
    if quick:
        cfg = load_config(DEFAULT_CONFIG, quick_overrides(cfg))
    folder = RunFolder.create(root, "quick" if quick else "full", command="report")
    estimate = report_cost(cfg, report_stages(), quick).run_steps
    started = time.perf_counter()
    cold = run_report(cfg, folder, quick=quick, workers=workers)
    cold_s = time.perf_counter() - started
    measured = sum(json.loads(m.read_text())["run_steps"] for m in folder.work.glob(".cache/sweep_*.json"))
    started = time.perf_counter()
    run_report(cfg, folder, quick=quick, workers=workers)
    return cold_s, time.perf_counter() - started, cold.records, estimate, measured


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="benchmark the quick report only")
    parser.add_argument("--workers", type=int, default=usable_cpus(),
                        help="processes the stages run on (default: one per CPU, as `spatialpend report`)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        for quick in (True,) if args.quick else (True, False):
            label = "quick" if quick else "full"
            cold, warm, records, estimate, measured = timed_report(quick, root, args.workers)
            print(f"\n{label} report, {args.workers} worker(s), cold run by stage:")
            for r in records:
                print(f"  {r.name:<20} {r.status:<7} {r.seconds:8.1f} s" + (f"  {r.error}" if r.error else ""))
            verdict = "meets" if cold <= TARGET_S[quick] else "MISSES"
            print(f"{label}: cold {cold:.1f} s ({verdict} the {TARGET_S[quick]:.0f} s target), warm {warm:.2f} s, "
                  f"cold / warm = {cold / warm:.0f}")
            print(f"{label}: cost estimate {estimate:.3g} run-steps, the kernel took {measured:.3g} in the sweep stages "
                  f"(estimate / measured = {estimate / measured:.2f})")


if __name__ == "__main__":
    main()
