"""The rig between the plant and the control law: encoders, rate estimation, computation delay,
slew-rate limit, saturation and actuator lag (the semantics both engines implement: RIG_SPEC.md).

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

Everything here is a small pure function on (n_runs, ...) arrays; the per-run memory of the rig
is one RigState, which the simulator shrinks with its active runs.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from spatialpend_cli import dynamics

VELOCITY_SOURCES = ("true", "finite_difference", "filtered")


@dataclass(frozen=True)
class RigSettings:
    """What every run of a batch shares (SI). quantum: (4,) on y = [theta2, s5, alpha, beta], 0 = exact."""

    period: float                  # control period T
    quantum: np.ndarray
    velocity_source: str
    low_pass_coefficient: float    # a of the filtered rate
    delay: int                     # d, whole control periods
    rate_step_max: np.ndarray      # (2,) r T per control period; inf = no rate limit
    time_constant: float           # tau of the actuator lag; 0 = none

    @property
    def quantised(self) -> bool:
        return bool(np.any(self.quantum > 0))


def encoder_quantum(counts_per_rev: int | None, s5_resolution: float | None) -> np.ndarray:
    """(4,) quantum on [theta2, s5, alpha, beta]: 2 pi / counts on the angles, the resolution (m) on s5; 0 = exact."""
    angle = 0.0 if counts_per_rev is None else 2 * np.pi / counts_per_rev
    return np.array([angle, 0.0 if s5_resolution is None else s5_resolution, angle, angle])


def low_pass_coefficient(cutoff_hz: float, period: float) -> float:
    """a = 1 - exp(-2 pi f_c T): the first-order low-pass sampled at T (exact for a held input)."""
    return float(-np.expm1(-2 * np.pi * cutoff_hz * period))


def rig_from_config(cfg, period: float) -> RigSettings:
    """RigSettings from the `sensors` and `actuators` sections at control period `period`."""
    s, a = cfg.sensors, cfg.actuators
    rate_max = np.array([np.inf if r is None else r for r in (a.tau2_rate_max_Nm_s, a.f5_rate_max_N_s)])
    return RigSettings(
        period=period,
        quantum=encoder_quantum(s.counts_per_rev, None if s.s5_resolution_um is None else s.s5_resolution_um * 1e-6),
        velocity_source=s.velocity_source, low_pass_coefficient=low_pass_coefficient(s.velocity_cutoff_hz, period),
        delay=s.delay_samples, rate_step_max=rate_max * period, time_constant=a.time_constant_s)


def quantise(y: np.ndarray, quantum: np.ndarray) -> np.ndarray:
    """round(y / D) D per column with D = quantum (> 0); columns with quantum 0 pass unchanged."""
    if not np.any(quantum > 0):
        return y
    step = np.where(quantum > 0, quantum, 1.0)
    return np.where(quantum > 0, np.round(y / step) * step, y)


def finite_difference(y: np.ndarray, y_previous: np.ndarray, period: float) -> np.ndarray:
    """Backward difference (y_k - y_k-1) / T."""
    return (y - y_previous) / period


def low_pass(v_previous: np.ndarray, value: np.ndarray, coefficient: float) -> np.ndarray:
    """v_k = v_k-1 + a (value - v_k-1)."""
    return v_previous + coefficient * (value - v_previous)


def delay_line(held: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(applied, held'): held (n, d, 2) are c_k-d .. c_k-1, oldest first; d = 0 applies `command` now."""
    if held.shape[1] == 0:
        return command, held
    return held[:, 0], np.concatenate([held[:, 1:], command[:, None]], axis=1)


def rate_limit_and_saturate(u_previous: np.ndarray, command: np.ndarray, step_max: np.ndarray,
                            u_max: np.ndarray) -> np.ndarray:
    """clip(u_k-1 + clip(c - u_k-1, -r T, r T), -u_max, u_max); without a limit (inf) clip(c) exactly."""
    limited = np.where(np.isfinite(step_max), u_previous + np.clip(command - u_previous, -step_max, step_max), command)
    return np.clip(limited, -u_max, u_max)


def lag_derivative(effort: np.ndarray, applied: np.ndarray, time_constant: float) -> np.ndarray:
    """e' = (u - e) / tau of the first-order actuator lag (tau > 0)."""
    return (applied - effort) / time_constant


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
    """Before the first instant: y_-1 = y_0, v_-1 = 0, c_j = u_-1 = e(0) = 0."""
    n = y0.shape[0]
    zeros = np.zeros((n, dynamics.N_U))
    return RigState(y_previous=y0.copy(), rate=np.zeros_like(y0), held=np.zeros((n, delay, dynamics.N_U)),
                    command=zeros, applied=zeros.copy(), effort=zeros.copy())


def sense(rig: RigSettings, state: RigState, x: np.ndarray, measurement_noise: np.ndarray):
    """Steps 1-2: (y_k, x_seen, state') from the true state x (n, 8) and the held measurement noise.

    x_seen = [y_k, rates] is the state a full-state law sees; state' remembers y_k and v_k.
    """
    y = quantise(x[:, : dynamics.N_Q] + measurement_noise, rig.quantum)
    rate = state.rate
    if rig.velocity_source == "true":
        rates = x[:, dynamics.N_Q :]
    else:
        rates = finite_difference(y, state.y_previous, rig.period)
        if rig.velocity_source == "filtered":
            rates = rate = low_pass(state.rate, rates, rig.low_pass_coefficient)
    x_seen = np.concatenate([y, rates], axis=1)
    return y, x_seen, RigState(y, rate, state.held, state.command, state.applied, state.effort)


def actuate(rig: RigSettings, state: RigState, command: np.ndarray, u_max: np.ndarray):
    """Steps 4-5: (u_k, state') from the law's command c_k; state' holds c_k, u_k and the delay line."""
    delayed, held = delay_line(state.held, command)
    applied = rate_limit_and_saturate(state.applied, delayed, rig.rate_step_max, u_max)
    effort = applied if rig.time_constant == 0 else state.effort
    return applied, RigState(state.y_previous, state.rate, held, command, applied, effort)
