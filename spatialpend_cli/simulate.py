"""Batched fixed-step RK4 closed loop of the nonlinear plant, with disturbances and run statuses (section 4).

One call integrates a batch of runs that share the controller and the simulation settings and
differ in their disturbances and, where a config's `plant_mismatch` section says so, in their
plant: the controller is designed on the model (`plant`, `mechanism`), each run integrates its
own plant (simulated_plant), and parameters that differ between runs are (n,)
arrays of dynamics.PlantParams (dynamics.per_run_plant; `select` follows the shrinking set of
runs still integrated). The state of every run is x = [q, q'] in
dynamics.STATE_NAMES order; the plant is eq 16, q'' = M(q)^-1 (Q - C(q, q')), with the
generalised force Q = [tau2 + noise, f5 + noise, impulse on alpha, impulse on beta].

Time stepping
- Classical RK4 with a fixed step dt. The controller's continuous internal state (the Kalman
  estimate of a continuous filter) and the actuator lag are integrated in the same RK4 step as
  the plant (eqs 28-30); a discrete controller's internal state jumps at the control instants.
- The control law is evaluated at the start of each control period (a multiple of dt) and held
  (zero-order hold) until the next; measurement and actuator noise are drawn at the same
  instants and held for one control period (NOTES item 9). Between the plant and the law sits
  the rig (rig.py, docs/RIG.md): encoder quantisation, the rate estimate, the computation delay,
  rate limit, saturation and the actuator lag; friction (dynamics.friction_force) is part of the
  plant. All of them default to the paper's ideal, where they change nothing.
- The impulsive torque (NOTES item 5) is applied per step as its overlap with the step divided
  by dt, so the angular impulse (N m s) is exact even when the window does not fall on step
  boundaries; with dt = 1e-4 s the default 1 ms window at 0.2 s covers exactly 10 steps. Pushes
  (disturbance.pushes) are further windows of the same duration, each with its own torque.

Statuses (every run gets exactly one; the library never raises for a run):
- ``diverged``: a non-finite state where the plant itself was defined (overflow);
- ``left_workspace``: s5 outside mechanism.s5_range_mm, the loop cannot close (the dynamics
  returns NaN), dynamics.configuration_valid fails, or the control law is undefined there
  (near-singular M_pa / M_pp);
- ``fell``: |alpha| or |beta| beyond simulation.fall_angle_deg;
- ``stabilised``: none of those for the whole run, and both angles within
  simulation.settle_tolerance_deg of upright over the last simulation.settle_window_s;
- ``unsettled``: none of those either, but the angles were not yet within the tolerance over the
  last window (the run survived without settling; counts as not recovered).
A run that ends early is frozen (no longer integrated); its recorded samples after the end are
NaN and ``end_time`` says when it ended, so no NaN is unexplained.

Noise is seeded per run: each run draws from its own numpy Generators (actuator and measurement
streams spawned from SeedSequence(seed)), so a run's result does not depend on what else is in
the batch.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, fields, replace
from typing import Sequence

import numpy as np

from spatialpend_cli import engine, rig
from spatialpend_cli.control import Controller, build_controller
from spatialpend_cli.control.bank import ControllerBank

# the disturbances of a batch have a module of their own; simulate.<name> stays their address too
from spatialpend_cli.disturbances import (
    DISTURBANCE_NAMES,
    NOISE_CHUNK,
    Disturbances,
    NoiseStreams,
    disturbances_from_configs,
    impulse_force,
)
from spatialpend_cli.model import dynamics, kinematics

STABILISED, UNSETTLED, FELL, LEFT_WORKSPACE, DIVERGED = (
    "stabilised", "unsettled", "fell", "left_workspace", "diverged")
STATUSES = (STABILISED, UNSETTLED, FELL, LEFT_WORKSPACE, DIVERGED)
RUNNING_CODE = -1                  # status code of a run still being integrated (the engines' and MuJoCo's loop)
STATUS_CODES = {name: i for i, name in enumerate(STATUSES)}   # status -> code while integrating

_I_S5, _I_ALPHA, _I_BETA = (dynamics.STATE_NAMES.index(n) for n in ("s5", "alpha", "beta"))


def whole_steps(interval: float, dt: float, what: str) -> int:
    """`interval` as a whole number (>= 1) of steps dt; ValueError if it is not one."""
    n = int(round(interval / dt))
    if n < 1 or abs(n * dt - interval) > 1e-9 * max(interval, dt):
        raise ValueError(f"{what} = {interval:g} s is not a whole number of steps simulation.dt_s = {dt:g} s")
    return n


@dataclass(frozen=True)
class SimulationSettings:
    """What every run of a batch shares (SI). u_max is inf where there is no saturation."""

    dt: float
    n_steps: int
    control_steps: int             # zero-order hold: the law is evaluated every this many steps
    record_stride: int             # record every this many steps
    fall_angle: float
    settle_tolerance: float
    settle_window: float
    u_max: np.ndarray              # (2,) [tau2_max, f5_max]
    s5_range: tuple[float, float]
    rig: rig.RigSettings           # encoders, rates, delay, rate limit, lag (rig.py)

    @property
    def duration(self) -> float:
        return self.n_steps * self.dt

    def stabilised_definition(self) -> str:
        return (f"no fall (|alpha|, |beta| <= {np.rad2deg(self.fall_angle):g} deg), s5 within "
                f"[{self.s5_range[0] * 1e3:g}, {self.s5_range[1] * 1e3:g}] mm for the whole run, and both "
                f"|alpha|, |beta| <= {np.rad2deg(self.settle_tolerance):g} deg over the last "
                f"{self.settle_window:g} s of the {self.duration:g} s run")


def settings_from_config(cfg) -> SimulationSettings:
    """SimulationSettings from the `simulation` and `mechanism` sections.

    ValueError if the duration or the control period is not a whole number of steps dt; the
    record interval is rounded to whole steps.
    """
    s = cfg.simulation
    n_steps = whole_steps(s.duration_s, s.dt_s, "simulation.duration_s")
    u_max = np.array([np.inf if s.tau2_max_Nm is None else s.tau2_max_Nm,
                      np.inf if s.f5_max_N is None else s.f5_max_N])
    lo, hi = cfg.mechanism.s5_range_mm
    control_steps = whole_steps(s.control_period_s, s.dt_s, "simulation.control_period_s")
    return SimulationSettings(
        dt=s.dt_s, n_steps=n_steps, control_steps=control_steps,
        record_stride=min(n_steps, max(1, int(round(s.record_interval_s / s.dt_s)))),   # need not be exact
        fall_angle=np.deg2rad(s.fall_angle_deg), settle_tolerance=np.deg2rad(s.settle_tolerance_deg),
        settle_window=s.settle_window_s, u_max=u_max, s5_range=(lo * 1e-3, hi * 1e-3),
        rig=rig.rig_from_config(cfg, control_steps * s.dt_s))


def rk4_step(controller: ControllerBank, group, params, x, z, effort, u, actuator_noise, pendulum_torque,
             measurement_noise, rig_settings: rig.RigSettings, dt):
    """One classical RK4 step of plant, controller internal state and actuator lag together (eqs 16, 28-30).

    The applied command u, the actuator noise and pendulum_torque are held over the step
    (zero-order hold). The effort on the plant is u (no lag) or the lag state `effort` following
    u (rig.lag_derivative); the actuator noise adds to it. The estimator is told u and sees the
    measured output y = quantise(q + noise) at every stage. Returns (x_next, z_next,
    effort_next, undefined): undefined marks runs where the plant was undefined at some stage
    (NaN accelerations at a finite stage state whose loop cannot close or is near its tangent
    assembly). `group` says which of the bank's controllers each row belongs to; the rig settings
    are per row.
    """
    undefined = np.zeros(x.shape[0], dtype=bool)
    lag = rig_settings.lagged

    def derivative(xs, zs, es):
        # eq 16 with the generalised force [tau2, f5, torque on alpha, torque on beta]; NaN rows off the loop
        qdd = dynamics.forward_dynamics(xs[:, : dynamics.N_Q], xs[:, dynamics.N_Q :], es + actuator_noise, params,
                                        pendulum_torque)
        nan_rows = np.flatnonzero(np.isnan(qdd[:, 0]) & np.isfinite(xs).all(axis=1))
        if nan_rows.size:            # NaN from a valid configuration is a numerical blow-up (diverged)
            undefined[nan_rows] |= ~np.asarray(dynamics.configuration_valid(xs[nan_rows, : dynamics.N_Q],
                                                                            params.select(nan_rows)))
        y = rig.quantise(xs[:, : dynamics.N_Q] + measurement_noise, rig_settings.quantum)
        zd = controller.internal_derivative(group, y, u, zs)
        ed = rig.lag_derivative(es, u, rig_settings.time_constant) if lag else 0.0
        return np.concatenate([xs[:, dynamics.N_Q :], qdd], 1), zd, ed

    e = np.where((rig_settings.time_constant > 0)[:, None], effort, u) if lag else u
    k1x, k1z, k1e = derivative(x, z, e)
    k2x, k2z, k2e = derivative(x + 0.5 * dt * k1x, z + 0.5 * dt * k1z, e + 0.5 * dt * k1e)
    k3x, k3z, k3e = derivative(x + 0.5 * dt * k2x, z + 0.5 * dt * k2z, e + 0.5 * dt * k2e)
    k4x, k4z, k4e = derivative(x + dt * k3x, z + dt * k3z, e + dt * k3e)
    x_next = x + dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
    z_next = z + dt / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z)
    e_next = e + dt / 6.0 * (k1e + 2 * k2e + 2 * k3e + k4e) if lag else u
    engine.add_steps_taken(x.shape[0])      # one run-step per row, counted beside the compiled kernel's
    return x_next, z_next, e_next, undefined


def classify(x: np.ndarray, z: np.ndarray, undefined: np.ndarray, settings: SimulationSettings, params) -> np.ndarray:
    """Status code per run after a step: RUNNING_CODE, or the code of the reason it ends (see module doc)."""
    finite = np.isfinite(x).all(axis=1) & np.isfinite(z).all(axis=1)
    s5 = x[:, _I_S5]
    lo, hi = settings.s5_range
    with np.errstate(invalid="ignore"):
        outside = finite & ((s5 < lo) | (s5 > hi))
        invalid = np.zeros_like(finite)
        invalid[finite] = ~np.asarray(dynamics.configuration_valid(x[finite, : dynamics.N_Q], params.select(finite)),
                                      dtype=bool)
        fell = finite & (np.maximum(np.abs(x[:, _I_ALPHA]), np.abs(x[:, _I_BETA])) > settings.fall_angle)
    code = np.full(x.shape[0], RUNNING_CODE)
    code[fell] = STATUS_CODES[FELL]
    code[undefined | outside | invalid] = STATUS_CODES[LEFT_WORKSPACE]
    code[~finite & ~undefined] = STATUS_CODES[DIVERGED]
    return code


@dataclass
class BatchResult:
    """Outcome of one batch (contract: simulate.py). Angles in rad, times in s, efforts in N m / N.

    status: one of STATUSES per run; end_time: when the run ended (the duration if it survived);
    settling_time: from t = 0 to the last time either angle was outside the settle tolerance
    (NaN unless stabilised); rms_tau2, rms_f5: RMS of the applied command (after delay, rate
    limit and saturation, without the noise) over the run. When recorded: t (n_t,), x (n_runs,
    n_t, 8), u (n_runs, n_t, 2) the applied command held from each sample, effort (n_runs, n_t, 2)
    the effort on the plant without the noise (u itself without an actuator lag), y (n_runs, n_t,
    4) the measurement of the last control instant (quantised), disturbance (n_runs, n_t, 4) in
    DISTURBANCE_NAMES order, x_hat (n_runs, n_t, 8) or None; samples after end_time are NaN.
    """

    status: np.ndarray
    end_time: np.ndarray
    max_abs_alpha: np.ndarray
    max_abs_beta: np.ndarray
    settling_time: np.ndarray
    rms_tau2: np.ndarray
    rms_f5: np.ndarray
    stabilised_definition: str
    design: dict                   # the controller's designed quantities (Controller.design)
    t: np.ndarray | None = None
    x: np.ndarray | None = None
    u: np.ndarray | None = None
    disturbance: np.ndarray | None = None
    x_hat: np.ndarray | None = None
    y: np.ndarray | None = None
    effort: np.ndarray | None = None
    designs: list | None = None    # every group's design, when the runs had different controllers
    group: np.ndarray | None = None   # (n_runs,) index into designs

    def summary_rows(self) -> list[dict]:
        """One dict of plain floats / str per run (units in the keys)."""
        return [
            {"status": str(self.status[i]), "end_time_s": float(self.end_time[i]),
             "max_abs_alpha_rad": float(self.max_abs_alpha[i]), "max_abs_beta_rad": float(self.max_abs_beta[i]),
             "max_abs_alpha_deg": float(np.rad2deg(self.max_abs_alpha[i])),
             "max_abs_beta_deg": float(np.rad2deg(self.max_abs_beta[i])),
             "settling_time_s": float(self.settling_time[i]),
             "rms_tau2_Nm": float(self.rms_tau2[i]), "rms_f5_N": float(self.rms_f5[i])}
            for i in range(len(self.status))
        ]


@dataclass(frozen=True)
class RunPlan:
    """Per run: which of the bank's controllers drives it, its control period in steps and its rig."""

    group: np.ndarray              # (n,) index into ControllerBank.controllers
    control_steps: np.ndarray      # (n,) the law is evaluated every this many steps
    rig: rig.RigSettings           # n rows

    @staticmethod
    def uniform(settings: SimulationSettings, n_runs: int) -> "RunPlan":
        """Every run with the one controller and the settings' period and rig."""
        return RunPlan(np.zeros(n_runs, dtype=int), np.full(n_runs, settings.control_steps),
                       settings.rig.take(np.zeros(n_runs, dtype=int)))


@dataclass
class _Active:
    """The per-run arrays of the runs still being integrated (rows of the full batch in `rows`)."""

    rows: np.ndarray               # (m,) indices into the batch
    x: np.ndarray                  # (m, 8) plant state
    z: np.ndarray                  # (m, n_internal) controller internal state
    y: np.ndarray                  # (m, 4) measurement of the last control instant
    actuator: np.ndarray           # (m, 2) held actuator noise
    measurement: np.ndarray        # (m, 4) held measurement noise
    rig_state: rig.RigState
    group: np.ndarray              # (m,) the run's controller in the bank
    control_steps: np.ndarray      # (m,)
    rig: rig.RigSettings           # m rows
    plant: dynamics.PlantParams    # shared, or per run (m rows)

    def take(self, keep) -> "_Active":
        return _Active(self.rows[keep], self.x[keep], self.z[keep], self.y[keep], self.actuator[keep],
                       self.measurement[keep], self.rig_state.take(keep), self.group[keep], self.control_steps[keep],
                       self.rig.take(keep), self.plant.select(keep))

    def put(self, at: np.ndarray, part: "_Active") -> None:
        """Write `part` (the runs at positions `at`, after a control instant) back into these arrays."""
        for name in ("x", "z", "y", "actuator", "measurement"):
            getattr(self, name)[at] = getattr(part, name)
        for f in fields(rig.RigState):
            getattr(self.rig_state, f.name)[at] = getattr(part.rig_state, f.name)

    u = property(lambda self: self.rig_state.applied)   # the applied command


class _Recorder:
    """Samples of the runs every record_stride steps (NaN before a run's first and after its last)."""

    def __init__(self, n_runs: int, settings: SimulationSettings, controller: ControllerBank, with_estimate: bool):
        n_t = settings.n_steps // settings.record_stride + 1
        self.stride = settings.record_stride
        self.controller = controller
        self.t = np.arange(n_t) * settings.record_stride * settings.dt
        self.x = np.full((n_runs, n_t, dynamics.N_X), np.nan)
        self.u = np.full((n_runs, n_t, dynamics.N_U), np.nan)
        self.effort = np.full((n_runs, n_t, dynamics.N_U), np.nan)
        self.y = np.full((n_runs, n_t, dynamics.N_Q), np.nan)
        self.disturbance = np.full((n_runs, n_t, len(DISTURBANCE_NAMES)), np.nan)
        self.x_hat = np.full((n_runs, n_t, dynamics.N_X), np.nan) if with_estimate else None

    def sample(self, k: int, runs: _Active, impulse, u=None) -> None:
        """Record the state at step k (time k dt) of `runs`, with the command (default: the applied one)
        and the disturbance held from it."""
        if k % self.stride:
            return
        r, rows = k // self.stride, runs.rows
        self.x[rows, r], self.y[rows, r] = runs.x, runs.y
        self.u[rows, r] = runs.u if u is None else u
        self.effort[rows, r] = runs.rig_state.effort if u is None else u
        self.disturbance[rows, r] = np.concatenate([runs.actuator, impulse], 1)
        if self.x_hat is not None:
            self.x_hat[rows, r] = self.controller.state_estimate(runs.group, runs.z)


class _NoRecorder:
    t = x = u = disturbance = x_hat = y = effort = None

    def sample(self, *args, **kwargs) -> None:
        pass


def _control_instant(bank: ControllerBank, settings: SimulationSettings, runs: _Active, k: int,
                     t: float) -> tuple[_Active, np.ndarray]:
    """At instant t_k of `runs`: sense, update the controllers' internal state (k >= 1), compute the
    command and pass it through the rig. Returns (runs with the new measurement, internal state and
    rig state, the laws' commands c_k) -- c_k has NaN rows where a law is undefined."""
    y, x_seen, rig_state = rig.sense(runs.rig, runs.rig_state, runs.x, runs.measurement)
    z = runs.z if k == 0 else bank.internal_update(runs.group, y, rig_state.command, rig_state.applied, runs.z)
    command = bank.output(runs.group, t, y, x_seen, z)
    _, rig_state = rig.actuate(runs.rig, rig_state, command, settings.u_max)
    return replace(runs, z=z, y=y, rig_state=rig_state), command


def simulate_batch(controller: Controller | ControllerBank, params, settings: SimulationSettings, dist: Disturbances,
                   record: bool = True, plan: RunPlan | None = None,
                   initial_internal: np.ndarray | None = None, initial_rig: rig.RigState | None = None) -> BatchResult:
    """Integrate all runs of `dist` in closed loop with `controller` (module docstring for the rules).

    initial_internal (n, n_internal): the controllers' internal state at t = 0, in place of what
    their initial_internal(y0) gives (a state to start from, such as an estimate that is off).

    `plan` (default: every run with the one controller, the settings' control period and rig) lets
    the runs of one batch differ in controller, control period and rig: `controller` is then a
    ControllerBank and plan.group picks each run's controller. The runs still being integrated are
    `runs` (_Active), whose arrays shrink when runs end.
    `params` is the plant every run integrates, shared or per run (dynamics.per_run_plant); a per-run
    plant shrinks with `runs`. dist.x0 may be any full state (rates too); initial_internal (n, n_internal),
    if given, is the controllers' internal state at t = 0 in place of their initial_internal(y0);
    initial_rig, if given, is the rig's memory before the first instant (held (n, D, 2), D the batch's
    largest delay) in place of rig.initial_rig_state(y0, D): a run started inside a rig's loop (the
    last measurement and filtered rate, the commands in flight, the last applied command, the lag's
    output; engine.start takes the same).
    """
    n, dt = dist.n_runs, settings.dt
    bank = controller if isinstance(controller, ControllerBank) else ControllerBank([controller])
    plan = RunPlan.uniform(settings, n) if plan is None else plan
    noise = NoiseStreams(dist)
    x = dist.x0.astype(float).copy()
    _, measurement0 = noise.period(0)
    y0 = rig.quantise(x[:, : dynamics.N_Q] + measurement0, plan.rig.quantum)
    z = bank.initial_internal(plan.group, y0) if initial_internal is None else np.array(initial_internal, dtype=float)
    if z.shape != (n, bank.n_internal):
        raise ValueError(f"initial_internal of shape {z.shape}: the controllers' internal state is ({n}, {bank.n_internal})")
    recorder = _Recorder(n, settings, bank, bank.estimates_state) if record else _NoRecorder()
    memory = rig.initial_rig_state(y0, plan.rig.max_delay) if initial_rig is None else rig.copied_state(initial_rig)
    if memory.held.shape != (n, plan.rig.max_delay, dynamics.N_U):
        raise ValueError(f"initial_rig.held of shape {memory.held.shape}: the rig's commands in flight are "
                         f"({n}, {plan.rig.max_delay}, {dynamics.N_U})")
    runs = _Active(np.arange(n), x, z, y0, np.zeros((n, dynamics.N_U)), measurement0, memory, plan.group,
                   plan.control_steps, plan.rig, params)

    code = np.full(n, RUNNING_CODE)
    end_time = np.full(n, settings.duration)
    max_alpha, max_beta = np.abs(x[:, _I_ALPHA]), np.abs(x[:, _I_BETA])
    last_outside = np.where(np.maximum(max_alpha, max_beta) > settings.settle_tolerance, 0.0, -np.inf)
    sum_u2, n_u = np.zeros((n, dynamics.N_U)), np.zeros(n)

    k = 0
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        while k < settings.n_steps and runs.rows.size:
            t = k * dt
            impulse = impulse_force(dist.impulse_windows[runs.rows], dist.impulse_torque[runs.rows], t, dt)
            due = np.flatnonzero(k % runs.control_steps == 0)
            if due.size:
                every = due.size == runs.rows.size
                part = runs if every else runs.take(due)
                part.actuator, part.measurement = noise.at(part.rows, k // part.control_steps)
                part, command = _control_instant(bank, settings, part, k, t)
                if every:
                    runs = part
                else:
                    runs.put(due, part)
                undefined_law = np.zeros(runs.rows.size, dtype=bool)   # near-singular M_pa / M_pp
                undefined_law[due] = ~np.isfinite(command).all(axis=1)
                if undefined_law.any():
                    ended = np.flatnonzero(undefined_law)
                    recorder.sample(k, runs.take(ended), impulse[ended],
                                    u=np.clip(command[undefined_law[due]], -settings.u_max, settings.u_max))
                    code[runs.rows[ended]], end_time[runs.rows[ended]] = STATUS_CODES[LEFT_WORKSPACE], t
                    runs, impulse = runs.take(~undefined_law), impulse[~undefined_law]
                    if not runs.rows.size:
                        break
            recorder.sample(k, runs, impulse)
            sum_u2[runs.rows] += runs.u**2
            n_u[runs.rows] += 1
            x_next, z_next, effort_next, undefined = rk4_step(
                bank, runs.group, runs.plant, runs.x, runs.z, runs.rig_state.effort, runs.u, runs.actuator, impulse,
                runs.measurement, runs.rig, dt)
            step_code = classify(x_next, z_next, undefined, settings, runs.plant)
            k += 1
            finite = np.isfinite(x_next).all(axis=1)
            alpha, beta = np.abs(x_next[:, _I_ALPHA]), np.abs(x_next[:, _I_BETA])
            rows = runs.rows
            max_alpha[rows[finite]] = np.maximum(max_alpha[rows[finite]], alpha[finite])
            max_beta[rows[finite]] = np.maximum(max_beta[rows[finite]], beta[finite])
            last_outside[rows[finite & (np.maximum(alpha, beta) > settings.settle_tolerance)]] = k * dt
            runs.x = np.where(finite[:, None], x_next, runs.x)  # an ended run keeps its last finite state
            runs.z = np.where(np.isfinite(z_next).all(axis=1)[:, None], z_next, runs.z)
            runs.rig_state.effort = effort_next
            ended = np.flatnonzero(step_code != RUNNING_CODE)
            if ended.size:                           # record the end state, so the series reaches end_time
                recorder.sample(k, runs.take(ended), impulse[ended])
                code[rows[ended]], end_time[rows[ended]] = step_code[ended], k * dt
                runs = runs.take(step_code == RUNNING_CODE)
        if runs.rows.size:                           # the final sample, with the last held command
            impulse = impulse_force(dist.impulse_windows[runs.rows], dist.impulse_torque[runs.rows],
                                    settings.duration, dt)
            recorder.sample(settings.n_steps, runs, impulse)

    survived = code == RUNNING_CODE
    settled = last_outside <= settings.duration - settings.settle_window + 1e-12
    code[survived & settled] = STATUS_CODES[STABILISED]
    code[survived & ~settled] = STATUS_CODES[UNSETTLED]
    settling_time = np.where(code == STATUS_CODES[STABILISED], np.maximum(last_outside, 0.0), np.nan)
    rms = np.sqrt(sum_u2 / np.maximum(n_u, 1)[:, None])
    designs = bank.designs()
    return BatchResult(
        status=np.array([STATUSES[c] for c in code]), end_time=end_time,
        max_abs_alpha=max_alpha, max_abs_beta=max_beta, settling_time=settling_time,
        rms_tau2=rms[:, 0], rms_f5=rms[:, 1], stabilised_definition=settings.stabilised_definition(),
        design=designs[0], t=recorder.t, x=recorder.x, u=recorder.u, disturbance=recorder.disturbance,
        x_hat=recorder.x_hat, y=recorder.y, effort=recorder.effort, designs=designs, group=plan.group)


def simulated_plant(cfg) -> dynamics.PlantParams:
    """The plant a run of `cfg` integrates: the model (cfg.plant_params()) scaled by its plant_mismatch factors."""
    return dynamics.scaled_plant(cfg.plant_params(), cfg.plant_mismatch.factors)


PER_RUN_SECTIONS = frozenset({"disturbance", "plant_mismatch"})   # may differ between the runs of a batch


def batch_key(cfg) -> str:
    """What the runs of one batch must share: every config section but the per-run ones (the
    disturbance and the plant mismatch) and the output section, which no run reads."""
    return json.dumps(cfg.model_dump(mode="json", exclude={*PER_RUN_SECTIONS, "output"}), sort_keys=True)


def simulate_configs(configs: Sequence, record: bool = True) -> BatchResult:
    """One batched run of `configs`, which must agree on everything but PER_RUN_SECTIONS (batch_key).

    The controller is designed once from configs[0] (simulation.controller) on the model and run on
    the engine simulation.engine names; each run integrates its own plant, the model with its
    plant_mismatch factors. ValueError if the configs disagree elsewhere or the time settings are
    not whole multiples of dt. (Runs that differ in controller, control period or rig:
    mixed_batches.simulate_groups.)
    """
    if not configs:
        raise ValueError("simulate_configs needs at least one config")
    base = configs[0]
    shared = batch_key(base)
    for i, cfg in enumerate(configs[1:], start=1):
        if batch_key(cfg) != shared:
            raise ValueError(f"config {i} differs from config 0 outside the {' and '.join(sorted(PER_RUN_SECTIONS))} sections")
    settings = settings_from_config(base)
    controller = build_controller(base.simulation.controller, base)
    dist = disturbances_from_configs(configs, np.asarray(base.equilibrium_q()))
    plant = dynamics.per_run_plant(simulated_plant(cfg) for cfg in configs)
    if base.simulation.engine == "compiled":        # the same loop compiled (engine/); numpy stays the reference
        fields = engine.simulate_batch(controller, plant, settings, dist, NoiseStreams(dist), record)
        if fields is not None:                      # None: no compiled form (the engine warned), run on numpy
            return BatchResult(**fields)
    return simulate_batch(controller, plant, settings, dist, record=record)


def time_series_columns(result: BatchResult, run: int, params, lag_s: float = 0.0) -> dict[str, np.ndarray]:
    """One recorded run as named columns in plot units (deg, mm, N m, N), up to its end time.

    States, the estimate (``*_hat``, where a filter runs), the measured coordinates (``*_measured``,
    quantised by the encoders), the applied command and the effort on the plant, the disturbance
    and the pivot position O_j in the plane (eqs 3-4). ``*_applied`` is the mean generalised force on
    the plant from each sample to the next (the log `spatialpend identify` reads): the effort, whose
    first-order lag of time constant lag_s (actuators.time_constant_s) approaches the held command over
    the interval, plus the actuator noise and excitation held there.
    """
    keep = result.t <= result.end_time[run] + 1e-12
    x, u, d = result.x[run, keep], result.u[run, keep], result.disturbance[run, keep]
    scale = {"theta2": np.rad2deg(1.0), "s5": 1e3, "alpha": np.rad2deg(1.0), "beta": np.rad2deg(1.0)}
    unit = {"theta2": "deg", "s5": "mm", "alpha": "deg", "beta": "deg"}
    columns = {"t_s": result.t[keep]}
    estimates = [] if result.x_hat is None else [("_hat", result.x_hat[run, keep])]
    for suffix, states in [("", x), *estimates]:
        for i, name in enumerate(dynamics.STATE_NAMES):
            coordinate = name.removesuffix("_dot")
            rate = name.endswith("_dot")
            label = f"{coordinate}{'_dot' if rate else ''}{suffix}_{unit[coordinate]}{'_s' if rate else ''}"
            columns[label] = states[:, i] * scale[coordinate]
    if result.y is not None:            # what the controller measured (quantised), beside each true coordinate
        y = result.y[run, keep]
        measured = {f"{name}_{unit[name]}": (f"{name}_measured_{unit[name]}", y[:, i] * scale[name])
                    for i, name in enumerate(dynamics.OUTPUT_NAMES)}
        columns = {key: value for label, column in columns.items()
                   for key, value in [(label, column), *([measured[label]] if label in measured else [])]}
    columns["tau2_Nm"], columns["f5_N"] = u[:, 0], u[:, 1]
    if result.effort is not None:
        effort = result.effort[run, keep]
        columns["tau2_effort_Nm"], columns["f5_effort_N"] = effort[:, 0], effort[:, 1]
        interval = np.diff(result.t[keep], append=np.inf)[:, None]
        approach = 0.0 if lag_s <= 0 else lag_s / interval * -np.expm1(-interval / lag_s)   # mean of e^(-t/lag)
        applied = u + (effort - u) * approach + d[:, :2]
        columns["tau2_applied_Nm"], columns["f5_applied_N"] = applied[:, 0], applied[:, 1]
    for i, (name, unit_name) in enumerate(zip(DISTURBANCE_NAMES, ("Nm", "N", "Nm", "Nm"))):
        columns[f"{name}_{unit_name}"] = d[:, i]
    theta2, s5 = x[:, 0], x[:, 1]
    with np.errstate(invalid="ignore"):
        pivot = kinematics.pivot_condition(np.cos(theta2), np.sin(theta2), s5, params.links, params.branch)
    columns["pivot_x_mm"], columns["pivot_y_mm"] = np.asarray(pivot.x) * 1e3, np.asarray(pivot.y) * 1e3
    return columns
