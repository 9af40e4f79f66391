"""The numpy reference engine: the sampled closed loop of a plan, batched over its runs, period by period.

Time stepping
- Classical RK4 with a fixed step dt. The controller's continuous internal state (the Kalman
  estimate of a continuous filter) and the actuator lag are integrated in the same RK4 step as
  the plant (eqs 28-30; RK4Plant); a discrete controller's internal state jumps at the control
  instants.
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

The plant is a backend: RK4Plant (ours, eq 16) by default, or any object with its `step`, `take` and
`params` (validate.mujoco_plant.MujocoPlant: MuJoCo's), so another engine's plant runs under this
very loop. The runs still being integrated are `_Active`, whose arrays shrink when runs end; the
statuses are outcome.py's.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from spatialpend_cli.control.bank import ControllerBank
from spatialpend_cli.model import dynamics
import spatialpend_cli.sim.rig as rig_model
from spatialpend_cli.sim.disturbances import NoiseStreams, impulse_force
from spatialpend_cli.sim.loop_state import LoopLayout
from spatialpend_cli.sim.outcome import CODE_LEFT_WORKSPACE, RUNNING, BatchResult, add_steps_taken, classify

_I_ALPHA, _I_BETA = (dynamics.STATE_NAMES.index(n) for n in ("alpha", "beta"))


class RK4Plant:
    """Our plant (eq 16), shared or one per run (dynamics.per_run_plant), under one classical RK4 step."""

    def __init__(self, params: dynamics.PlantParams):
        self.params = params

    def take(self, rows) -> "RK4Plant":
        return RK4Plant(self.params.select(rows))

    def step(self, bank: ControllerBank, group, x, z, effort, u, actuator_noise, pendulum_torque, measurement_noise,
             rig: rig_model.RigSettings, dt):
        """One classical RK4 step of plant, controller internal state and actuator lag together (eqs 16, 28-30).

        The applied command u, the actuator noise and pendulum_torque are held over the step
        (zero-order hold). The effort on the plant is u (no lag) or the lag state `effort` following
        u (rig.lag_derivative); the actuator noise adds to it. The estimator is told u and sees the
        measured output y = rig.measure(q, noise) at every stage. Returns (x_next, z_next,
        effort_next, undefined): undefined marks runs where the plant was undefined at some stage
        (NaN accelerations at a finite stage state whose loop cannot close or is near its tangent
        assembly). `group` says which of the bank's controllers each row belongs to; the rig is per row.
        """
        params = self.params
        undefined = np.zeros(x.shape[0], dtype=bool)
        lag = rig.lagged

        def derivative(xs, zs, es):
            # eq 16 with the generalised force [tau2, f5, torque on alpha, torque on beta]; NaN rows off the loop
            qdd = dynamics.forward_dynamics(xs[:, : dynamics.N_Q], xs[:, dynamics.N_Q :], es + actuator_noise, params,
                                            pendulum_torque)
            nan_rows = np.flatnonzero(np.isnan(qdd[:, 0]) & np.isfinite(xs).all(axis=1))
            if nan_rows.size:            # NaN from a valid configuration is a numerical blow-up (diverged)
                undefined[nan_rows] |= ~np.asarray(dynamics.configuration_valid(xs[nan_rows, : dynamics.N_Q],
                                                                                params.select(nan_rows)))
            y = rig_model.measure(rig, xs[:, : dynamics.N_Q], measurement_noise)
            zd = bank.internal_derivative(group, y, u, zs)
            ed = rig_model.lag_derivative(es, u, rig.time_constant) if lag else 0.0
            return np.concatenate([xs[:, dynamics.N_Q :], qdd], 1), zd, ed

        e = np.where((rig.time_constant > 0)[:, None], effort, u) if lag else u
        k1x, k1z, k1e = derivative(x, z, e)
        k2x, k2z, k2e = derivative(x + 0.5 * dt * k1x, z + 0.5 * dt * k1z, e + 0.5 * dt * k1e)
        k3x, k3z, k3e = derivative(x + 0.5 * dt * k2x, z + 0.5 * dt * k2z, e + 0.5 * dt * k2e)
        k4x, k4z, k4e = derivative(x + dt * k3x, z + dt * k3z, e + dt * k3e)
        x_next = x + dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        z_next = z + dt / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z)
        e_next = e + dt / 6.0 * (k1e + 2 * k2e + 2 * k3e + k4e) if lag else u
        return x_next, z_next, e_next, undefined


@dataclass
class _Active:
    """The per-run arrays of the runs still being integrated (rows of the full batch in `rows`)."""

    rows: np.ndarray               # (m,) indices into the batch
    x: np.ndarray                  # (m, 8) plant state
    z: np.ndarray                  # (m, n_internal) controller internal state
    memory: np.ndarray             # (m, rig.memory_size(D)) the rig's memory
    command: np.ndarray            # (m, 2) the last command c_k-1 (the next jump's input)
    instants: np.ndarray           # (m,) control instants taken since the run started
    actuator: np.ndarray           # (m, 2) held actuator noise
    measurement: np.ndarray        # (m, 4) held measurement noise
    group: np.ndarray              # (m,) the run's controller in the bank
    control_steps: np.ndarray      # (m,)
    rig: rig_model.RigSettings     # m rows
    plant: object                  # the plant backend of these rows (RK4Plant or another engine's)

    _PER_RUN = ("x", "z", "memory", "command", "instants", "actuator", "measurement")

    def take(self, keep) -> "_Active":
        return _Active(self.rows[keep], *(getattr(self, name)[keep] for name in self._PER_RUN), self.group[keep],
                       self.control_steps[keep], self.rig.take(keep), self.plant.take(keep))

    def put(self, at: np.ndarray, part: "_Active") -> None:
        """Write `part` (the runs at positions `at`, after a control instant) back into these arrays."""
        for name in self._PER_RUN:
            getattr(self, name)[at] = getattr(part, name)


class _Recorder:
    """Samples of the runs every record_stride steps (NaN before a run's first and after its last)."""

    def __init__(self, n_runs: int, settings, bank: ControllerBank, with_estimate: bool, columns: dict):
        n_t = settings.n_steps // settings.record_stride + 1
        self.stride, self.bank, self.columns = settings.record_stride, bank, columns
        self.t = np.arange(n_t) * settings.record_stride * settings.dt
        self.x = np.full((n_runs, n_t, dynamics.N_X), np.nan)
        self.u = np.full((n_runs, n_t, dynamics.N_U), np.nan)
        self.effort = np.full((n_runs, n_t, dynamics.N_U), np.nan)
        self.command = np.full((n_runs, n_t, dynamics.N_U), np.nan)
        self.y = np.full((n_runs, n_t, dynamics.N_Q), np.nan)
        self.disturbance = np.full((n_runs, n_t, 4), np.nan)
        self.x_hat = np.full((n_runs, n_t, dynamics.N_X), np.nan) if with_estimate else None

    def sample(self, k: int, runs: _Active, impulse, u=None) -> None:
        """Record the state at step k (time k dt) of `runs`, with the applied command (default: the memory's)
        and the disturbance held from it, and the last instant's command."""
        if k % self.stride:
            return
        r, rows, memory = k // self.stride, runs.rows, runs.memory
        self.x[rows, r], self.y[rows, r] = runs.x, memory[:, self.columns["y_previous"]]
        self.u[rows, r] = memory[:, self.columns["applied"]] if u is None else u
        self.effort[rows, r] = memory[:, self.columns["effort"]] if u is None else u
        self.command[rows, r] = runs.command
        self.disturbance[rows, r] = np.concatenate([runs.actuator, impulse], 1)
        if self.x_hat is not None:
            self.x_hat[rows, r] = self.bank.state_estimate(runs.group, runs.z)

    def fields(self) -> dict:
        return dict(t=self.t, x=self.x, u=self.u, disturbance=self.disturbance, x_hat=self.x_hat, y=self.y,
                    effort=self.effort, command=self.command)


class NumpyStepper:
    """A plan on the numpy reference engine, advanced a number of control periods at a time, its state kept
    between calls (`advance` to the end gives the runs of one call). Build one with sim.start."""

    def __init__(self, plan, record: bool = True, initial_state: np.ndarray | None = None, plant=None):
        n, self.plan, self.settings = plan.n_runs, plan, plan.shared
        self.bank = ControllerBank(list(plan.controllers))
        rig = plan.rig
        self.layout = LoopLayout(self.bank.n_internal, rig.max_delay)
        self.columns = rig_model.memory_columns(rig.max_delay)
        self.noise = NoiseStreams(plan.disturbances)
        _, measurement0 = self.noise.period(0)
        state = plan.fresh_state(self.layout, self.bank, measurement0) if initial_state is None else initial_state
        x, z, memory = self.layout.split(state)
        self.runs = _Active(np.arange(n), x, z, memory, np.zeros((n, dynamics.N_U)), np.zeros(n, dtype=int),
                            np.zeros((n, dynamics.N_U)), measurement0, plan.controller_of, plan.control_steps, rig,
                            plant or RK4Plant(plan.plant))
        self.recorder = _Recorder(n, self.settings, self.bank, self.bank.estimates_state, self.columns) if record else None
        self.code = np.full(n, RUNNING)
        self.end_time = np.full(n, self.settings.duration)
        self.max_alpha, self.max_beta = np.abs(x[:, _I_ALPHA]), np.abs(x[:, _I_BETA])
        self.last_outside = np.where(np.maximum(self.max_alpha, self.max_beta) > self.settings.settle_tolerance, 0.0,
                                     -np.inf)
        self.sum_u2, self.n_u = np.zeros((n, dynamics.N_U)), np.zeros(n)
        self.k = 0

    @property
    def period(self) -> int:
        """Control periods done (a plan whose runs share their control period)."""
        return self.k // self._shared_control_steps()

    @property
    def done(self) -> bool:
        return self.k >= self.settings.n_steps or not self.runs.rows.size

    def _shared_control_steps(self) -> int:
        steps = np.unique(self.plan.control_steps)
        if steps.size != 1:
            raise ValueError("stepping by control periods needs runs that share their control period")
        return int(steps[0])

    def _sample(self, k, runs, impulse, u=None):
        if self.recorder is not None:
            self.recorder.sample(k, runs, impulse, u)

    def _instant(self, runs: _Active, k: int, t: float, commands) -> tuple[_Active, np.ndarray]:
        """At instant t_k of `runs`: sense, update the controllers' internal state (from a run's second instant
        on), compute the command (the law's, or the loop's input `commands` (m, 2)) and pass it through the
        rig. Returns (the runs after the instant, the commands c_k: NaN rows where a law is undefined)."""
        y, x_seen, memory = rig_model.sense(runs.rig, runs.memory, runs.x, runs.measurement)
        z = runs.z
        updating = runs.instants > 0
        if updating.any():
            applied = runs.memory[:, self.columns["applied"]]
            updated = self.bank.internal_update(runs.group, y, runs.command, applied, z)
            z = updated if updating.all() else np.where(updating[:, None], updated, z)
        command = self.bank.output(runs.group, t, y, x_seen, z) if commands is None else commands
        _, memory = rig_model.actuate(runs.rig, memory, command, self.settings.u_max)
        return replace(runs, z=z, memory=memory, command=command, instants=runs.instants + 1), command

    def advance(self, periods: int | None = None, commands: np.ndarray | None = None) -> "NumpyStepper":
        """Integrate the next `periods` control periods (None: to the end of the runs). commands (n, periods, 2):
        the loop's input in place of the law's commands over those periods (the rows of ended runs unread)."""
        settings, dt = self.settings, self.settings.dt
        if periods is None:
            target = settings.n_steps
        else:
            if periods < 1:
                raise ValueError(f"periods must be at least 1, got {periods}")
            target = min(settings.n_steps, (self.period + periods) * self._shared_control_steps())
        first = self.period if commands is not None else 0
        dist = self.plan.disturbances
        k, runs = self.k, self.runs
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            while k < target and runs.rows.size:
                t = k * dt
                impulse = impulse_force(dist.impulse_windows[runs.rows], dist.impulse_torque[runs.rows], t, dt)
                due = np.flatnonzero(k % runs.control_steps == 0)
                if due.size:
                    every = due.size == runs.rows.size
                    part = runs if every else runs.take(due)
                    part.actuator, part.measurement = self.noise.at(part.rows, k // part.control_steps)
                    given = None if commands is None else commands[part.rows, k // part.control_steps - first]
                    part, command = self._instant(part, k, t, given)
                    if every:
                        runs = part
                    else:
                        runs.put(due, part)
                    undefined_law = np.zeros(runs.rows.size, dtype=bool)   # near-singular M_pa / M_pp
                    undefined_law[due] = ~np.isfinite(command).all(axis=1)
                    if undefined_law.any():
                        ended = np.flatnonzero(undefined_law)
                        self._sample(k, runs.take(ended), impulse[ended],
                                     u=np.clip(command[undefined_law[due]], -settings.u_max, settings.u_max))
                        self.code[runs.rows[ended]], self.end_time[runs.rows[ended]] = CODE_LEFT_WORKSPACE, t
                        runs, impulse = runs.take(~undefined_law), impulse[~undefined_law]
                        if not runs.rows.size:
                            break
                self._sample(k, runs, impulse)
                u = runs.memory[:, self.columns["applied"]]
                self.sum_u2[runs.rows] += u**2
                self.n_u[runs.rows] += 1
                x_next, z_next, effort_next, undefined = runs.plant.step(
                    self.bank, runs.group, runs.x, runs.z, runs.memory[:, self.columns["effort"]], u, runs.actuator,
                    impulse, runs.measurement, runs.rig, dt)
                add_steps_taken(runs.rows.size)      # one run-step per row, counted beside the compiled kernel's
                step_code = classify(x_next, z_next, undefined, settings, runs.plant.params)
                k += 1
                finite = np.isfinite(x_next).all(axis=1)
                alpha, beta = np.abs(x_next[:, _I_ALPHA]), np.abs(x_next[:, _I_BETA])
                rows = runs.rows
                self.max_alpha[rows[finite]] = np.maximum(self.max_alpha[rows[finite]], alpha[finite])
                self.max_beta[rows[finite]] = np.maximum(self.max_beta[rows[finite]], beta[finite])
                self.last_outside[rows[finite & (np.maximum(alpha, beta) > settings.settle_tolerance)]] = k * dt
                runs.x = np.where(finite[:, None], x_next, runs.x)  # an ended run keeps its last finite state
                runs.z = np.where(np.isfinite(z_next).all(axis=1)[:, None], z_next, runs.z)
                runs.memory[:, self.columns["effort"]] = effort_next
                ended = np.flatnonzero(step_code != RUNNING)
                if ended.size:                           # record the end state, so the series reaches end_time
                    self._sample(k, runs.take(ended), impulse[ended])
                    self.code[rows[ended]], self.end_time[rows[ended]] = step_code[ended], k * dt
                    runs = runs.take(step_code == RUNNING)
            if k >= settings.n_steps and runs.rows.size and self.k < settings.n_steps:   # the final sample
                impulse = impulse_force(dist.impulse_windows[runs.rows], dist.impulse_torque[runs.rows],
                                        settings.duration, dt)
                self._sample(settings.n_steps, runs, impulse)
        self.k, self.runs = k, runs
        return self

    def loop_state(self) -> np.ndarray:
        """(n, layout.size) the loop state of every run at its next control instant P (loop_state.py: z after
        the jump there, which sees period P's measurement); NaN rows where a run has ended."""
        runs, out = self.runs, np.full((self.plan.n_runs, self.layout.size), np.nan)
        z = runs.z
        if np.any(runs.instants > 0):
            _, noise = self.noise.at(runs.rows, np.full(runs.rows.size, self.period))
            with np.errstate(invalid="ignore", over="ignore"):
                y = rig_model.measure(runs.rig, runs.x[:, : dynamics.N_Q], noise)
                z = self.bank.internal_update(runs.group, y, runs.command, runs.memory[:, self.columns["applied"]], z)
        out[runs.rows] = self.layout.pack(runs.x, z, runs.memory)
        return out

    def result(self) -> BatchResult:
        return BatchResult.of(self.code, self.end_time, self.max_alpha, self.max_beta, self.last_outside, self.sum_u2,
                              self.n_u, self.settings, self.bank.designs(), self.plan.controller_of,
                              self.recorder.fields() if self.recorder else None)
