"""Start-up and a single run as a user sees them: whole processes, beside `python -c "import numpy"`.

Times, in the same run and the same folder (a temporary one), the least wall time of --repeats
processes each of:
- `python -c "import numpy"`: the floor every command pays (the baseline of the ratios);
- `spatialpend --help` and `spatialpend simulate --help`: target at most 3x the baseline;
- `spatialpend sweep impulse --help`: the sweep commands, listed from the sweep registry (which
  loads numpy, pydantic and the config and spec models);
- `spatialpend simulate --duration 10`: the default LQG run of 10 s (1e5 RK4 steps, a 10 001-row
  timeseries.csv, two figures); target under 1.5 s;
and, inside one process, where that run's time goes (imports, the designs, the simulation, the CSV,
the figures), each phase timed once after the previous one (the command imports matplotlib and draws
the figures in a forked worker, beside the main process's work).

    python benchmarks/bench_startup.py [--repeats 5]
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PHASES = r"""
import time
started = time.perf_counter()
marks = []
def mark(name):
    marks.append((name, time.perf_counter()))
from spatialpend_cli import cli; mark("import the CLI (typer and the command modules; one OpenBLAS thread)")
import numpy; mark("import numpy")
from spatialpend_cli import sim
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
cfg = load_config(DEFAULT_CONFIG, ["simulation.duration_s=10"]); mark("import the simulator (pydantic, the config models), load the config")
from spatialpend_cli.sim.advisories import run_warnings
run_warnings(cfg); mark("the design checks (scipy.linalg, the LQR and Kalman designs)")
import numba; mark("import numba")
result = sim.simulate_configs([cfg]); mark("simulate 10 s (load the one compiled kernel from its cache, the designs, 1e5 RK4 steps)")
from spatialpend_cli.output import columns_csv, figure_png
columns = sim.time_series_columns(result, 0, sim.simulated_plant(cfg), cfg.actuators.time_constant_s)
text = columns_csv(columns); mark(f"the {len(columns['t_s'])}-row timeseries.csv")
from spatialpend_cli.figures import simulation as figures; mark("import matplotlib and the figures (in a worker, during the run)")
for draw in (figures.figure_simulation_angles, figures.figure_simulation_actuators):
    figure_png(draw(columns, "LQG"))
mark("draw angles.png and actuators.png (in the worker, after the run)")
previous = started
for name, at in marks:
    print(f"    {at - previous:6.3f} s  {name}")
    previous = at
print(f"    {previous - started:6.3f} s  in all (in-process, after the interpreter started)")
"""


def least_wall_time(argv: list[str], repeats: int, cwd: Path, env: dict) -> float:
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(argv, cwd=cwd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        best = min(best, time.perf_counter() - started)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    script = Path(sys.executable).with_name("spatialpend")
    command = [str(script)] if script.exists() else [shutil.which("spatialpend") or "spatialpend"]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    with tempfile.TemporaryDirectory() as folder:
        cwd = Path(folder)
        cases = {
            'python -c "import numpy"': [sys.executable, "-c", "import numpy"],
            "spatialpend --help": command + ["--help"],
            "spatialpend simulate --help": command + ["simulate", "--help"],
            "spatialpend sweep impulse --help": command + ["sweep", "impulse", "--help"],
            "spatialpend simulate --duration 10": command + ["simulate", "--duration", "10", "--force", "--out", "bench"],
        }
        times = {name: least_wall_time(argv, args.repeats, cwd, env) for name, argv in cases.items()}
        baseline = times['python -c "import numpy"']
        print(f"whole processes, least of {args.repeats} (load average {os.getloadavg()[0]:.1f}):")
        for name, seconds in times.items():
            print(f"  {name:36s} {seconds:6.3f} s  {seconds / baseline:5.2f}x import numpy")
        print("  targets: --help at most 3x import numpy; simulate --duration 10 under 1.5 s")
        print("where simulate --duration 10 spends its time (one process):")
        subprocess.run([sys.executable, "-c", PHASES], cwd=cwd, env=env, check=True)


if __name__ == "__main__":
    main()
