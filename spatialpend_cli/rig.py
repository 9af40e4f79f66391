"""The rig between the plant and the control law: encoders, rate estimation, computation delay,
slew-rate limit, saturation and actuator lag (the semantics both engines implement: docs/RIG.md).

At each control instant t_k = k T (T the control period):

1. sense: y_k = quantise(q(t_k) + measurement noise), with the quantum 2 pi / counts_per_rev on
   theta2, alpha, beta and s5_resolution on s5 (np.round: half to even);
2. the rates the full-state laws see: the true q'(t_k), the backward difference
   (y_k - y_k-1) / T (y_-1 = y_0, so zero at the first instant), or that difference through a
   first-order low-pass v_k = v_k-1 + a (fd_k - v_k-1), a = 1 - exp(-2 pi f_c T), v_-1 = 0;
3. the law computes c_k;
4. delay: the command applied from t_k is c_k-d (c_j = 0 for j < 0);
5. slew-rate limit then saturation: u_k = clip(u_k-1 + clip(c_k-d - u_k-1, -r T, r T), -u_max, u_max),
   u_-1 = 0; without a rate limit u_k = clip(c_k-d, -u_max, u_max) exactly;
6. lag: the effort e on the plant follows e' = (u_k - e) / tau inside the RK4 step (e(0) = 0);
   tau = 0: e = u_k.

Everything here is a small pure function on (n_runs, ...) arrays. The rig's settings are per run
(RigSettings rows, so runs at different periods, delays or encoders share one batch), and so is
its memory (RigState); the simulator shrinks both with its active runs.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from spatialpend_cli.model import dynamics

VELOCITY_SOURCES = ("true", "finite_difference", "filtered")
TRUE_RATES, FINITE_DIFFERENCE, FILTERED = range(3)


@dataclass(frozen=True)
class RigSettings:
    """The rig of each run (SI), one row per run; scalars broadcast for a batch that shares them."""

    period: np.ndarray             # (n,) control period T
    quantum: np.ndarray            # (n, 4) on y = [theta2, s5, alpha, beta]; 0 = exact
    velocity_source: np.ndarray    # (n,) index into VELOCITY_SOURCES
    low_pass_coefficient: np.ndarray   # (n,) a of the filtered rate
    delay: np.ndarray              # (n,) d, whole control periods
    rate_step_max: np.ndarray      # (n, 2) r T per control period; inf = no rate limit
    time_constant: np.ndarray      # (n,) tau of the actuator lag; 0 = none

    @property
    def quantised(self) -> bool:
        return bool(np.any(self.quantum > 0))

    @property
    def lagged(self) -> bool:
        return bool(np.any(self.time_constant > 0))

    @property
    def max_delay(self) -> int:
        return int(np.max(self.delay, initial=0))

    def take(self, rows) -> "RigSettings":
        return RigSettings(*(getattr(self, f.name)[rows] for f in fields(self)))

    @staticmethod
    def ideal(n_runs: int, period: float) -> "RigSettings":
        """The paper's ideal rig for n_runs runs: exact encoders, true rates, no delay, limit or lag."""
        return RigSettings(np.full(n_runs, period), np.zeros((n_runs, 4)), np.full(n_runs, TRUE_RATES), np.ones(n_runs),
                           np.zeros(n_runs, dtype=int), np.full((n_runs, 2), np.inf), np.zeros(n_runs))

    @staticmethod
    def stack(rigs: "list[RigSettings]") -> "RigSettings":
        return RigSettings(*(np.concatenate([getattr(r, f.name) for r in rigs]) for f in fields(RigSettings)))


def encoder_quantum(counts_per_rev: int | None, s5_resolution: float | None) -> np.ndarray:
    """(4,) quantum on [theta2, s5, alpha, beta]: 2 pi / counts on the angles, the resolution (m) on s5; 0 = exact."""
    angle = 0.0 if counts_per_rev is None else 2 * np.pi / counts_per_rev
    return np.array([angle, 0.0 if s5_resolution is None else s5_resolution, angle, angle])


def low_pass_coefficient(cutoff_hz: float, period: float) -> float:
    """a = 1 - exp(-2 pi f_c T): the first-order low-pass sampled at T (exact for a held input)."""
    return float(-np.expm1(-2 * np.pi * cutoff_hz * period))


def rig_from_config(cfg, period: float, n_runs: int = 1) -> RigSettings:
    """RigSettings (n_runs identical rows) from the `sensors` and `actuators` sections at control period `period`."""
    s, a = cfg.sensors, cfg.actuators
    rate_max = np.array([np.inf if r is None else r for r in (a.tau2_rate_max_Nm_s, a.f5_rate_max_N_s)])
    quantum = encoder_quantum(s.counts_per_rev, None if s.s5_resolution_um is None else s.s5_resolution_um * 1e-6)
    return RigSettings(
        period=np.full(n_runs, period), quantum=np.tile(quantum, (n_runs, 1)),
        velocity_source=np.full(n_runs, VELOCITY_SOURCES.index(s.velocity_source)),
        low_pass_coefficient=np.full(n_runs, low_pass_coefficient(s.velocity_cutoff_hz, period)),
        delay=np.full(n_runs, s.delay_samples), rate_step_max=np.tile(rate_max * period, (n_runs, 1)),
        time_constant=np.full(n_runs, a.time_constant_s))


def quantise(y: np.ndarray, quantum: np.ndarray) -> np.ndarray:
    """round(y / D) D elementwise with D = quantum (> 0, (4,) or (n, 4)); where it is 0, y passes unchanged."""
    if not np.any(quantum > 0):
        return y
    step = np.where(quantum > 0, quantum, 1.0)
    return np.where(quantum > 0, np.round(y / step) * step, y)


def finite_difference(y: np.ndarray, y_previous: np.ndarray, period) -> np.ndarray:
    """Backward difference (y_k - y_k-1) / T (period scalar or (n, 1))."""
    return (y - y_previous) / period


def low_pass(v_previous: np.ndarray, value: np.ndarray, coefficient) -> np.ndarray:
    """v_k = v_k-1 + a (value - v_k-1)."""
    return v_previous + coefficient * (value - v_previous)


def delay_line(held: np.ndarray, command: np.ndarray, delay: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(applied, held'): held (n, D, 2) are c_k-D .. c_k-1, oldest first, D the batch's largest delay;
    run i gets c_k-d_i (its `command` itself where d_i = 0)."""
    if held.shape[1] == 0:
        return command, held
    slot = held.shape[1] - np.maximum(delay, 1)            # c_k-d sits at D - d
    applied = np.where((delay > 0)[:, None], held[np.arange(len(delay)), slot], command)
    return applied, np.concatenate([held[:, 1:], command[:, None]], axis=1)


def rate_limit_and_saturate(u_previous: np.ndarray, command: np.ndarray, step_max: np.ndarray,
                            u_max: np.ndarray) -> np.ndarray:
    """clip(u_k-1 + clip(c - u_k-1, -r T, r T), -u_max, u_max); without a limit (inf) clip(c) exactly."""
    limited = np.where(np.isfinite(step_max), u_previous + np.clip(command - u_previous, -step_max, step_max), command)
    return np.clip(limited, -u_max, u_max)


def lag_derivative(effort: np.ndarray, applied: np.ndarray, time_constant: np.ndarray) -> np.ndarray:
    """e' = (u - e) / tau of the first-order actuator lag per run ((n,) tau; 0 where a run has no lag)."""
    lagged = time_constant > 0
    return np.where(lagged[:, None], (applied - effort) / np.where(lagged, time_constant, 1.0)[:, None], 0.0)


@dataclass
class RigState:
    """Per-run memory of the rig, (n, ...) arrays: the last measurement, the rate filter, the delay line,
    the last computed and applied commands, and the effort on the plant."""

    y_previous: np.ndarray         # (n, 4) y_k-1
    rate: np.ndarray               # (n, 4) v_k-1 of the filtered rate
    held: np.ndarray               # (n, d, 2) c_k-d .. c_k-1
    command: np.ndarray            # (n, 2) c_k-1 (what the law computed last)
    applied: np.ndarray            # (n, 2) u_k-1 (after delay, rate limit, saturation)
    effort: np.ndarray             # (n, 2) e, the lagged effort (= applied without a lag)

    def take(self, rows) -> "RigState":
        return RigState(*(getattr(self, f.name)[rows] for f in fields(self)))


def initial_rig_state(y0: np.ndarray, delay: int) -> RigState:
    """Before the first instant: y_-1 = y_0, v_-1 = 0, c_j = u_-1 = e(0) = 0; `delay` the largest of the batch."""
    n = y0.shape[0]
    zeros = np.zeros((n, dynamics.N_U))
    return RigState(y_previous=y0.copy(), rate=np.zeros_like(y0), held=np.zeros((n, delay, dynamics.N_U)),
                    command=zeros, applied=zeros.copy(), effort=zeros.copy())


def copied_state(state: RigState) -> RigState:
    """A RigState of float copies of `state`'s arrays (a simulator writes into its own)."""
    return RigState(*(np.array(getattr(state, f.name), dtype=float) for f in fields(RigState)))


def sense(rig: RigSettings, state: RigState, x: np.ndarray, measurement_noise: np.ndarray):
    """Steps 1-2: (y_k, x_seen, state') from the true state x (n, 8) and the held measurement noise.

    x_seen = [y_k, rates] is the state a full-state law sees; state' remembers y_k and v_k.
    """
    y = quantise(x[:, : dynamics.N_Q] + measurement_noise, rig.quantum)
    rate, rates = state.rate, x[:, dynamics.N_Q :]
    source = rig.velocity_source[:, None]
    if np.any(source != TRUE_RATES):
        difference = finite_difference(y, state.y_previous, rig.period[:, None])
        rate = np.where(source == FILTERED, low_pass(state.rate, difference, rig.low_pass_coefficient[:, None]), rate)
        rates = np.where(source == TRUE_RATES, rates, np.where(source == FILTERED, rate, difference))
    x_seen = np.concatenate([y, rates], axis=1)
    return y, x_seen, RigState(y, rate, state.held, state.command, state.applied, state.effort)


def actuate(rig: RigSettings, state: RigState, command: np.ndarray, u_max: np.ndarray):
    """Steps 4-5: (u_k, state') from the law's command c_k; state' holds c_k, u_k and the delay line."""
    delayed, held = delay_line(state.held, command, rig.delay)
    applied = rate_limit_and_saturate(state.applied, delayed, rig.rate_step_max, u_max)
    effort = np.where((rig.time_constant > 0)[:, None], state.effort, applied)
    return applied, RigState(state.y_previous, state.rate, held, command, applied, effort)
