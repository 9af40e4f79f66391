"""Benchmark of `spatialpend report`: per-stage wall time of a cold report and of a warm (reused) one.

Targets: the quick report under 20 s and the full reproduction under 60 s on the 2-core
machine, with the simulation kernel already compiled (`spatialpend` compiles it once per install
and says so); a second report with nothing changed in seconds. The baseline ratio printed is
cold / warm: what reuse by content hash saves. Beside each stage, the cost model's estimate of its
run-steps over those it took (cost.stage_costs; the report's total must be within a factor of 2).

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
from spatialpend_cli.cost import stage_costs  # noqa: E402
from spatialpend_cli.sim.compiled_engine import usable_cpus  # noqa: E402
from spatialpend_cli.output import RunFolder  # noqa: E402
from spatialpend_cli.report import quick_overrides, report_stages, run_report  # noqa: E402

TARGET_S = {True: 20.0, False: 60.0}


def timed_report(quick: bool, root: str, workers: int) -> tuple[float, float, list, dict, dict]:
    """(cold seconds, warm seconds, cold records, estimated and measured run-steps of each stage of the cold
    report) of two reports into one fresh folder."""
    cfg = load_config(DEFAULT_CONFIG)
    if quick:
        cfg = load_config(DEFAULT_CONFIG, quick_overrides(cfg))
    folder = RunFolder.create(root, "quick" if quick else "full", command="report")
    estimates = {name: c.run_steps for name, c in stage_costs(cfg, report_stages(), quick).items()}
    started = time.perf_counter()
    cold = run_report(cfg, folder, quick=quick, workers=workers)
    cold_s = time.perf_counter() - started
    measured = {m.stem: json.loads(m.read_text()).get("run_steps", 0) for m in folder.work.glob(".cache/*.json")}
    started = time.perf_counter()
    run_report(cfg, folder, quick=quick, workers=workers)
    return cold_s, time.perf_counter() - started, cold.records, estimates, measured


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="benchmark the quick report only")
    parser.add_argument("--workers", type=int, default=usable_cpus(),
                        help="processes the stages run on (default: one per CPU, as `spatialpend report`)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        for quick in (True,) if args.quick else (True, False):
            label = "quick" if quick else "full"
            cold, warm, records, estimates, measured = timed_report(quick, root, args.workers)
            print(f"\n{label} report, {args.workers} worker(s), cold run by stage (run-steps: estimated / taken):")
            for r in records:
                steps = measured.get(r.name, 0)
                ratio = f"{estimates.get(r.name, 0.0):10.3g} / {steps:<10.3g} = {estimates[r.name] / steps:5.2f}" \
                    if steps and r.name in estimates else f"{estimates.get(r.name, 0.0):10.3g} / {steps:<10.3g}"
                print(f"  {r.name:<31} {r.status:<7} {r.seconds:8.1f} s  {ratio}" + (f"  {r.error}" if r.error else ""))
            verdict = "meets" if cold <= TARGET_S[quick] else "MISSES"
            print(f"{label}: cold {cold:.1f} s ({verdict} the {TARGET_S[quick]:.0f} s target), warm {warm:.2f} s, "
                  f"cold / warm = {cold / warm:.0f}")
            estimate, taken = sum(estimates.values()), sum(measured.values())
            print(f"{label}: cost estimate {estimate:.3g} run-steps, the engines took {taken:.3g} "
                  f"(estimate / measured = {estimate / taken:.2f})")


if __name__ == "__main__":
    main()
