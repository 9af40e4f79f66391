"""The compiled closed loop: RK4 of plant, controller state and actuator lag, per run, many steps per call.

`advance` integrates every running run from step k0 to k1 (prange over runs: runs are
independent) with the rules of simulate.py's module docstring and the rig model of RIG_SPEC:
held noise and command per control period, impulse as its overlap with the step, statuses after
every step, frozen state once a run ends, samples every record_stride steps. All per-run state
lives in RunState arrays that the caller keeps between calls, so the noise can be handed over in
segments (drawn in numpy by simulate.NoiseStreams, the same values both engines see).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from spatialpend_cli.engine import controllers as ctl
from spatialpend_cli.engine.plant import JIT, accelerations, configuration_valid

RUNNING, STABILISED, UNSETTLED, FELL, LEFT_WORKSPACE, DIVERGED = -1, 0, 1, 2, 3, 4   # simulate.STATUSES order


class LoopSettings(NamedTuple):
    """simulate.SimulationSettings as plain numbers (SI)."""

    dt: float
    n_steps: int
    control_steps: int
    record_stride: int
    fall_angle: float
    settle_tolerance: float
    s5_lo: float
    s5_hi: float
    u_max: np.ndarray            # (2,), inf = no saturation


class RigData(NamedTuple):
    """The rig model of RIG_SPEC in SI; the defaults of rig_ideal() change nothing."""

    delay_samples: int
    resolution: np.ndarray       # (4,) quantisation step per measured output, 0 = none
    velocity_source: int         # VELOCITY_TRUE | VELOCITY_FINITE_DIFFERENCE | VELOCITY_FILTERED
    velocity_gain: float         # a = 1 - exp(-2 pi f_c Tc) of the filtered rates
    rate_max: np.ndarray         # (2,) command rate limit, N m/s and N/s, inf = none
    time_constant: float         # actuator lag, s; 0 = none
    friction: bool               # the plant rows carry non-zero friction


VELOCITY_TRUE, VELOCITY_FINITE_DIFFERENCE, VELOCITY_FILTERED = range(3)


def rig_ideal() -> RigData:
    return RigData(0, np.zeros(4), VELOCITY_TRUE, 0.0, np.full(2, np.inf), 0.0, False)


class RunState(NamedTuple):
    """Per-run arrays carried from one `advance` call to the next (first axis: run)."""

    x: np.ndarray                # (n, 8) state
    z: np.ndarray                # (n, 8) controller internal state (first n_internal used)
    effort: np.ndarray           # (n, 2) actuator effort e acting on the plant (lag state)
    u: np.ndarray                # (n, 2) applied command held over the control period
    actuator: np.ndarray         # (n, 2) held actuator noise
    measurement: np.ndarray      # (n, 4) held measurement noise
    y_previous: np.ndarray       # (n, 4) previous quantised measurement (finite-difference rates)
    rates: np.ndarray            # (n, 4) filtered rate estimate
    commands: np.ndarray         # (n, delay + 1, 2) ring buffer of computed commands
    code: np.ndarray             # (n,) int64 status code, RUNNING while integrated
    end_time: np.ndarray         # (n,)
    max_alpha: np.ndarray
    max_beta: np.ndarray
    last_outside: np.ndarray     # last time either angle was beyond the settle tolerance
    sum_u2: np.ndarray           # (n, 2)
    n_u: np.ndarray              # (n,)


class Recording(NamedTuple):
    """Samples (n, n_t, .); n_t = 0 when not recording."""

    x: np.ndarray
    u: np.ndarray
    disturbance: np.ndarray
    x_hat: np.ndarray


@njit(**JIT)
def impulse_force(windows, torque, t, dt):
    """simulate.impulse_force for one run: torque times the open fraction of [t, t + dt)."""
    total = 0.0
    for w in range(windows.shape[0]):
        overlap = min(windows[w, 1], t + dt) - max(windows[w, 0], t)
        if overlap > 0.0:                       # NaN (padding) rows compare False
            total += overlap
    fraction = total / dt
    if fraction < 1e-9:
        fraction = 0.0
    elif abs(fraction - 1.0) < 1e-9:
        fraction = 1.0
    return torque[0] * fraction, torque[1] * fraction


@njit(**JIT)
def _quantised(value, step):
    return np.rint(value / step) * step if step > 0.0 else value


@njit(**JIT)
def _all_finite(v):
    for e in v:
        if not math.isfinite(e):
            return False
    return True


@njit(**JIT)
def _plant_rk4(row, x, e, u, act, imp0, imp1, dt, time_constant, friction, stages, kx, ke, xn, en):
    """One classical RK4 step of the plant and the actuator lag e into (xn, en); stages (4, 8) keeps the
    stage states for the filter. True if the plant was undefined at a stage (NaN off the loop).

    The generalised force is e + noise with lag (e' = (u - e) / tau), else u + noise (held)."""
    lag = time_constant > 0.0
    undefined = False
    for s in range(4):
        h = 0.0 if s == 0 else (0.5 * dt if s < 3 else dt)
        xs, dx = stages[s], kx[s]
        for i in range(8):
            xs[i] = x[i] + h * kx[s - 1, i] if s else x[i]
        for i in range(4):
            dx[i] = xs[4 + i]
        e0 = e[0] + h * ke[s - 1, 0] if s else e[0]
        e1 = e[1] + h * ke[s - 1, 1] if s else e[1]
        tau2 = (e0 if lag else u[0]) + act[0]
        f5 = (e1 if lag else u[1]) + act[1]
        accelerations(xs[:4], xs[4:], tau2, f5, imp0, imp1, row, friction, dx[4:])
        if math.isnan(dx[4]) and _all_finite(xs):   # NaN at a valid configuration is a blow-up (diverged)
            undefined |= not configuration_valid(xs[:4], row)
        if lag:
            ke[s, 0], ke[s, 1] = (u[0] - e0) / time_constant, (u[1] - e1) / time_constant
    w = dt / 6.0
    for i in range(8):
        xn[i] = x[i] + w * (kx[0, i] + 2 * kx[1, i] + 2 * kx[2, i] + kx[3, i])
    for i in range(2):
        en[i] = e[i] + w * (ke[0, i] + 2 * ke[1, i] + 2 * ke[2, i] + ke[3, i]) if lag else e[i]
    return undefined


@njit(**JIT)
def _filter_rk4(c, resolution, stages, z, u, meas, dt, kz, zs, y, zn):
    """The controller's internal state over the same RK4 step, seeing y = q + noise at each plant stage
    (the plant does not read it within a step, so this is the combined step of simulate.rk4_step)."""
    for s in range(4):
        h = 0.0 if s == 0 else (0.5 * dt if s < 3 else dt)
        for i in range(8):
            zs[i] = z[i] + h * kz[s - 1, i] if s else z[i]
        for i in range(4):
            y[i] = _quantised(stages[s, i] + meas[i], resolution[i])
        ctl.internal_derivative(c, y, u, zs, kz[s])
    w = dt / 6.0
    for i in range(8):
        zn[i] = z[i] + w * (kz[0, i] + 2 * kz[1, i] + 2 * kz[2, i] + kz[3, i])


@njit(**JIT)
def _status(s5_lo, s5_hi, fall_angle, row, xn, zn, undefined):
    """simulate.classify for one run."""
    if not (_all_finite(xn) and _all_finite(zn)):
        return LEFT_WORKSPACE if undefined else DIVERGED
    if undefined or xn[1] < s5_lo or xn[1] > s5_hi or not configuration_valid(xn[:4], row):
        return LEFT_WORKSPACE
    if max(abs(xn[2]), abs(xn[3])) > fall_angle:
        return FELL
    return RUNNING


@njit(**JIT)
def _command(c, rig, s, st, r, k, x, z, xm, command):
    """Measurement, rate estimate and law at a control instant (RIG_SPEC steps 1-3) into command."""
    Tc = s.control_steps * s.dt
    for i in range(4):
        y = _quantised(x[i] + st.measurement[r, i], rig.resolution[i])
        if k == 0:
            st.y_previous[r, i] = y
        difference = (y - st.y_previous[r, i]) / Tc
        if rig.velocity_source == VELOCITY_FINITE_DIFFERENCE:
            xm[4 + i] = difference
        elif rig.velocity_source == VELOCITY_FILTERED:
            st.rates[r, i] += rig.velocity_gain * (difference - st.rates[r, i])
            xm[4 + i] = st.rates[r, i]
        else:
            xm[4 + i] = x[4 + i]
        xm[i] = y
        st.y_previous[r, i] = y
    ctl.output(c, xm, z, command)


@njit(**JIT)
def _apply(rig, s, st, r, p, command):
    """Delay, rate limit and saturation (RIG_SPEC steps 4-5): the applied command into st.u[r]."""
    d = rig.delay_samples
    slot = p % (d + 1)
    st.commands[r, slot, 0], st.commands[r, slot, 1] = command[0], command[1]
    Tc = s.control_steps * s.dt
    for i in range(2):
        target = st.commands[r, (p - d) % (d + 1), i] if p >= d else 0.0
        if math.isfinite(rig.rate_max[i]):
            step = rig.rate_max[i] * Tc
            target = st.u[r, i] + min(max(target - st.u[r, i], -step), step)
        if target > s.u_max[i]:          # np.clip, NaN stays NaN
            target = s.u_max[i]
        elif target < -s.u_max[i]:
            target = -s.u_max[i]
        st.u[r, i] = target


@njit(**JIT)
def _sample(c, s, st, rec, r, k, x, z, imp0, imp1, x_hat):
    if rec.x.shape[1] == 0 or k % s.record_stride:
        return
    j = k // s.record_stride
    rec.x[r, j] = x
    rec.u[r, j] = st.u[r]
    rec.disturbance[r, j, 0], rec.disturbance[r, j, 1] = st.actuator[r, 0], st.actuator[r, 1]
    rec.disturbance[r, j, 2], rec.disturbance[r, j, 3] = imp0, imp1
    if c.has_estimate:
        ctl.state_estimate(c, z, x_hat)
        rec.x_hat[r, j] = x_hat


@njit(**JIT)
def _advance_run(r, k0, k1, p0, s, c, rig, plant, windows, torque, actuator_noise, measurement_noise, st, rec):
    """Steps [k0, k1) of run r (the body of `advance`)."""
    row = plant[r]
    x, z, e = st.x[r], st.z[r], st.effort[r]
    xn, zn, en = np.empty(8), np.empty(8), np.empty(2)
    xm, command, x_hat = np.empty(8), np.empty(2), np.empty(8)
    stages, kx, kz, ke = np.empty((4, 8)), np.zeros((4, 8)), np.zeros((4, 8)), np.zeros((4, 2))
    zs, y = np.empty(8), np.empty(4)
    dt, lo, hi, fall = s.dt, s.s5_lo, s.s5_hi, s.fall_angle
    time_constant, friction, resolution = rig.time_constant, rig.friction, rig.resolution
    imp0 = imp1 = 0.0
    ended = False
    for k in range(k0, k1):
        t = k * s.dt
        imp0, imp1 = impulse_force(windows[r], torque[r], t, s.dt)
        if k % s.control_steps == 0:
            p = k // s.control_steps
            if actuator_noise.shape[1]:
                st.actuator[r] = actuator_noise[r, p - p0]
            if measurement_noise.shape[1]:
                st.measurement[r] = measurement_noise[r, p - p0]
            _command(c, rig, s, st, r, k, x, z, xm, command)
            _apply(rig, s, st, r, p, command)
            if not _all_finite(command):        # the law is undefined here (near-singular M_pa / M_pp)
                _sample(c, s, st, rec, r, k, x, z, imp0, imp1, x_hat)
                st.code[r], st.end_time[r] = LEFT_WORKSPACE, t
                ended = True
                break
        _sample(c, s, st, rec, r, k, x, z, imp0, imp1, x_hat)
        for i in range(2):
            st.sum_u2[r, i] += st.u[r, i] ** 2
        st.n_u[r] += 1
        u, act, meas = st.u[r], st.actuator[r], st.measurement[r]
        undefined = _plant_rk4(row, x, e, u, act, imp0, imp1, dt, time_constant, friction, stages, kx, ke, xn, en)
        if c.n_internal:
            _filter_rk4(c, resolution, stages, z, u, meas, dt, kz, zs, y, zn)
        else:
            zn[:] = z
        code = _status(lo, hi, fall, row, xn, zn, undefined)
        if _all_finite(xn):
            a, b = abs(xn[2]), abs(xn[3])
            st.max_alpha[r] = max(st.max_alpha[r], a)
            st.max_beta[r] = max(st.max_beta[r], b)
            if max(a, b) > s.settle_tolerance:
                st.last_outside[r] = (k + 1) * s.dt
            x[:] = xn                           # an ended run keeps its last finite state
            e[:] = en
        if _all_finite(zn):
            z[:] = zn
        if code != RUNNING:                     # the end state, so the series reaches end_time
            _sample(c, s, st, rec, r, k + 1, x, z, imp0, imp1, x_hat)
            st.code[r], st.end_time[r] = code, (k + 1) * s.dt
            ended = True
            break
    if not ended and k1 == s.n_steps:           # the final sample, with the last held command
        imp0, imp1 = impulse_force(windows[r], torque[r], s.n_steps * s.dt, s.dt)
        _sample(c, s, st, rec, r, s.n_steps, x, z, imp0, imp1, x_hat)


@njit(parallel=True, **JIT)
def advance(k0, k1, p0, s, c, rig, plant, windows, torque, actuator_noise, measurement_noise, st, rec):
    """Integrate steps [k0, k1) of every running run; noise arrays hold control periods p0, p0 + 1, ..."""
    # (the body is a function of its own: numba's prange loses writes to arrays reached through a tuple)
    for r in prange(st.x.shape[0]):
        if st.code[r] == RUNNING:
            _advance_run(r, k0, k1, p0, s, c, rig, plant, windows, torque, actuator_noise, measurement_noise, st, rec)


@njit(**JIT)
def advance_serial(k0, k1, p0, s, c, rig, plant, windows, torque, actuator_noise, measurement_noise, st, rec):
    """`advance` in the calling thread (single runs: no thread-pool start-up per call)."""
    for r in range(st.x.shape[0]):
        if st.code[r] == RUNNING:
            _advance_run(r, k0, k1, p0, s, c, rig, plant, windows, torque, actuator_noise, measurement_noise, st, rec)
