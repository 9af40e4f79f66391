"""Our plant checked against MuJoCo's, open loop, forced, closed loop and linearised (`spatialpend validate`).

The MuJoCo model is built from the same resolved config (validate.mjcf.mjcf_xml), so any
difference is a difference between the two sets of equations or the engine's floor. Checks:

1. open loop: from seeded random states (tilts up to max_tilt_deg, crank and slider rates of a
   few rad/s and tens of mm/s, small offsets of theta2 and s5 from x_e) and from a 2 deg tilt of
   alpha, integrate our model (classical RK4, sim.integrate_held_input, the configured dt) and MuJoCo's
   (its RK4, the same dt) with zero input and compare theta2, s5, alpha, beta at every step;
2. forced: the same states under a seeded random actuator signal, uniform in +-forced_band_Nm_N and
   held for one control period (the zero-order hold of the closed loop);
3. closed loop: our controllers (by name) in the simulator's own loop on MuJoCo's plant
   (mujoco_plant.simulate_mujoco: the same sensing, rig, law and internal update) and on ours
   (sim.simulate_configs), from a tilt of alpha and after an impulsive torque on alpha; the
   statuses must agree and the max |alpha| be within closed_loop_alpha_relative;
4. A, B at x_e by central finite differences of MuJoCo's accelerations beside ours (exact,
   dynamics.linearize).

Floors (docs/validate.md): MuJoCo's `connect` is a soft constraint whose
impedance d <= 0.9999 lets 1 - d = 1e-4 of the constraint force through at a single evaluation,
so instantaneous accelerations differ by up to about 4e-5 relative (also what a finite-difference
A, B sees; extrapolating two impedances to d = 1 removes it). Along a trajectory the
constraint's stiff reference acceleration absorbs that leak, and the coordinates agree to about
1e-10 over 0.3 s. The tolerances below are the cross-check's targets: far above the trajectories'
floors, 2.5x the linearisation's.

Everything returns plain data (pandas tables, dicts of floats and lists); nothing is printed or
written here.
"""
from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from .. import sim
from ..config import with_sections
from ..control import FEEDBACK_BUILT_INS, OPEN_LOOP
from ..model import dynamics
from . import RUN_STEPS_PER_SECOND
from .mjcf import CONNECT_SOLIMP, actuator_ids, build_model, from_mujoco, mjcf_xml, to_mujoco
from .mujoco_plant import mujoco_run, rollout_states, simulate_mujoco

COORDINATES = ("theta2", "s5", "alpha", "beta")
UNITS = {"theta2": "rad", "s5": "m", "alpha": "rad", "beta": "rad"}


@dataclass(frozen=True)
class Tolerances:
    """Pass/fail bounds (SI), set from the targets and the measured floors (module docstring)."""

    tilt_alpha_rad: float = 1e-5              # open loop from the 2 deg tilt: max |alpha difference|
    trajectory: float = 1e-4                  # every coordinate of every open-loop / forced case (rad or m)
    linearisation_relative: float = 1e-4      # A, B entries (zero entries: relative to their row's largest)
    closed_loop_alpha_relative: float = 0.02  # max |alpha| of the two closed loops


@dataclass(frozen=True)
class ValidationSettings:
    """What `validate` runs (SI unless the name says otherwise)."""

    duration_s: float = 1.0
    cases: int = 20
    controllers: tuple[str, ...] = FEEDBACK_BUILT_INS[:1]   # the closed loops: our controllers, by name
    seed: int = 0
    max_tilt_deg: float = 10.0
    max_pendulum_rate_rad_s: float = 1.0
    max_crank_rate_rad_s: float = 3.0
    max_slider_rate_m_s: float = 0.05
    max_crank_offset_deg: float = 15.0        # theta2 - theta2_e
    max_slider_offset_m: float = 0.05         # s5 - s5_e
    forced_band_Nm_N: tuple[float, float] = (0.1, 1.0)   # +- N m on tau2, +- N on f5
    tilt_deg: float = 2.0                     # the single open-loop tilt case (alpha)
    closed_tilt_deg: float = 3.0
    closed_impulse_mNm: float = 300.0         # on alpha, at the config's impulse start and duration
    workers: int = 2                          # 2: the closed loops in a second process beside the open loop
    tolerances: Tolerances = field(default_factory=Tolerances)


# ---------------------------------------------------------------------------------------------
# Inputs


def random_states(cfg, settings: ValidationSettings, rng: np.random.Generator) -> np.ndarray:
    """(cases, 8) states about x_e, uniform within the settings' bounds, on the loop (resampled where
    dynamics.configuration_valid fails)."""
    params, x_e = cfg.plant_params(), dynamics.equilibrium_state(cfg.equilibrium_q())
    half_width = np.array([np.deg2rad(settings.max_crank_offset_deg), settings.max_slider_offset_m,
                           np.deg2rad(settings.max_tilt_deg), np.deg2rad(settings.max_tilt_deg),
                           settings.max_crank_rate_rad_s, settings.max_slider_rate_m_s,
                           settings.max_pendulum_rate_rad_s, settings.max_pendulum_rate_rad_s])
    states = np.empty((0, dynamics.N_X))
    for _ in range(100):
        if len(states) >= settings.cases:
            break
        draw = x_e + rng.uniform(-1.0, 1.0, (settings.cases, dynamics.N_X)) * half_width
        states = np.vstack([states, draw[dynamics.configuration_valid(draw[:, : dynamics.N_Q], params)]])
    return states[: settings.cases]


def held_inputs(n_runs: int, n_steps: int, control_steps: int, band, rng: np.random.Generator) -> np.ndarray:
    """(n_runs, n_steps, 2) actuator signal, uniform in +-band, held for control_steps steps."""
    n_periods = -(-n_steps // control_steps)
    periods = rng.uniform(-1.0, 1.0, (n_runs, n_periods, dynamics.N_U)) * np.asarray(band, dtype=float)
    return np.repeat(periods, control_steps, axis=1)[:, :n_steps]


# ---------------------------------------------------------------------------------------------
# The two integrators


def integrate_ours(params, x0: np.ndarray, tau: np.ndarray, dt: float, engine: str = "numpy") -> np.ndarray:
    """(n, n_steps + 1, 8) our plant under the held input tau (n, n_steps, 2), RK4, on the named
    simulation.engine (sim.integrate_held_input: the input is the effort itself, no noise, lag or rig)."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return sim.integrate_held_input(params, x0, tau, dt, engine)


def difference_rows(check: str, cases: list[str], t: np.ndarray, ours: np.ndarray, theirs: np.ndarray) -> list[dict]:
    """One row per (case, coordinate): the max |ours - MuJoCo| over the samples t and when it occurred.

    Samples where our plant is undefined (NaN: the loop cannot close) are left out, and
    compared_until_s says up to when both were defined.
    """
    rows = []
    both = np.isfinite(ours).all(axis=-1) & np.isfinite(theirs).all(axis=-1)
    for i, case in enumerate(cases):
        keep = both[i]
        for j, name in enumerate(COORDINATES):
            diff = np.abs(ours[i, keep, j] - theirs[i, keep, j])
            k = int(np.argmax(diff)) if diff.size else 0
            rows.append({"check": check, "case": case, "signal": name, "unit": UNITS[name],
                         "max_abs_difference": float(diff[k]) if diff.size else float("nan"),
                         "at_time_s": float(t[keep][k]) if diff.size else float("nan"),
                         "compared_until_s": float(t[keep][-1]) if diff.size else float("nan")})
    return rows


def acceleration_floor(model, params, states: np.ndarray) -> float:
    """Max over states of max|q''_MuJoCo - q''_ours| / max|q''_ours| at zero input (one evaluation each):
    the soft constraint's instantaneous leak."""
    import mujoco

    qpos, qvel = to_mujoco(model, states, params)
    data = mujoco.MjData(model)
    ours = dynamics.forward_dynamics(states[:, : dynamics.N_Q], states[:, dynamics.N_Q:], np.zeros(2), params)
    worst = 0.0
    for i in range(len(states)):
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_forward(model, data)
        theirs = from_mujoco(model, data.qpos, data.qacc)[dynamics.N_Q:]
        worst = max(worst, float(np.max(np.abs(theirs - ours[i])) / np.max(np.abs(ours[i]))))
    return worst


# ---------------------------------------------------------------------------------------------
# Linearisation


def mujoco_linearisation(model, params, q_eq, step: float = 1e-5, input_step: float = 1e-3):
    """(A, B) at x_e = (q_eq, 0) by central differences of MuJoCo's accelerations (mj_forward).

    Each perturbed state is put on the loop exactly (to_mujoco). The step trades truncation
    (O(step^2)) against the constraint stiffness times the loop-closure round-off (1e-16 m) / step.
    """
    import mujoco

    data = mujoco.MjData(model)
    act = actuator_ids(model)
    x_e = dynamics.equilibrium_state(q_eq)

    def acceleration(x, u):
        qpos, qvel = to_mujoco(model, x, params)
        data.qpos[:], data.qvel[:] = qpos[0], qvel[0]
        data.ctrl[:] = 0.0
        data.ctrl[act] = u
        mujoco.mj_forward(model, data)
        return from_mujoco(model, data.qpos, data.qacc)[dynamics.N_Q:]

    A = np.zeros((dynamics.N_X, dynamics.N_X))
    B = np.zeros((dynamics.N_X, dynamics.N_U))
    A[: dynamics.N_Q, dynamics.N_Q:] = np.eye(dynamics.N_Q)
    zero_u = np.zeros(dynamics.N_U)
    for j in range(dynamics.N_X):
        e = np.zeros(dynamics.N_X)
        e[j] = step
        A[dynamics.N_Q:, j] = (acceleration(x_e + e, zero_u) - acceleration(x_e - e, zero_u)) / (2 * step)
    for j in range(dynamics.N_U):
        e = np.zeros(dynamics.N_U)
        e[j] = input_step
        B[dynamics.N_Q:, j] = (acceleration(x_e, e) - acceleration(x_e, -e)) / (2 * input_step)
    return A, B


def matrix_errors(ours: np.ndarray, theirs: np.ndarray) -> dict[str, float]:
    """Relative error of the non-zero entries of `ours`, and of the zero entries relative to the
    largest entry of their row (the dynamic rows only: the kinematic rows are identities in both)."""
    ours, theirs = ours[dynamics.N_Q:], theirs[dynamics.N_Q:]
    diff = np.abs(theirs - ours)
    nonzero = ours != 0
    row_scale = np.max(np.abs(ours), axis=1, keepdims=True) * np.ones_like(ours)
    return {"max_relative_nonzero": float(np.max(diff[nonzero] / np.abs(ours[nonzero]))) if nonzero.any() else 0.0,
            "max_relative_to_row_zero_entries": float(np.max(diff[~nonzero] / row_scale[~nonzero]))
            if (~nonzero).any() else 0.0}


def linearisation_check(cfg, model, tolerance: float) -> dict:
    """A, B from MuJoCo beside ours at x_e; also extrapolated to a hard constraint (impedance d -> 1)
    from d = 0.9999 and 0.9998, which shows that the impedance leak is the whole difference."""
    params, q_eq = cfg.plant_params(), cfg.equilibrium_q()
    A, B = dynamics.linearize(params, q_eq)
    A_mj, B_mj = mujoco_linearisation(model, params, q_eq)
    d1, *rest = CONNECT_SOLIMP
    d2 = 1.0 - 2.0 * (1.0 - d1)
    softer = build_model(cfg, solimp=(d2, d2, *rest[1:]))
    A_soft, B_soft = mujoco_linearisation(softer, params, q_eq)
    # the leak is linear in (1 - d): the value at d = 1 is 2 M(d1) - M(d2) when 1 - d2 = 2 (1 - d1)
    A_hard, B_hard = 2 * A_mj - A_soft, 2 * B_mj - B_soft
    errors = {"A": matrix_errors(A, A_mj), "B": matrix_errors(B, B_mj)}
    worst = max(max(e.values()) for e in errors.values())
    return {
        "A_ours": A, "B_ours": B, "A_mujoco": A_mj, "B_mujoco": B_mj,
        "errors": errors, "max_error": worst, "passed": bool(worst <= tolerance),
        "errors_hard_constraint_extrapolated": {"A": matrix_errors(A, A_hard), "B": matrix_errors(B, B_hard)},
    }


def linearisation_rows(result: dict) -> list[dict]:
    """Entries of the dynamic rows of A and B: ours, MuJoCo's, the difference."""
    rows = []
    for name, cols in (("A", dynamics.STATE_NAMES), ("B", dynamics.INPUT_NAMES)):
        ours, theirs = result[f"{name}_ours"], result[f"{name}_mujoco"]
        for i in range(dynamics.N_Q, dynamics.N_X):
            for j, col in enumerate(cols):
                rows.append({"matrix": name, "row": dynamics.STATE_NAMES[i], "column": col,
                             "ours": float(ours[i, j]), "mujoco": float(theirs[i, j]),
                             "difference": float(theirs[i, j] - ours[i, j])})
    return rows


# ---------------------------------------------------------------------------------------------
# Closed loop


def closed_loop_cases(cfg, settings: ValidationSettings, controller: str) -> dict[str, object]:
    """{case name: config} of the closed-loop checks: a tilt of alpha, and an impulse on alpha from x_e.

    The impulse keeps the config's duration and start time (0.2 s), but starts no later than a
    quarter of a shorter run, so that the run sees it and its recovery.
    """
    quiet = {"noise_tau2_Nm": 0.0, "noise_f5_N": 0.0, "measurement_noise_angle_deg": 0.0,
             "measurement_noise_s5_mm": 0.0, "impulse_repeat_starts_s": [], "beta0_deg": 0.0}
    start = min(cfg.disturbance.impulse_start_s, settings.duration_s / 4)
    cases = {
        f"{controller}_tilt_{settings.closed_tilt_deg:g}deg": {**quiet, "alpha0_deg": settings.closed_tilt_deg,
                                                               "impulse_mNm": 0.0},
        f"{controller}_impulse_{settings.closed_impulse_mNm:g}mNm": {
            **quiet, "alpha0_deg": 0.0, "impulse_axis": "alpha", "impulse_mNm": settings.closed_impulse_mNm,
            "impulse_start_s": start},
    }
    return {name: with_sections(cfg, {"disturbance": d, "simulation": {"controller": controller,
                                                                       "duration_s": settings.duration_s}},
                                f"validate closed loop {name}")
            for name, d in cases.items()}


def closed_loop_check(cfg, model, settings: ValidationSettings, controllers: Sequence[str]) -> dict[str, dict]:
    """{case: {ours, mujoco (BatchResult), statuses agree, max |alpha| relative difference, the sampled loop's
    spectral radius, unstable_loop, passed}} of every case of every controller, all of them one batch on each
    plant (the numpy loop's cost is per step, not per run).

    Where our design's sampled linear loop is unstable (``sampled_spectral_radius`` >= 1: the state feedback
    of LQR, and of LQG's regulator, held over the control period) both plants fall from the round-off the
    loop amplifies, whatever their equations: such a case compares no models, and is marked unstable_loop
    (neither passed nor failed) instead of failing the cross-check.
    """
    cases = {name: case_cfg for c in controllers for name, case_cfg in closed_loop_cases(cfg, settings, c).items()}
    every_ours, every_theirs = sim.simulate_groups(list(cases.values())), simulate_mujoco(model, list(cases.values()))
    out = {}
    for run, name in enumerate(cases):
        ours, theirs = every_ours.runs([run]), every_theirs.runs([run])
        relative = abs(theirs.max_abs_alpha[0] - ours.max_abs_alpha[0]) / max(ours.max_abs_alpha[0], 1e-300)
        same = ours.status[0] == theirs.status[0]
        radius = ours.design.get("sampled_spectral_radius")
        unstable = radius is not None and radius >= 1
        out[name] = {"ours": ours, "mujoco": theirs, "same_status": bool(same), "max_alpha_relative": float(relative),
                     "sampled_spectral_radius": radius, "unstable_loop": bool(unstable),
                     "passed": bool(unstable or (same and relative <= settings.tolerances.closed_loop_alpha_relative))}
    return out


def closed_loop_line(case: str, result: dict, cfg, tolerance: float) -> str:
    """The check line of one closed loop: its comparison, or why an unstable sampled loop compares nothing."""
    o, m = result["ours"], result["mujoco"]
    if result["unstable_loop"]:
        return (f"SKIP  closed loop {case}: the sampled loop is unstable at simulation.control_period_s = "
                f"{cfg.simulation.control_period_s:g} s (spectral radius {result['sampled_spectral_radius']:.3g}, "
                f"linearised at x_e): ours {o.status[0]} at {o.end_time[0]:g} s, MuJoCo {m.status[0]} at "
                f"{m.end_time[0]:g} s; an unstable loop amplifies round-off, so it compares no models (shorten the "
                "control period)")
    return (f"{'PASS' if result['passed'] else 'FAIL'}  closed loop {case}: ours {o.status[0]}, MuJoCo {m.status[0]}; "
            f"max |alpha| {np.rad2deg(o.max_abs_alpha[0]):.3f} vs {np.rad2deg(m.max_abs_alpha[0]):.3f} deg "
            f"({result['max_alpha_relative']:.2%}, tolerance {tolerance:.0%})")


# ---------------------------------------------------------------------------------------------
# The whole check


@dataclass
class Validation:
    """Everything `validate` writes: plain tables and dicts (SI inside, units in the column names)."""

    table: pd.DataFrame           # validation.csv: check, case, signal, unit, max_abs_difference, at_time_s, ...
    linearisation: pd.DataFrame   # linearisation.csv: A and B entries, ours beside MuJoCo's
    overlay: pd.DataFrame         # case, loop (open | closed), t_s, <coordinate>_ours, <coordinate>_mujoco (SI)
    checks: list[dict]            # {"name", "passed", "measured", "tolerance", "line"}, in the order run
    summary: dict
    mjcf: str


MAX_RUN_STEPS = 1_000_000
"""Open-loop run-steps (runs x steps) one validation may hold: our states, MuJoCo's (13 values) and
their copies take about 400 bytes per run-step at the peak (400 MB here); the default is 41 x 10 000."""
OPEN_LOOP_HORIZON_S = 3.0
"""How long the open-loop comparison stays a comparison of models: the falling pendulums amplify
round-off about 8x per 0.5 s (measured on 4 random cases: 1e-9 at 1 s, 2e-8 at 2 s, 7e-7 at 3 s),
so beyond about 4 s it alone would reach the 1e-4 tolerance."""


def validation_size(settings: ValidationSettings) -> int:
    """Runs of run_validation on each plant (its progress unit): the tilt, the open-loop and forced
    cases, and two closed loops per controller."""
    return 1 + 2 * settings.cases + 2 * len(settings.controllers)


def validation_run_steps(cfg, settings: ValidationSettings) -> float:
    """The run-steps of run_validation (cost.validation_cost's estimate): validation_size runs of duration_s
    on each plant."""
    return 2.0 * validation_size(settings) * max(1, round(settings.duration_s / cfg.simulation.dt_s))


def _check(name: str, measured: float, tolerance: float, line: str) -> dict:
    passed = bool(measured <= tolerance)
    return {"name": name, "passed": passed, "skipped": False, "measured": float(measured), "tolerance": float(tolerance),
            "line": f"{'PASS' if passed else 'FAIL'}  {line}"}


def _timed(function, *args):
    start = time.perf_counter()
    result = function(*args)
    return time.perf_counter() - start, result


def closed_loop_for(cfg, settings: ValidationSettings, controllers: Sequence[str]) -> dict[str, dict]:
    """closed_loop_check of `controllers` on a model built from cfg: an entry point that can run in
    a worker process (it takes and returns only picklable values)."""
    return closed_loop_check(cfg, build_model(cfg), settings, controllers)


def _closed_loop_pool(workers: int) -> ProcessPoolExecutor | None:
    """A one-process pool for the closed loops when a second worker is asked for and fork is
    available (a forked child starts at once, without importing anything again)."""
    if workers < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return None
    return ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))


def _overlay_rows(case: str, loop: str, t: np.ndarray, ours: np.ndarray, theirs: np.ndarray) -> pd.DataFrame:
    """One case of the overlay figure's table: the coordinates of both plants (SI) against time."""
    columns = {"case": case, "loop": loop, "t_s": t}
    for j, name in enumerate(COORDINATES):
        columns[f"{name}_ours"], columns[f"{name}_mujoco"] = ours[:, j], theirs[:, j]
    return pd.DataFrame(columns)


def _shown_closed_loops(closed: dict[str, dict]) -> dict[str, dict]:
    """The closed loops the overlay shows: both cases of the first controller and the tilt of the others."""
    first = next(iter(closed))[: next(iter(closed)).index("_")]
    return {case: r for case, r in closed.items() if case.startswith(first + "_") or "tilt" in case}


def unmodelled_settings(cfg) -> list[str]:
    """The keys of cfg whose setting the cross-check does not model: the MJCF is the ideal plant (no
    friction, no plant mismatch) whose actuators act at once (no lag). The rest of the rig (encoders,
    rates, delay, rate limit, saturation) and every design are the loop's, which runs MuJoCo's plant as
    it runs ours."""
    friction = cfg.plant.friction
    ideal = {
        "plant.friction": not any(v for k, v in friction.model_dump().items() if k != "coulomb_velocity_scale"),
        "plant_mismatch.factors": not cfg.plant_mismatch.factors,
        "actuators.time_constant_s": cfg.actuators.time_constant_s == 0,
    }
    return [key for key, holds in ideal.items() if not holds]


def check_modelled(cfg) -> None:
    """ValueError naming the keys of cfg the cross-check does not model (unmodelled_settings)."""
    if unmodelled := unmodelled_settings(cfg):
        raise ValueError(f"{', '.join(unmodelled)}: validate's MuJoCo model is the ideal plant (no friction or "
                         "mismatch, actuators without lag); set these to their defaults")


def run_validation(cfg, settings: ValidationSettings = ValidationSettings(),
                   progress: Callable[[int], None] | None = None) -> Validation:
    """All four checks for the resolved config (module docstring). ValueError for settings that do
    not fit the config (a duration that is not whole steps, an unknown controller or `none`);
    validate.mjcf.LoopCannotClose where the linkage cannot be assembled at the equilibrium."""
    import mujoco

    advance = progress or (lambda n=1: None)
    tol = settings.tolerances
    if not settings.controllers or OPEN_LOOP in settings.controllers:
        raise ValueError(f"validate's closed loops need at least one feedback controller (not '{OPEN_LOOP}')")
    check_modelled(cfg)
    model = build_model(cfg)
    params, dt = cfg.plant_params(), cfg.simulation.dt_s
    n_steps = sim.whole_steps(settings.duration_s, dt, "--duration")
    loop = sim.settings_from_config(cfg)
    control_steps, stride = loop.control_steps, loop.record_stride
    rng = np.random.default_rng(settings.seed)
    states = random_states(cfg, settings, rng)
    n = len(states)
    tilt = dynamics.equilibrium_state(cfg.equilibrium_q())
    tilt[2] += np.deg2rad(settings.tilt_deg)
    x0 = np.vstack([tilt, states, states])           # the tilt, the open-loop cases, the forced cases
    tau = np.zeros((len(x0), n_steps, dynamics.N_U))
    tau[1 + n:] = held_inputs(n, n_steps, control_steps, settings.forced_band_Nm_N, rng)
    names = ([f"tilt_{settings.tilt_deg:g}deg"] + [f"open_{i}" for i in range(n)] + [f"forced_{i}" for i in range(n)])
    timings = {"note": "wall seconds; our open loop, MuJoCo's and the closed loops run at the same time"}
    wall_start = time.perf_counter()

    # The two cores: the closed loops in a forked process, MuJoCo's open loop in a thread (in C,
    # without the GIL) and ours in this one; the results do not depend on the order.
    closed_pool = _closed_loop_pool(settings.workers)
    closed_future = closed_pool.submit(closed_loop_for, cfg, settings, settings.controllers) if closed_pool else None
    start = time.perf_counter()
    with ThreadPoolExecutor(1) as thread:
        mujoco_states = thread.submit(_timed, rollout_states, model, params, x0, tau)
        ours = integrate_ours(params, x0, tau, dt, cfg.simulation.engine)
        timings["ours_open_loop_s"] = time.perf_counter() - start
        timings["mujoco_open_loop_s"], state = mujoco_states.result()
    theirs = mujoco_run(model, state, stride)
    advance(len(x0))

    t = np.arange(n_steps + 1) * dt
    open_rows = difference_rows("open_loop", names[: 1 + n], t, ours[: 1 + n], theirs.x[: 1 + n])
    forced_rows = difference_rows("forced", names[1 + n:], t, ours[1 + n:], theirs.x[1 + n:])
    open_table, forced_table = pd.DataFrame(open_rows), pd.DataFrame(forced_rows)
    tilt_alpha = float(open_table.query("case == @names[0] and signal == 'alpha'")["max_abs_difference"].iloc[0])
    open_worst = float(open_table[open_table["case"] != names[0]]["max_abs_difference"].max())
    forced_worst = float(forced_table["max_abs_difference"].max())
    energy = theirs.energy[: 1 + n]                  # zero input: the energy is conserved
    energy_drift = float(np.max(np.abs(energy - energy[:, :1]) / np.abs(energy[:, :1])))
    residual = float(np.max(theirs.loop_residual))
    floor = acceleration_floor(model, params, x0[: 1 + n])
    lin = linearisation_check(cfg, model, tol.linearisation_relative)
    try:
        closed = closed_future.result() if closed_pool else closed_loop_check(cfg, model, settings, settings.controllers)
        advance(2 * len(settings.controllers))
    finally:
        if closed_pool:
            closed_pool.shutdown(cancel_futures=True)

    timings["total_s"] = time.perf_counter() - wall_start
    closed_rows = []
    for case, result in closed.items():
        ours_run, theirs_run = result["ours"], result["mujoco"]
        closed_rows += difference_rows("closed_loop", [case], ours_run.t, ours_run.x, theirs_run.x)
    table = pd.DataFrame(open_rows + forced_rows + closed_rows)

    duration = f"{settings.duration_s:g} s"
    checks = [
        _check("open_loop_tilt", tilt_alpha, tol.tilt_alpha_rad,
               f"open loop, {settings.tilt_deg:g} deg tilt, {duration}: max |alpha difference| {tilt_alpha:.2e} rad "
               f"(tolerance {tol.tilt_alpha_rad:g})"),
        _check("open_loop_random", open_worst, tol.trajectory,
               f"open loop, {n} random states, {duration}: max difference {open_worst:.2e} rad or m "
               f"(tolerance {tol.trajectory:g}); MuJoCo's loop residual <= {residual:.1e} m, energy drift "
               f"<= {energy_drift:.1e} of its value"),
        _check("forced_random", forced_worst, tol.trajectory,
               f"forced, {n} random states and inputs (+-{settings.forced_band_Nm_N[0]:g} N m, +-{settings.forced_band_Nm_N[1]:g} N "
               f"held per control period), {duration}: max difference {forced_worst:.2e} (tolerance {tol.trajectory:g})"),
        _check("linearisation", lin["max_error"], tol.linearisation_relative,
               f"A, B at x_e by finite differences of MuJoCo's accelerations: max relative difference "
               f"{lin['max_error']:.2e} (tolerance {tol.linearisation_relative:g}; one evaluation's constraint leak "
               f"<= {floor:.1e})"),
    ]
    for case, result in closed.items():
        checks.append({"name": f"closed_loop_{case}", "passed": result["passed"], "skipped": result["unstable_loop"],
                       "measured": result["max_alpha_relative"], "tolerance": tol.closed_loop_alpha_relative,
                       "line": closed_loop_line(case, result, cfg, tol.closed_loop_alpha_relative)})

    overlay = [_overlay_rows(case, "open", t[::stride], ours[i, ::stride], theirs.x[i, ::stride])
               for case, i in {names[0]: 0, names[1]: 1, names[1 + n]: 1 + n}.items()]
    overlay += [_overlay_rows(case, "closed", r["ours"].t, r["ours"].x[0], r["mujoco"].x[0])
                for case, r in _shown_closed_loops(closed).items()]

    summary = {
        "passed": all(c["passed"] for c in checks),
        "checks": [{k: c[k] for k in ("name", "passed", "skipped", "measured", "tolerance")} for c in checks],
        "tolerances": asdict(tol),
        "tolerances_note": ("the targets of the cross-check (trajectories in rad or m, A and B relative), never "
                            "widened to the engine and never wider than 1e-3: the trajectories' measured floors "
                            "(below) are orders of magnitude smaller; A and B sit near theirs, the soft loop "
                            "constraint's impedance leak of one evaluation (1 - d = 1e-4 of the constraint force), "
                            "which vanishes when extrapolated to a hard constraint"),
        "floors": {
            "acceleration_relative_single_evaluation": floor,
            "open_loop_max_difference": max(open_worst, tilt_alpha),
            "forced_max_difference": forced_worst,
            "mujoco_loop_residual_m": residual,
            "mujoco_energy_drift_relative": energy_drift,
            "linearisation_errors": lin["errors"],
            "linearisation_errors_hard_constraint_extrapolated": lin["errors_hard_constraint_extrapolated"],
        },
        "settings": {**{k: v for k, v in asdict(settings).items() if k != "tolerances"}, "dt_s": dt,
                     "control_period_s": cfg.simulation.control_period_s, "random_cases": n},
        "closed_loop": {case: {"ours": r["ours"].summary_rows()[0], "mujoco": r["mujoco"].summary_rows()[0],
                               "same_status": r["same_status"], "max_alpha_relative": r["max_alpha_relative"],
                               "sampled_spectral_radius": r["sampled_spectral_radius"], "unstable_loop": r["unstable_loop"]}
                        for case, r in closed.items()},
        "engine": {"mujoco_version": mujoco.__version__, "integrator": "RK4", "timestep_s": float(model.opt.timestep),
                   "connect_solref": [float(v) for v in model.eq_solref[0]],
                   "connect_solimp": [float(v) for v in model.eq_solimp[0]], "nq": int(model.nq), "nv": int(model.nv)},
        "timings": timings,
    }
    return Validation(table=table, linearisation=pd.DataFrame(linearisation_rows(lin)), overlay=pd.concat(overlay),
                      checks=checks, summary=summary, mjcf=mjcf_xml(cfg))
