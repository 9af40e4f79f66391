"""MuJoCo's RK4 step beside ours per run-step, the floor of the comparison, and the wall time of `validate`.

1. Step cost: microseconds per run-step (one RK4 step of one run, dt = 1e-4 s, zero input) of
   our numpy plant (validate.integrate_ours: the scalar path at batch 1, arrays beyond) and of
   MuJoCo (mujoco.rollout, in C, one thread; and mj_step called from Python, as the closed loop
   does), at batch 1 and at validate's default batch of 41 runs (the tilt, 20 open-loop and 20
   forced cases), with the ratio ours / MuJoCo. Then one closed-loop LQR run of 1 s on each plant.
2. Floor (--floors): the max difference of every coordinate over 5 random states, 0.3 s open
   loop, and the single-evaluation acceleration leak, for the loop constraint's impedance d and
   reference time constant (in steps dt); ours is integrated once, MuJoCo per setting.
3. The default `validate` run (1 s, 20 cases, lqr) through validate.run_validation: wall time
   (target: under 30 s on 2 cores). --quick skips it.

    python benchmarks/bench_validate.py [--floors] [--quick]
"""
from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from spatialpend_cli import sim
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.validate import check as val, mjcf as mm, mujoco_plant as msim


def _states(cfg, n: int, seed: int = 0) -> np.ndarray:
    return val.random_states(cfg, val.ValidationSettings(cases=n), np.random.default_rng(seed))


def _seconds(function, *args) -> float:
    start = time.perf_counter()
    function(*args)
    return time.perf_counter() - start


def mj_step_loop(model, params, x0: np.ndarray, n_steps: int) -> None:
    """One run stepped from Python with mj_step (the closed loop's way of driving MuJoCo)."""
    data = mujoco.MjData(model)
    qpos, qvel = mm.to_mujoco(model, x0[:1], params)
    data.qpos[:], data.qvel[:] = qpos[0], qvel[0]
    for _ in range(n_steps):
        mujoco.mj_step(model, data)


def step_costs(cfg, n_steps: int) -> None:
    model, params, dt = mm.build_model(cfg), cfg.plant_params(), cfg.simulation.dt_s
    print(f"open loop, zero input, RK4 at dt = {dt:g} s, {n_steps} steps; microseconds per run-step")
    print(f"{'batch':>6} {'ours (numpy)':>13} {'MuJoCo rollout':>15} {'ours / MuJoCo':>14}")
    for batch in (1, 41):
        x0 = _states(cfg, batch)
        tau = np.zeros((batch, n_steps, 2))
        ours = _seconds(val.integrate_ours, params, x0, tau, dt) / (batch * n_steps) * 1e6
        theirs = _seconds(msim.integrate_mujoco, model, params, x0, tau, n_steps) / (batch * n_steps) * 1e6
        print(f"{batch:>6} {ours:>13.1f} {theirs:>15.1f} {ours / theirs:>14.1f}")
    loop = _seconds(mj_step_loop, model, params, _states(cfg, 1), n_steps) / n_steps * 1e6
    print(f"MuJoCo mj_step called from Python, one run: {loop:.1f} us per step")
    lqr = val.closed_loop_cases(cfg, val.ValidationSettings(), "lqr")
    case = next(iter(lqr.values()))
    ours = _seconds(sim.simulate_configs, [case])
    theirs = _seconds(msim.simulate_mujoco, model, [case])
    print(f"closed loop, LQR, 3 deg tilt, 1 s: ours (simulate) {ours:.2f} s, MuJoCo (simulate_mujoco) "
          f"{theirs:.2f} s, ratio {ours / theirs:.1f}")


def floors(cfg) -> None:
    params, dt = cfg.plant_params(), cfg.simulation.dt_s
    x0 = _states(cfg, 5, seed=1)
    tau = np.zeros((len(x0), 3000, 2))
    ours = val.integrate_ours(params, x0, tau, dt)
    print("floor: 5 random states, 0.3 s open loop; max |ours - MuJoCo| over theta2, s5, alpha, beta (rad or m),"
          " and the acceleration leak of one evaluation (relative)")
    print(f"{'impedance d':>12} {'time const. (steps)':>20} {'max difference':>15} {'acceleration':>13} {'loop residual (m)':>18}")
    for d in (0.99, 0.999, 0.9999):
        for steps in (1.0, 3.0, 10.0, 100.0):
            rate = 1.0 / (steps * dt)
            model = mm.build_model(cfg, solref=(-rate**2, -2 * rate), solimp=(d, d, 0.001, 0.5, 2.0))
            theirs = msim.integrate_mujoco(model, params, x0, tau, 100)
            difference = float(np.max(np.abs(ours - theirs.x)[..., :4]))
            leak = val.acceleration_floor(model, params, x0)
            print(f"{d:>12g} {steps:>20g} {difference:>15.2e} {leak:>13.2e} {theirs.loop_residual.max():>18.2e}")


def validate_time(cfg) -> None:
    wall, cpu = time.perf_counter(), time.process_time()
    result = val.run_validation(cfg, val.ValidationSettings())
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    t = result.summary["timings"]
    print(f"validate (1 s, 20 cases, lqr): {wall:.1f} s wall, {cpu:.1f} s CPU of this process (the closed "
          f"loops run in a second one); inside it, at the same time: our open loop {t['ours_open_loop_s']:.1f} s, "
          f"MuJoCo's {t['mujoco_open_loop_s']:.1f} s; all checks passed: {result.summary['passed']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--floors", action="store_true", help="measure the floor against the constraint settings")
    parser.add_argument("--quick", action="store_true", help="skip the full validate run")
    parser.add_argument("--steps", type=int, default=2000, help="steps of the step-cost runs")
    args = parser.parse_args()
    cfg = load_config(DEFAULT_CONFIG)
    print(f"mujoco {mujoco.__version__}")
    step_costs(cfg, args.steps)
    if args.floors:
        floors(cfg)
    if not args.quick:
        validate_time(cfg)


if __name__ == "__main__":
    main()
