"""Closed-loop RK4 throughput of simulate.simulate_batch, against scipy's solve_ivp one run at a time.

For each controller: steps per second (and state-steps per second) for batches of 1, 100 and
1000 runs at dt = 1e-4 s, each run starting from a 3 deg alpha tilt; the time a batch of 1000
one-second runs would take (target: under 60 s on one core); and the same one-second run through
solve_ivp (RK45, rtol 1e-8, the control law evaluated continuously), with the ratio of its time
per run to the batched time per run.

    python benchmarks/bench_simulate.py [--duration 0.1] [--full]

--duration sets the simulated time of the batched runs (throughput is per step, so a short run
measures the same thing); --full runs the batch of 1000 one-second runs for real.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp

from spatialpend_cli import dynamics
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control import build_controller
from spatialpend_cli.simulate import disturbances_from_configs, settings_from_config, simulate_batch

CONTROLLERS = ("lqr", "lqg", "sosmc")
BATCHES = (1, 100, 1000)


def batched_seconds(controller_name: str, n_runs: int, duration: float) -> tuple[float, int]:
    cfg = load_config(DEFAULT_CONFIG, [f"simulation.controller={controller_name}", f"simulation.duration_s={duration}",
                                       "disturbance.alpha0_deg=3.0"])
    controller = build_controller(controller_name, cfg)
    settings = settings_from_config(cfg)
    dist = disturbances_from_configs([cfg] * n_runs, np.asarray(cfg.equilibrium_q()))
    start = time.perf_counter()
    simulate_batch(controller, cfg.plant_params(), settings, dist, record=False)
    return time.perf_counter() - start, settings.n_steps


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=0.1, help="simulated seconds per batched run")
    parser.add_argument("--full", action="store_true", help="also run 1000 one-second runs for real")
    args = parser.parse_args()
    print(f"closed-loop RK4, dt = 1e-4 s, {args.duration:g} s per run (4 plant evaluations per step)")
    print(f"{'controller':<10} {'batch':>6} {'wall (s)':>9} {'steps/s':>9} {'state-steps/s':>14} {'1000 x 1 s (s)':>15}")
    for name in CONTROLLERS:
        per_run_batched = None
        for n in BATCHES:
            seconds, steps = batched_seconds(name, n, args.duration)
            rate = steps / seconds
            projected = 1.0 / args.duration * seconds * 1000 / n
            print(f"{name:<10} {n:>6} {seconds:>9.3f} {rate:>9.0f} {rate * n:>14.3g} {projected:>15.1f}")
            per_run_batched = seconds / n / args.duration          # s per simulated second per run, batch 1000
        ivp_seconds, nfev = solve_ivp_seconds(name)
        print(f"{name:<10} solve_ivp RK45 one 1 s run: {ivp_seconds:.2f} s ({nfev} evaluations); "
              f"batched RK4 at batch 1000 is {ivp_seconds / per_run_batched:.0f}x faster per run")
        if args.full:
            seconds, _ = batched_seconds(name, 1000, 1.0)
            print(f"{name:<10} full batch of 1000 one-second runs: {seconds:.1f} s (target < 60 s)")


if __name__ == "__main__":
    main()
