"""The sampled closed loop of the nonlinear plant (section 4): a plan of runs, run by one of its engines.

The contract. A Plan (plan.py) says what a batch runs: per run its controller, control period, rig,
plant and disturbances (plan_from_configs builds one from configs). `simulate(plan, engine=...)`
runs it to the end and returns a BatchResult (outcome.py: the statuses, the numbers of every run,
the recorded series); `start(plan, engine=...)` returns a Stepper, which advances the plan period by
period, takes the loop's input commands in place of the law's (`advance(periods, commands)`), and
gives back the loop's state between periods (`loop_state()`, loop_state.py). Both take the loop
states to start from (`initial_state`). The engines:

- ``numpy``: numpy_engine.py, the reference, batched over runs; its plant is a backend (ours by
  default; validate runs MuJoCo's plant under this very loop);
- ``compiled``: compiled_engine.py and kernel.py, the same loop in numba (equal to 1e-10); its
  Stepper also restarts runs and observes them (the Gymnasium env's episodes). A controller without
  a compiled law runs on numpy instead (one notice).

One loop: every rig step (rig.py) is written once per engine, side by side; the statuses, classify,
the results and the steps of an interval are outcome.py's, the disturbances and their noise
disturbances.py's. Everything that runs the loop (the commands, the sweeps, validate, the env, roa,
identify) comes through here.
"""
from __future__ import annotations

import numpy as np

from spatialpend_cli.sim.disturbances import (DISTURBANCE_NAMES, NOISE_CHUNK, Disturbances, NoiseStreams,
                                              disturbances_from_configs, impulse_force, quiet_disturbances)
from spatialpend_cli.sim.loop_state import LoopLayout
from spatialpend_cli.sim.numpy_engine import NumpyStepper, RK4Plant
from spatialpend_cli.sim.outcome import (DIVERGED, ENDING_STATUSES, FELL, LEFT_WORKSPACE, RUNNING, STABILISED,
                                         STATUS_CODES, STATUSES, UNSETTLED, BatchResult, add_steps_taken, classify,
                                         steps_taken, time_series_columns, whole_periods, whole_steps)
from spatialpend_cli.sim.plan import (PER_RUN_SECTIONS, Plan, SimulationSettings, batch_key, controller_key,
                                      per_group_keys, plan_from_configs, settings_from_config, shared_key,
                                      simulated_plant)

ENGINES = ("numpy", "compiled")


def start(plan: Plan, engine: str = "compiled", record: bool = True, initial_state: np.ndarray | None = None,
          plant=None):
    """A Stepper of `plan` at t = 0 on `engine`, from the loop states `initial_state` (n, LoopLayout.size) or as
    its runs start fresh; `plant` a plant backend for the numpy engine (numpy_engine.RK4Plant's contract)."""
    if engine == "compiled" and plant is None:
        from spatialpend_cli.sim import compiled_engine

        stepper = compiled_engine.start(plan, record, initial_state)
        if stepper is not None:
            return stepper
    return NumpyStepper(plan, record, initial_state, plant)


def simulate(plan: Plan, engine: str = "compiled", record: bool = True, initial_state: np.ndarray | None = None,
             commands: np.ndarray | None = None, plant=None) -> BatchResult:
    """`plan` to its end on `engine` (a mixed plan too); commands (n, periods, 2): the loop's input over the whole
    run in place of the law's commands (runs sharing their control period); the rest as for `start`."""
    if engine == "compiled" and plant is None:
        from spatialpend_cli.sim import compiled_engine

        result = compiled_engine.simulate(plan, record, initial_state, commands)
        if result is not None:
            return result
    return NumpyStepper(plan, record, initial_state, plant).advance(None, commands).result()


def simulate_configs(configs, record: bool = True) -> BatchResult:
    """One batched run of `configs`, which must agree on everything but PER_RUN_SECTIONS (plan_from_configs),
    on the engine simulation.engine names."""
    return simulate(plan_from_configs(configs), configs[0].simulation.engine if configs else "numpy", record)


def simulate_groups(configs, record: bool = True) -> BatchResult:
    """One batched run of `configs`, which may differ in controller, design, control period and rig too
    (plan_from_configs with mixed=True; result.group indexes result.designs)."""
    return simulate(plan_from_configs(configs, mixed=True), configs[0].simulation.engine if configs else "numpy",
                    record)


def open_loop_settings(dt: float, n_steps: int) -> SimulationSettings:
    """The plant alone for n_steps steps of dt: the input held per step, no fall angle, no slider limit, no
    saturation, the ideal rig, every step recorded."""
    from spatialpend_cli.sim.rig import RigSettings

    return SimulationSettings(dt=dt, n_steps=n_steps, control_steps=1, record_stride=1, fall_angle=np.inf,
                              settle_tolerance=0.0, settle_window=0.0, u_max=np.full(2, np.inf),
                              s5_range=(-np.inf, np.inf), rig=RigSettings.ideal(1, dt))


def integrate_held_input(params, x0: np.ndarray, tau: np.ndarray, dt: float, engine: str = "compiled") -> np.ndarray:
    """(n, n_steps + 1, 8): the plant alone from x0 (n, 8) under the input tau (n, n_steps, 2), each row held
    over its step, RK4 (validate's open loops, identify's shooting): the loop of `none` with tau as its
    input commands on the ideal rig. params: one PlantParams or, on the compiled engine, plant rows
    (model/dynamics_compiled.plant_rows). A run ends (NaN after) where its loop cannot close or nears its
    tangent assembly (dynamics.configuration_valid) or the state stops being finite."""
    from spatialpend_cli.control import ZeroInput

    n, n_steps = tau.shape[:2]
    plan = Plan.single(ZeroInput(), params, open_loop_settings(dt, n_steps), quiet_disturbances(np.asarray(x0, float)))
    return simulate(plan, engine, record=True, commands=np.asarray(tau, dtype=float)).x


__all__ = ["BatchResult", "DISTURBANCE_NAMES", "DIVERGED", "Disturbances", "ENDING_STATUSES", "ENGINES", "FELL",
           "LEFT_WORKSPACE", "LoopLayout", "NOISE_CHUNK", "NoiseStreams", "NumpyStepper", "PER_RUN_SECTIONS", "Plan",
           "RK4Plant", "RUNNING", "STABILISED", "STATUSES", "STATUS_CODES", "SimulationSettings", "UNSETTLED",
           "add_steps_taken", "batch_key", "classify", "controller_key", "disturbances_from_configs", "impulse_force",
           "integrate_held_input", "open_loop_settings", "per_group_keys", "plan_from_configs", "quiet_disturbances",
           "settings_from_config", "shared_key", "simulate", "simulate_configs", "simulate_groups", "simulated_plant",
           "start", "steps_taken", "time_series_columns", "whole_periods", "whole_steps"]
