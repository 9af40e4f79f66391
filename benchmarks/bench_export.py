"""The exported C law's cost per control instant, and the float build's scorecard beside the double build's.

1. Nanoseconds per call of the C ``step`` (double and float builds, the machine's compiler at -O2
   -ffp-contract=off) on the inputs of the compiled law's 10 s run of configs/rig.yaml with a
   300 mN m impulse, cycled; the baseline, measured in the same run on the same inputs: the numba
   law's cost per instant (its update and output, compiled, called from a compiled loop).
2. The compiled engine running the exported law (software in the loop: the kernel calls the C
   through its address, which it cannot inline) against the same engine with the built-in law:
   CPU microseconds per run-step of a batch on one thread.
3. ``benchmark --quick`` of the double and the float build of each law, exported at the benchmark's
   0.5 ms: the scores side by side and the largest difference (target: within 0.01), and how many
   of the runs end otherwise.

    python benchmarks/bench_export.py [--only step engine scorecard] [--batch 64]

Needs a C compiler (cc, gcc, clang or $CC); says so and stops where there is none.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from numba import njit

from spatialpend_cli import sim
from spatialpend_cli.config import DEFAULT_CONFIG, SHIPPED_CONFIGS_DIR, load_config
from spatialpend_cli.control import CONTROLLERS, build_controller
from spatialpend_cli.control.base import compiled_law_of
from spatialpend_cli.control.export import build, export_law, manifest_text
from spatialpend_cli.control.export.check import law_run
from spatialpend_cli.sim import compiled_engine

LAWS = ("lqr", "lqg", "sosmc")
RIG_RUN = ["simulation.duration_s=10", "disturbance.impulse_mNm=300"]
# the benchmark's base (configs/sweeps/benchmark.yaml: default.yaml at 0.5 ms) with sampled designs
BENCHMARK_DESIGN = ["simulation.dt_s=5e-4", "simulation.control_period_s=5e-4", "lqr.design=discrete",
                    "kalman.design=discrete"]
STEPS_PER_TIMING = 2_000_000
TARGET_SCORE_DIFFERENCE = 0.01

TIMER = r"""
#define _POSIX_C_SOURCE 199309L   /* clock_gettime under -std=c99 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{p}.h"

int main(void)
{{
    long n, steps;
    if (scanf("%ld %ld", &n, &steps) != 2) return 1;
    {p}_real *y = malloc(sizeof *y * 4 * n), *x = malloc(sizeof *x * 8 * n);   /* the driver's, not the law's */
    for (long k = 0; k < n; ++k) {{
        double v;
        for (int i = 0; i < 4; ++i) {{ if (scanf("%lf", &v) != 1) return 1; y[4 * k + i] = ({p}_real)v; }}
        for (int i = 0; i < 8; ++i) {{ if (scanf("%lf", &v) != 1) return 1; x[8 * k + i] = ({p}_real)v; }}
    }}
    {p}_state state;
    {p}_real out[2];
    double sum = 0.0;
    struct timespec start, end;
    {p}_init(&state, y);
    clock_gettime(CLOCK_MONOTONIC, &start);
    for (long s = 0, k = 0; s < steps; ++s, ++k) {{
        if (k == n) {{ k = 0; {p}_init(&state, y); }}
        {p}_step(&state, y + 4 * k, x + 8 * k, out);
        sum += out[0];
    }}
    clock_gettime(CLOCK_MONOTONIC, &end);
    double ns = (end.tv_sec - start.tv_sec) * 1e9 + (end.tv_nsec - start.tv_nsec);
    printf("%.6g %.17g\n", ns / steps, sum);
    free(y);
    free(x);
    return 0;
}}
"""


def c_step_ns(export, run, work: Path) -> float:
    """ns per step call of the export's C law, timed in C over STEPS_PER_TIMING calls (the least of 3)."""
    import subprocess

    files = {**export.files, "timer.c": TIMER.format(p=export.prefix)}
    driver = build.executable(files, [export.source, "timer.c"], ["-std=c99", "-O2", *build.EXACT_FLAGS], work)
    text = f"{len(run.y)} {STEPS_PER_TIMING}\n" + "\n".join(
        " ".join(repr(float(v)) for v in (*run.y[k], *run.x[k])) for k in range(len(run.y)))
    times = []
    for _ in range(3):
        done = subprocess.run([str(driver)], input=text, capture_output=True, text=True, check=True, timeout=300)
        times.append(float(done.stdout.split()[0]))
    return min(times)


def _no_update(data, y, command, applied, z):
    pass


def numba_loop(law):
    """A compiled loop calling the law's update (but at the first instant) and output at every instant."""
    output = law.output
    update = law.update if law.update is not None else njit(inline="always")(_no_update)

    @njit
    def loop(data, y, x, z0, reps):
        z, out, last, total = z0.copy(), np.empty(2), np.zeros(2), 0.0
        for _ in range(reps):
            z[:] = z0
            for k in range(y.shape[0]):
                if k > 0:
                    update(data, y[k], last, last, z)
                output(data, 0.0, y[k], x[k], z, out)
                last[0], last[1] = out[0], out[1]
                total += out[0]
        return total

    return loop


def numba_ns(controller, run) -> float:
    """ns per instant of the controller's compiled law (update and output) on the run's inputs (least of 3)."""
    law = compiled_law_of(type(controller))
    data = tuple(law.pack(controller))
    z0 = np.ascontiguousarray(controller.initial_internal(run.y[:1])[0])
    loop = numba_loop(law)
    loop(data, run.y[:2], run.x[:2], z0, 1)                       # compile outside the timing
    reps = max(1, STEPS_PER_TIMING // len(run.y))
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        loop(data, run.y, run.x, z0, reps)
        best = min(best, time.perf_counter() - start)
    return best / (reps * len(run.y)) * 1e9


def write_export(export, folder: Path) -> str:
    folder.mkdir(parents=True)
    for name, text in export.files.items():
        (folder / name).write_text(text)
    (folder / "export.json").write_text(manifest_text(export))
    return f"export:{folder}"


def step_timings(work: Path) -> None:
    cfg = load_config(SHIPPED_CONFIGS_DIR / "rig.yaml", RIG_RUN)
    print("1. cost per control instant on the inputs of the compiled law's 10 s run of configs/rig.yaml "
          "(impulse 300 mN m), least of 3")
    print(f"{'law':<6} {'C step double (ns)':>19} {'C step float (ns)':>18} {'numba law (ns)':>15} {'double / numba':>15}")
    for name in LAWS:
        double, single = export_law(cfg, name, "double"), export_law(cfg, name, "float")
        run = law_run(double.controller, cfg)
        ns = {precision: c_step_ns(export, run, work / f"{name}_{precision}_timer")
              for precision, export in (("double", double), ("float", single))}
        baseline = numba_ns(double.controller, run)
        print(f"{name:<6} {ns['double']:>19.1f} {ns['float']:>18.1f} {baseline:>15.1f} {ns['double'] / baseline:>14.2f}x",
              flush=True)


def engine_timings(work: Path, batch: int) -> None:
    print(f"2. the compiled engine, batch {batch} x 1 s of configs/rig.yaml (tilt 3 deg), one thread: "
          "CPU us per run-step, the exported law (software in the loop) against the built-in law")
    compiled_engine.set_threads(1)
    for name in LAWS:
        cfg = load_config(SHIPPED_CONFIGS_DIR / "rig.yaml", ["simulation.duration_s=1", "disturbance.alpha0_deg=3"])
        reference = write_export(export_law(cfg, name), work / f"{name}_engine")
        us = {}
        for label, controller_name in (("built-in", name), ("exported", reference)):
            run_cfg = load_config(SHIPPED_CONFIGS_DIR / "rig.yaml", ["simulation.duration_s=1", "disturbance.alpha0_deg=3",
                                                                     f"simulation.controller={controller_name}"])
            settings = sim.settings_from_config(run_cfg)
            plan = sim.Plan.single(build_controller(controller_name, run_cfg), sim.simulated_plant(run_cfg), settings,
                                   sim.disturbances_from_configs([run_cfg] * batch, np.asarray(run_cfg.equilibrium_q())))
            sim.simulate(plan, "compiled", record=False)          # compile (or load the kernel) outside the timing
            best = np.inf
            for _ in range(3):
                start = time.process_time()
                sim.simulate(plan, "compiled", record=False)
                best = min(best, time.process_time() - start)
            us[label] = best / (batch * settings.n_steps) * 1e6
        print(f"{name:<6} built-in {us['built-in']:.3f} us, exported {us['exported']:.3f} us per run-step: "
              f"{us['exported'] / us['built-in']:.2f}x", flush=True)


def scorecards(work: Path) -> None:
    from spatialpend_cli import sweeps
    from spatialpend_cli.config import DEFAULT_SWEEPS_DIR
    from spatialpend_cli.sweeps import ChunkRunner, benchmark

    cfg = load_config(DEFAULT_CONFIG, BENCHMARK_DESIGN)
    references = {}
    for name in LAWS:
        for precision in ("double", "float"):
            references[name, precision] = write_export(export_law(cfg, name, precision), work / f"{name}_{precision}")
    spec_path = DEFAULT_SWEEPS_DIR / "benchmark.yaml"
    spec = benchmark.with_options(benchmark.quick_spec(sweeps.load_spec(spec_path, "benchmark")),
                                  controllers=list(references.values()))
    start = time.perf_counter()
    output = benchmark.run_benchmark(spec, sweeps.load_base_config(spec_path, spec), ChunkRunner(workers=1))
    seconds = time.perf_counter() - start
    scores, runs = output.summary["scores"], output.tables["benchmark_runs"]
    keys = [c for c in ("category", "parameter", "level", "seed") if c in runs.columns]
    print(f"3. benchmark --quick ({len(runs)} runs, {seconds:.0f} s) of each law exported at 0.5 ms (discrete designs), "
          "double beside float")
    for name in LAWS:
        double, single = scores[references[name, "double"]], scores[references[name, "float"]]
        largest = max(abs(double[k] - single[k]) for k in double if double[k] is not None)
        a = runs[runs.controller == references[name, "double"]].set_index(keys).status
        b = runs[runs.controller == references[name, "float"]].set_index(keys).status
        ended_otherwise = int((a != b.reindex(a.index)).sum())
        verdict = "meets" if largest <= TARGET_SCORE_DIFFERENCE else "misses"
        print(f"{name:<6} overall double {double['overall']:.3f}, float {single['overall']:.3f}; largest difference of "
              f"any score {largest:.3f} ({verdict} the {TARGET_SCORE_DIFFERENCE} target); {ended_otherwise} of {len(a)} "
              f"runs end otherwise", flush=True)
        print("       " + ", ".join(f"{k} {double[k]:.3f}/{single[k]:.3f}" for k in double if k != "overall"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=("step", "engine", "scorecard"),
                        default=["step", "engine", "scorecard"])
    parser.add_argument("--batch", type=int, default=64, help="runs of the engine timing's batch")
    args = parser.parse_args()
    if build.compiler() is None:
        print(f"skipped: {build.no_compiler_reason()}")
        sys.exit(0)
    print(f"compiler: {' '.join(build.compiler())}; {os.getloadavg()[0]:.1f} load on {os.cpu_count()} CPUs "
          f"({', '.join(CONTROLLERS)})")
    with tempfile.TemporaryDirectory(prefix="bench-export-") as work:
        if "step" in args.only:
            step_timings(Path(work))
        if "engine" in args.only:
            engine_timings(Path(work), args.batch)
        if "scorecard" in args.only:
            scorecards(Path(work))


if __name__ == "__main__":
    main()
