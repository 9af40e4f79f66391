"""Closed-loop RK4 cost per run-step of both engines, against MuJoCo's RK4 step and scipy's solve_ivp.

For each controller: microseconds per run-step (one RK4 step of one run, four plant
evaluations, the law and the filter) of the numpy reference engine and the compiled engine at
batch 1 and 1000 on one core, dt = 1e-4 s, each run from a 3 deg alpha tilt; the ratio to one
MuJoCo RK4 step of the same mechanism (spatialpend_cli.validate.mjcf.build_model, measured in the
same run; skipped with the reason when MuJoCo or the model builder is missing); the compiled
engine's speed-up from 1 to 2 threads at batch 1000, beside what two threads of plain arithmetic
give the machine (two vCPUs of a shared host need not give 2x); and one run through solve_ivp (RK45,
rtol 1e-8, the law evaluated continuously) against the batched time per run.

    python benchmarks/bench_simulate.py [--duration 0.1] [--full]

--duration sets the simulated time of the batched runs (cost is per step, so a short run
measures the same thing); --full also runs a batch of 1000 one-second runs on each engine.
Targets: batch 1 at most 0.5 MuJoCo steps, batch 1000 at most 0.1, 1 -> 2 threads 1.8x.
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")        # one core for numpy's BLAS too
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from scipy.integrate import solve_ivp

from spatialpend_cli import sim
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control import build_controller
from spatialpend_cli.model import dynamics
from spatialpend_cli.sim import Plan, compiled_engine, disturbances_from_configs, settings_from_config

CONTROLLERS = ("lqr", "lqg", "sosmc")
BATCHES = (1, 1000)
ENGINES = ("numpy", "compiled")


def batched_seconds(engine_name: str, controller_name: str, n_runs: int, duration: float,
                    repeats: int = 1) -> tuple[float, float, int]:
    """(wall, CPU) seconds of one batch of n_runs runs (controller design and set-up excluded; the
    least of `repeats`), and its steps.

    The CPU time is the figure on a shared machine (it excludes waiting for a core); with two threads
    it adds up both, so the speed-up from 1 to 2 threads is taken from the wall time."""
    cfg = load_config(DEFAULT_CONFIG, [f"simulation.controller={controller_name}", f"simulation.duration_s={duration}",
                                       "disturbance.alpha0_deg=3.0"])
    controller = build_controller(controller_name, cfg)
    settings = settings_from_config(cfg)
    dist = disturbances_from_configs([cfg] * n_runs, np.asarray(cfg.equilibrium_q()))
    wall = cpu = np.inf
    for _ in range(repeats):
        start, cpu_start = time.perf_counter(), time.process_time()
        sim.simulate(Plan.single(controller, cfg.plant_params(), settings, dist), engine_name, record=False)
        wall, cpu = min(wall, time.perf_counter() - start), min(cpu, time.process_time() - cpu_start)
    return wall, cpu, settings.n_steps


def mujoco_step_us() -> tuple[float | None, str]:
    """Microseconds per mj_step of the mechanism with MuJoCo's RK4 at dt = 1e-4 s, or (None, reason)."""
    try:
        import mujoco
    except ImportError:
        return None, "mujoco is not installed (pip install mujoco)"
    try:
        from spatialpend_cli.validate.mjcf import build_model
    except ImportError:
        return None, "spatialpend_cli.validate.mjcf (the MJCF builder of `spatialpend validate`) is not in this tree"
    model = build_model(load_config(DEFAULT_CONFIG))
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.timestep = 1e-4
    data = mujoco.MjData(model)
    n, best = 20000, np.inf
    for _ in range(3):                                  # the least of three: the machine is shared
        start = time.process_time()
        for _ in range(n):
            mujoco.mj_step(model, data)
        best = min(best, time.process_time() - start)
    return best / n * 1e6, "CPU time of MuJoCo's RK4 step, same mechanism, dt = 1e-4 s, least of 3 x 20000"


def solve_ivp_seconds(controller_name: str, duration: float = 1.0) -> tuple[float, int]:
    """One run with the law evaluated inside the ODE right-hand side (no hold), the filter state appended."""
    cfg = load_config(DEFAULT_CONFIG, [f"simulation.controller={controller_name}", "disturbance.alpha0_deg=3.0"])
    controller = build_controller(controller_name, cfg)
    params = cfg.plant_params()
    x0 = np.r_[cfg.equilibrium_q(), np.zeros(4)]
    x0[2] += np.deg2rad(3.0)
    z0 = controller.initial_internal(x0[None, :4])[0]

    def rhs(t, w):
        x, z = w[:8], w[8:]
        u = controller.output(t, x[None, :4], x[None], z[None])[0]
        qdd = dynamics.forward_dynamics(x[:4], x[4:], u, params)
        zd = controller.internal_derivative(x[None, :4], u[None], z[None])[0]
        return np.concatenate([x[4:], qdd, zd])

    start = time.perf_counter()
    solution = solve_ivp(rhs, (0.0, duration), np.r_[x0, z0], method="RK45", rtol=1e-8, atol=1e-10)
    return time.perf_counter() - start, solution.nfev


def thread_ceiling(n: int = 20_000_000) -> float:
    """What two threads give this machine on plain compiled arithmetic (sin and cos in a loop, no memory
    traffic), wall time, least of 3: the ceiling the kernel's 1 -> 2 thread speed-up is read against."""
    import math
    from concurrent.futures import ThreadPoolExecutor

    from numba import njit

    @njit(nogil=True)
    def work(n, a):
        s = 0.0
        for i in range(n):
            s += math.sin(a + i * 1e-7) * math.cos(a - i * 1e-7)
        return s

    work(10, 0.1)
    one = two = np.inf
    with ThreadPoolExecutor(1) as pool:
        for _ in range(3):
            start = time.perf_counter()
            work(n, 0.1), work(n, 0.2)
            one = min(one, time.perf_counter() - start)
            start = time.perf_counter()
            other = pool.submit(work, n, 0.1)
            work(n, 0.2), other.result()
            two = min(two, time.perf_counter() - start)
    return one / two


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=0.1, help="simulated seconds per batched run")
    parser.add_argument("--full", action="store_true", help="also run 1000 one-second runs on each engine")
    args = parser.parse_args()
    for name in CONTROLLERS:                           # compile (or load from the cache) outside the timings
        batched_seconds("compiled", name, 1, 0.001)
    mujoco_us, mujoco_note = mujoco_step_us()
    print(f"closed-loop RK4, dt = 1e-4 s, {args.duration:g} s per run; CPU time per run-step on one core, "
          f"wall time for the thread speed-up")
    print(f"baseline: {f'{mujoco_us:.2f} us per step ({mujoco_note})' if mujoco_us else 'MuJoCo skipped: ' + mujoco_note}")
    print(f"machine: two threads of plain compiled arithmetic run {thread_ceiling():.2f}x one (the ceiling for the "
          f"thread speed-up below)")
    print(f"{'controller':<10} {'engine':<9} {'batch':>6} {'threads':>7} {'wall (s)':>9} {'CPU us/run-step':>16} "
          f"{'/ MuJoCo':>9} {'/ numpy':>8}")
    for name in CONTROLLERS:
        per_run_step, wall = {}, {}
        for n in BATCHES:
            for engine_name in ENGINES:
                compiled_engine.set_threads(1)
                repeats = 3 if engine_name == "compiled" or n == 1 else 1
                seconds, cpu, steps = batched_seconds(engine_name, name, n, args.duration, repeats)
                us = cpu / (steps * n) * 1e6
                per_run_step[engine_name, n], wall[engine_name, n] = us, seconds
                versus_mujoco = f"{us / mujoco_us:9.3f}" if mujoco_us else f"{'-':>9}"
                versus_numpy = f"{per_run_step['numpy', n] / us:7.1f}x" if engine_name == "compiled" else f"{'':>8}"
                print(f"{name:<10} {engine_name:<9} {n:>6} {1:>7} {seconds:>9.3f} {us:>16.3f} {versus_mujoco} {versus_numpy}")
        compiled_engine.set_threads(2)
        seconds, _, steps = batched_seconds("compiled", name, 1000, args.duration, repeats=3)
        print(f"{name:<10} {'compiled':<9} {1000:>6} {compiled_engine.threads():>7} {seconds:>9.3f} {'':>16} {'':>9}   "
              f"1 -> {compiled_engine.threads()} threads (wall): {wall['compiled', 1000] / seconds:.2f}x")
        ivp_seconds, nfev = solve_ivp_seconds(name)
        per_run_second = per_run_step["compiled", 1000] * 1e-6 * 1e4
        print(f"{name:<10} solve_ivp RK45 one 1 s run: {ivp_seconds:.2f} s ({nfev} evaluations); the compiled "
              f"engine at batch 1000 is {ivp_seconds / per_run_second:.0f}x faster per run")
        if args.full:
            for engine_name in ENGINES:
                compiled_engine.set_threads(1)
                seconds, cpu, _ = batched_seconds(engine_name, name, 1000, 1.0)
                print(f"{name:<10} {engine_name:<9} batch of 1000 one-second runs, one core: {seconds:.1f} s wall, "
                      f"{cpu:.1f} s CPU")


if __name__ == "__main__":
    main()
