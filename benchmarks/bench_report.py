"""Benchmark of `spatialpend report`: where its time goes, stage by stage, and the time before beside it.

Targets: the full reproduction under 60 s and the quick report under 15 s on the 2-core machine, with the
simulation kernel already compiled (`make` compiles it once per install); a second report with nothing
changed in seconds. For each stage of a cold report: its wall time, the CPU time of its process and that
CPU time's share of the report's, and the cost model's estimate of its run-steps beside those the engines
took (cost.stage_costs; the report's total must be within a factor of 2). The baseline ratio printed is
cold / warm: what reuse by content hash saves.

With --baseline TREE (a checkout of an older spatialpend, its kernel compiled once), each report is run
there too, in a subprocess, alternately with ours (baseline, ours, baseline, ours ... --repeats times, the
median of each), so that both see the same machine; the two reports' headline tables are compared value by
value (the check that a faster report computes the same numbers).

    python benchmarks/bench_report.py                    # quick, then full (about 1.5 minutes)
    python benchmarks/bench_report.py --quick            # quick only
    python benchmarks/bench_report.py --baseline ../old  # beside an older tree
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

os.environ.setdefault("MPLBACKEND", "Agg")

from spatialpend_cli.config import DEFAULT_CONFIG, load_config  # noqa: E402
from spatialpend_cli.cost import stage_costs  # noqa: E402
from spatialpend_cli.sim.compiled_engine import usable_cpus  # noqa: E402
from spatialpend_cli.output import RunFolder  # noqa: E402
from spatialpend_cli.report import quick_overrides, report_stages, run_report  # noqa: E402

TARGET_S = {True: 15.0, False: 60.0}
COMPARED = ("ours", "ours_calibrated_plant")     # the headline table's columns of our numbers


def timed_report(quick: bool, root: str, workers: int) -> tuple[float, float, list, dict, dict, Path]:
    """(cold seconds, warm seconds, cold records, estimates of each stage, manifests of the cold report's stages,
    its headline table) of two reports into one fresh folder."""
    cfg = load_config(DEFAULT_CONFIG)
    if quick:
        cfg = load_config(DEFAULT_CONFIG, quick_overrides(cfg))
    folder = RunFolder.create(root, "quick" if quick else "full", command="report")
    estimates = {name: c.run_steps for name, c in stage_costs(cfg, report_stages(), quick).items()}
    started = time.perf_counter()
    cold = run_report(cfg, folder, quick=quick, workers=workers)
    cold_s = time.perf_counter() - started
    manifests = {m.stem: json.loads(m.read_text()) for m in folder.work.glob(".cache/*.json")}
    started = time.perf_counter()
    run_report(cfg, folder, quick=quick, workers=workers)
    return cold_s, time.perf_counter() - started, cold.records, estimates, manifests, folder.work / "headline_numbers.csv"


def baseline_report(tree: Path, python: str, quick: bool, root: Path) -> tuple[float, Path]:
    """(wall seconds, headline table) of a cold `spatialpend report` of the code in `tree`, in a subprocess."""
    results = root / f"baseline_{len(list(root.glob('baseline_*')))}"
    argv = ["report", *(["--quick"] if quick else []), "--set", f"output.results_dir={results}"]
    code = f"import sys; from spatialpend_cli.cli import main; sys.argv = ['spatialpend', *{argv!r}]; main()"
    started = time.perf_counter()
    subprocess.run([python, "-c", code], cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - started, next(results.rglob("headline_numbers.csv"))


def headline_differences(before: Path, after: Path) -> list[str]:
    """The headline values (our columns) that differ between two reports' tables, and rows only one has."""
    old, new = (pd.read_csv(path, dtype=str, keep_default_na=False).set_index("key") for path in (before, after))
    lines = [f"  only in the baseline: {key}" for key in old.index.difference(new.index)]
    lines += [f"  new: {key}" for key in new.index.difference(old.index)]
    for key in old.index.intersection(new.index):
        for column in COMPARED:
            if column in old and column in new and old.at[key, column] != new.at[key, column]:
                lines.append(f"  {key} [{column}]: {old.at[key, column]} -> {new.at[key, column]}")
    return lines


def print_stages(label: str, workers: int, records, estimates: dict, manifests: dict) -> None:
    cpu = {name: m.get("cpu_seconds", 0.0) for name, m in manifests.items()}
    total_cpu = sum(cpu.values()) or 1.0
    print(f"\n{label} report, {workers} worker(s), cold run by stage, longest first "
          "(wall, CPU of its process and its share; run-steps estimated / taken):")
    for r in sorted(records, key=lambda r: -cpu.get(r.name, 0.0)):
        steps, estimate = manifests.get(r.name, {}).get("run_steps", 0), estimates.get(r.name, 0.0)
        ratio = f"  = {estimate / steps:5.2f}" if steps and r.name in estimates else ""
        print(f"  {r.name:<31} {r.status:<7} {r.seconds:7.1f} s {cpu.get(r.name, 0.0):7.1f} s CPU "
              f"{cpu.get(r.name, 0.0) / total_cpu:6.1%}  {estimate:10.3g} / {steps:<10.3g}{ratio}"
              + (f"  {r.error}" if r.error else ""))
    print(f"{label}: the stages' CPU time {total_cpu:.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="benchmark the quick report only")
    parser.add_argument("--workers", type=int, default=usable_cpus(),
                        help="processes the stages run on (default: one per CPU, as `spatialpend report`)")
    parser.add_argument("--baseline", type=Path, help="a checkout of an older spatialpend to time beside this one")
    parser.add_argument("--baseline-python", default=sys.executable,
                        help="the Python (with the baseline's dependencies) that runs the baseline")
    parser.add_argument("--repeats", type=int, default=1, help="cold reports of each tree (the median is quoted)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        for quick in (True,) if args.quick else (True, False):
            label = "quick" if quick else "full"
            ours, theirs = [], []
            for repeat in range(args.repeats):
                if args.baseline:
                    seconds, baseline_table = baseline_report(args.baseline, args.baseline_python, quick, Path(root))
                    theirs.append(seconds)
                cold, warm, records, estimates, manifests, table = timed_report(quick, f"{root}/ours_{repeat}",
                                                                               args.workers)
                ours.append(cold)
            print_stages(label, args.workers, records, estimates, manifests)
            cold = statistics.median(ours)
            verdict = "meets" if cold <= TARGET_S[quick] else "MISSES"
            print(f"{label}: cold {cold:.1f} s ({verdict} the {TARGET_S[quick]:.0f} s target), warm {warm:.2f} s, "
                  f"cold / warm = {cold / warm:.0f}  (os.getloadavg: {os.getloadavg()[0]:.1f})")
            taken = sum(m.get("run_steps", 0) for m in manifests.values())
            estimate = sum(estimates.values())
            print(f"{label}: cost estimate {estimate:.3g} run-steps, the engines took {taken:.3g} "
                  f"(estimate / measured = {estimate / taken:.2f})")
            if args.baseline:
                before = statistics.median(theirs)
                print(f"{label}: baseline {args.baseline} cold {before:.1f} s; ours / baseline = {cold / before:.2f} "
                      f"(medians of {args.repeats}, alternated)")
                differences = headline_differences(baseline_table, table)
                print(f"{label}: headline values " + ("that differ:" if differences else "unchanged"))
                for line in differences:
                    print(line)


if __name__ == "__main__":
    main()
