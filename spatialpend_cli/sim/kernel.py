"""The compiled closed loop: RK4 of plant, controller state and actuator lag, per run, many steps per call.

`advance` integrates the given running runs from step k0 to k1 (without the GIL: the caller
splits a batch over threads, runs being independent) with the rules of the numpy reference engine
(numpy_engine.py) and the rig of docs/RIG.md, whose steps it takes from rig.py's numba forms: held
noise and command per control period, the impulse as its overlap with the step, statuses after
every step (outcome.py's codes), the state frozen once a run ends, samples every record_stride steps.
At each control instant t_k:

    sense      rig.sense_run: y_k = quantise(q + noise), the rates the full-state laws see
    update     the controller's internal state jumps (from a run's second instant on)
    law        c_k = output(...), or the loop's input command where the caller gives one
    actuate    rig.actuate_run: u_k = saturate(rate_limit(c_k-d)), d the delay in control periods

All per-run state lives in RunState arrays the caller keeps between calls (the rig's memory in
rig.py's packed layout), so the noise and the input commands are handed over in segments (the noise
drawn in numpy by disturbances.NoiseStreams: the values both engines see). After its steps, each run's
Coming (what a loop fed from outside reads before its next command) is written in the same call.

The kernel knows a controller only through its control.base.CompiledLaw: `kernel_for(law)` is
`advance` specialised to that law's functions (closed over, so numba inlines them), one dispatcher
per law, kept in numba's on-disk cache under a key of the law's and the engine's source
(_LawCache). The internal state z is the controller's own (n_internal,).
"""
from __future__ import annotations

import hashlib
import math
import sys
import types
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.core.caching import FunctionCache

from spatialpend_cli.model.dynamics_compiled import JIT, accelerations, configuration_valid, has_friction
import spatialpend_cli.sim.rig as rig
from spatialpend_cli.sim.outcome import CODE_DIVERGED, CODE_FELL, CODE_LEFT_WORKSPACE, RUNNING
from spatialpend_cli.sim.rig import HELD_AT, MEASUREMENT_AT


def _compiled_forms(module) -> dict:
    """The module's numba forms (its NUMBA_FORMS) compiled, in a namespace of their own where each calls the
    others compiled (they are inlined into the kernel, so they need no cache of their own)."""
    namespace = dict(vars(module))
    for name in module.NUMBA_FORMS:
        function = getattr(module, name)
        copy = types.FunctionType(function.__code__, namespace, name, function.__defaults__, function.__closure__)
        namespace[name] = njit(inline="always", **{**JIT, "cache": False})(copy)
    return {name: namespace[name] for name in module.NUMBA_FORMS}


_RIG = _compiled_forms(rig)
measure_run, sense_run, actuate_run, clip_run = (_RIG[name] for name in ("measure_run", "sense_run", "actuate_run",
                                                                         "clip_run"))


class LoopSettings(NamedTuple):
    """plan.SimulationSettings as plain numbers (SI)."""

    dt: float
    n_steps: int
    control_steps: int
    record_stride: int
    fall_angle: float
    settle_tolerance: float
    s5_lo: float
    s5_hi: float
    u_max: np.ndarray            # (2,), inf = no saturation


class RunState(NamedTuple):
    """Per-run arrays carried from one `advance` call to the next (first axis: run)."""

    x: np.ndarray                # (n, 8) state
    z: np.ndarray                # (n, n_internal) the controller's internal state (before the next instant's jump)
    memory: np.ndarray           # (n, rig.memory_size(d)) the rig's memory
    command: np.ndarray          # (n, 2) the last command c_k-1 (the next jump's input)
    instants: np.ndarray         # (n,) int64 control instants taken since the run started
    actuator: np.ndarray         # (n, 2) held actuator noise
    measurement: np.ndarray      # (n, 4) held measurement noise
    code: np.ndarray             # (n,) int64 status code, RUNNING while integrated
    end_time: np.ndarray         # (n,)
    max_alpha: np.ndarray
    max_beta: np.ndarray
    last_outside: np.ndarray     # last time either angle was beyond the settle tolerance
    sum_u2: np.ndarray           # (n, 2)
    n_u: np.ndarray              # (n,)

    @classmethod
    def start(cls, x, z, memory, duration: float, settle_tolerance: float) -> "RunState":
        """Runs at a control instant: state x (n, 8), internal state z (after its jump there) and the rig's
        memory, running until duration (s)."""
        n = x.shape[0]
        alpha, beta = np.abs(x[:, 2]), np.abs(x[:, 3])
        return cls(x=np.ascontiguousarray(x, dtype=float), z=np.ascontiguousarray(z, dtype=float),
                   memory=np.ascontiguousarray(memory, dtype=float), command=np.zeros((n, 2)),
                   instants=np.zeros(n, dtype=np.int64), actuator=np.zeros((n, 2)), measurement=np.zeros((n, 4)),
                   code=np.full(n, RUNNING, dtype=np.int64), end_time=np.full(n, duration), max_alpha=alpha,
                   max_beta=beta, last_outside=np.where(np.maximum(alpha, beta) > settle_tolerance, 0.0, -np.inf),
                   sum_u2=np.zeros((n, 2)), n_u=np.zeros(n))


class Recording(NamedTuple):
    """Samples (n, n_t, .) in BatchResult's meaning; n_t = 0 when not recording."""

    x: np.ndarray
    u: np.ndarray
    disturbance: np.ndarray
    x_hat: np.ndarray
    y: np.ndarray
    effort: np.ndarray
    command: np.ndarray

    @classmethod
    def empty(cls, n: int, n_t: int) -> "Recording":
        """n runs of n_t samples, NaN until recorded (n_t = 0: nothing recorded)."""
        return cls(*(np.full((n, n_t, width), np.nan) for width in (8, 2, 4, 8, 4, 2, 2)))


@njit(inline="always", **JIT)
def impulse_force(windows, torques, t, dt):
    """disturbances.impulse_force for one run: each window's torque (k, 2) times its open fraction of
    [t, t + dt) (snapped to 0 or 1 within 1e-9), summed over the windows (NaN rows: padding)."""
    f0 = f1 = 0.0
    for w in range(windows.shape[0]):
        overlap = min(windows[w, 1], t + dt) - max(windows[w, 0], t)
        fraction = overlap / dt if overlap > 0.0 else 0.0      # NaN (padding) compares False
        if fraction < 1e-9:
            fraction = 0.0
        elif abs(fraction - 1.0) < 1e-9:
            fraction = 1.0
        f0 += fraction * torques[w, 0]
        f1 += fraction * torques[w, 1]
    return f0, f1


@njit(inline="always", **JIT)
def _copy(source, target):
    """target[:] = source for arrays of one length, without slicing's shape checks."""
    for i in range(source.shape[0]):
        target[i] = source[i]


@njit(inline="always", **JIT)
def _all_finite(v):
    for e in v:
        if not math.isfinite(e):
            return False
    return True


@njit(inline="always", **JIT)
def _plant_rk4(row, x, e, u, act, imp0, imp1, dt, time_constant, friction, xs, stages, kx, ke, xn, en):
    """One classical RK4 step of the plant and the actuator lag into (xn, en); stages (4, 8) keeps the
    stage states for the filter. True if the plant was undefined at a stage (NaN off the loop).

    The generalised force is e + noise with a lag (e' = (u - e) / tau), else u + noise (held)."""
    lag = time_constant > 0.0
    undefined = False
    for s in range(4):
        h = 0.0 if s == 0 else (0.5 * dt if s < 3 else dt)
        for i in range(8):
            xs[i] = stages[s, i] = x[i] + h * kx[s - 1, i] if s else x[i]
        e0 = e[0] + h * ke[s - 1, 0] if s else e[0]
        e1 = e[1] + h * ke[s - 1, 1] if s else e[1]
        tau2 = (e0 if lag else u[0]) + act[0]
        f5 = (e1 if lag else u[1]) + act[1]
        qdd = accelerations(xs, tau2, f5, imp0, imp1, row, friction)
        for i in range(4):
            kx[s, i], kx[s, 4 + i] = xs[4 + i], qdd[i]
        if math.isnan(qdd[0]) and _all_finite(xs):   # NaN at a valid configuration is a blow-up (diverged)
            undefined |= not configuration_valid(xs, row)
        if lag:
            ke[s, 0], ke[s, 1] = (u[0] - e0) / time_constant, (u[1] - e1) / time_constant
    w = dt / 6.0
    for i in range(8):
        xn[i] = x[i] + w * (kx[0, i] + 2 * kx[1, i] + 2 * kx[2, i] + kx[3, i])
    for i in range(2):
        en[i] = e[i] + w * (ke[0, i] + 2 * ke[1, i] + 2 * ke[2, i] + ke[3, i]) if lag else e[i]
    return undefined


@njit(inline="always", **JIT)
def _status(s5_lo, s5_hi, fall_angle, row, xn, zn, undefined):
    """outcome.classify for one run."""
    if not (_all_finite(xn) and _all_finite(zn)):
        return CODE_LEFT_WORKSPACE if undefined else CODE_DIVERGED
    if undefined or xn[1] < s5_lo or xn[1] > s5_hi or not configuration_valid(xn, row):
        return CODE_LEFT_WORKSPACE
    if max(abs(xn[2]), abs(xn[3])) > fall_angle:
        return CODE_FELL
    return RUNNING


@njit(inline="always", **JIT)
def _sample(j, x, memory, act, imp0, imp1, u0, u1, e0, e1, c, rx, ry, ru, reffort, rdist, rc):
    """Record sample j of a run (its rows of the Recording but the estimate) with the applied command (u0, u1), the
    effort (e0, e1) held from it and the last instant's command c."""
    rx[j] = x
    for i in range(4):
        ry[j, i] = memory[MEASUREMENT_AT + i]
    ru[j, 0], ru[j, 1] = u0, u1
    reffort[j, 0], reffort[j, 1] = e0, e1
    rc[j, 0], rc[j, 1] = c[0], c[1]
    rdist[j, 0], rdist[j, 1], rdist[j, 2], rdist[j, 3] = act[0], act[1], imp0, imp1


@njit(inline="always", **JIT)
def _no_update(data, y, command, applied, z):
    pass


@njit(inline="always", **JIT)
def _no_derivative(data, y, u, z, out):
    for i in range(out.shape[0]):
        out[i] = 0.0


@njit(inline="always", **JIT)
def _no_estimate(data, z, out):
    pass


class Coming(NamedTuple):
    """What a loop fed from outside (a Gymnasium env) reads between control periods, per run, written by
    every `advance` for its runs and by `sense_coming` for all: what a full-state law would see at the
    coming instant and the steps since the run started."""

    noise: np.ndarray            # (n, 4) the measurement noise held at the coming instant (the caller's)
    started: np.ndarray          # (n,) int64 the period each run started at (the caller's)
    seen: np.ndarray             # (n, 8) out: rig.sense_run there, before any command is known
    steps: np.ndarray            # (n,) int64 out: steps since the run started (its end step where it ended)


@njit(inline="always", **JIT)
def _sense_coming_run(r, rig_row, st, coming, period, control_steps, dt, scratch):
    """Coming's outputs of run r at the start of `period`: sensing on a copy of its memory (the instant's own
    sensing, in the next advance, is the one that remembers)."""
    _copy(st.memory[r], scratch)
    sense_run(rig_row, st.x[r], coming.noise[r], scratch, coming.seen[r])
    if st.code[r] == RUNNING:
        coming.steps[r] = (period - coming.started[r]) * control_steps
    else:
        coming.steps[r] = round(st.end_time[r] / dt) - coming.started[r] * control_steps


@njit(**JIT)
def sense_coming(rig_row, st, coming, period, control_steps, dt):
    """Coming's outputs of every run at the start of `period` (after a restart)."""
    scratch = np.empty(st.memory.shape[1])
    for r in range(st.x.shape[0]):
        _sense_coming_run(r, rig_row, st, coming, period, control_steps, dt, scratch)


class LawFlags(NamedTuple):
    """What a controller instance uses of its law (compiled_engine.compiled_form)."""

    updates: bool                # its internal state jumps at the instants (internal_update)
    integrates: bool             # it integrates its internal state between them (internal_derivative)
    has_estimate: bool           # it keeps a state estimate (recorded as x_hat)


def _module_source(function) -> bytes:
    """The source of the module that defines a compiled function (its whole file: the helpers it calls)."""
    module = sys.modules.get(getattr(function, "py_func", function).__module__)
    path = getattr(module, "__file__", None)
    return Path(path).read_bytes() if path and Path(path).is_file() else repr(function).encode()


def law_key(law, engine_digest: str) -> str:
    """The cache key of a law's kernel: the engine's code and the source of the law's modules."""
    digest = hashlib.sha256(engine_digest.encode())
    for function in law[1:]:
        if function is not None:
            digest.update(getattr(function, "py_func", function).__qualname__.encode())
            digest.update(_module_source(function))
    return digest.hexdigest()[:16]


class _LawCache(FunctionCache):
    """numba's on-disk cache for a kernel closed over a law: keyed by the law's source (law_key), not by
    the closure's cells (numba pickles dispatchers with a per-process id, so they never hit)."""

    def __init__(self, py_func, key: str):
        self.law_key = key
        super().__init__(py_func)

    def _index_key(self, sig, codegen):
        return (sig, codegen.magic_tuple(), (hashlib.sha256(self._py_func.__code__.co_code).hexdigest(), self.law_key))


def _cached(function, key: str, **options):
    """njit(function) with the law's on-disk cache (none where this numba lays its cache out otherwise)."""
    dispatcher = njit(**{**JIT, "cache": False, **options})(function)
    try:
        dispatcher._cache = _LawCache(dispatcher.py_func, key)
    except (AttributeError, TypeError, RuntimeError):    # another numba, or no cache folder: compile per process
        pass
    return dispatcher


def kernel_for(law, key: str):
    """`advance` for the compiled law `law` (control.base.CompiledLaw), cached on disk under `key`."""
    output = law.output
    update = law.update or _no_update
    derivative = law.derivative or _no_derivative
    estimate = law.estimate or _no_estimate

    def internal_rk4(data, rig_row, stages, z, u, meas, dt, kz, zs, y, zn):
        """The internal state over the same RK4 step, seeing y = measure(q, noise) at each plant stage
        (the plant does not read it within a step: numpy_engine.RK4Plant's combined step)."""
        for s in range(4):
            h = 0.0 if s == 0 else (0.5 * dt if s < 3 else dt)
            for i in range(z.shape[0]):
                zs[i] = z[i] + h * kz[s - 1, i] if s else z[i]
            measure_run(rig_row, stages[s], meas, y)
            derivative(data, y, u, zs, kz[s])
        w = dt / 6.0
        for i in range(z.shape[0]):
            zn[i] = z[i] + w * (kz[0, i] + 2 * kz[1, i] + 2 * kz[2, i] + kz[3, i])

    internal_rk4 = njit(**{**JIT, "cache": False}, inline="always")(internal_rk4)   # in advance_run's cache

    def advance_run(r, k0, k1, p0, s, data, flags, rig_row, plant, windows, torque, actuator_noise,
                    measurement_noise, commands, st, rec):
        """Steps [k0, k1) of run r (the body of `advance`)."""
        row, window, push = plant[r], windows[r], torque[r]
        # the run's state as private copies, written back at the end: rows of neighbouring runs share cache
        # lines, and threads stepping neighbouring runs would fight over them every step
        x, z, memory, act = st.x[r].copy(), st.z[r].copy(), st.memory[r].copy(), st.actuator[r].copy()
        meas, last_command, instants = st.measurement[r].copy(), st.command[r].copy(), st.instants[r]
        recording = rec.x.shape[1] > 0
        rx, ry, ru, reffort, rdist, rx_hat = rec.x[r], rec.y[r], rec.u[r], rec.effort[r], rec.disturbance[r], rec.x_hat[r]
        rc = rec.command[r]
        nz = z.shape[0]
        xn, zn, en, e = np.empty(8), np.empty(nz), np.empty(2), np.empty(2)
        seen, command, x_hat, u = np.empty(8), np.empty(2), np.empty(8), np.empty(2)
        stages, kx, kz, ke = np.empty((4, 8)), np.zeros((4, 8)), np.zeros((4, nz)), np.zeros((4, 2))
        xs, zs, y = np.empty(8), np.empty(nz), np.empty(4)
        dt, lo, hi, fall, u_max, stride = s.dt, s.s5_lo, s.s5_hi, s.fall_angle, s.u_max, s.record_stride
        settle, control_steps, n_steps = s.settle_tolerance, s.control_steps, s.n_steps
        time_constant, friction = rig_row.time_constant, has_friction(row)
        applied_at = HELD_AT + 2 * rig_row.delay
        effort_at = applied_at + 2
        lag, updates, integrates, has_estimate = time_constant > 0.0, flags.updates, flags.integrates, flags.has_estimate
        external = commands.shape[1] > 0
        max_alpha, max_beta, last_outside, sum_u0, sum_u1, n_u = (
            st.max_alpha[r], st.max_beta[r], st.last_outside[r], st.sum_u2[r, 0], st.sum_u2[r, 1], st.n_u[r])
        code, end_time = RUNNING, st.end_time[r]
        imp0 = imp1 = 0.0
        for i in range(2):
            u[i], e[i] = memory[applied_at + i], memory[effort_at + i]
        for k in range(k0, k1):
            t = k * dt
            imp0, imp1 = impulse_force(window, push, t, dt)
            if k % control_steps == 0:
                p = k // control_steps
                if actuator_noise.shape[1]:
                    act[0], act[1] = actuator_noise[r, p - p0, 0], actuator_noise[r, p - p0, 1]
                if measurement_noise.shape[1]:
                    for i in range(4):
                        meas[i] = measurement_noise[r, p - p0, i]
                sense_run(rig_row, x, meas, memory, seen)
                if instants > 0 and updates:
                    update(data, seen[:4], last_command, u, z)
                if external:
                    command[0], command[1] = commands[r, p - p0, 0], commands[r, p - p0, 1]
                else:
                    output(data, t, seen[:4], seen, z, command)
                last_command[0], last_command[1] = command[0], command[1]
                instants += 1
                if not _all_finite(command):        # the law is undefined here (near-singular M_pa / M_pp)
                    if recording and k % stride == 0:
                        j = k // stride
                        u0, u1 = clip_run(command[0], u_max[0]), clip_run(command[1], u_max[1])
                        _sample(j, x, memory, act, imp0, imp1, u0, u1, u0, u1, last_command, rx, ry, ru, reffort, rdist,
                                rc)
                        if has_estimate:
                            estimate(data, z, x_hat)
                            rx_hat[j] = x_hat
                    code, end_time = CODE_LEFT_WORKSPACE, t
                    break
                actuate_run(rig_row, u_max, memory, command)
                for i in range(2):
                    u[i] = memory[applied_at + i]
                    if not lag:
                        e[i] = u[i]
            if recording and k % stride == 0:
                j = k // stride
                _sample(j, x, memory, act, imp0, imp1, u[0], u[1], e[0], e[1], last_command, rx, ry, ru, reffort, rdist,
                        rc)
                if has_estimate:
                    estimate(data, z, x_hat)
                    rx_hat[j] = x_hat
            sum_u0 += u[0] ** 2
            sum_u1 += u[1] ** 2
            n_u += 1
            undefined = _plant_rk4(row, x, e, u, act, imp0, imp1, dt, time_constant, friction, xs, stages, kx, ke,
                                   xn, en)
            if integrates:
                internal_rk4(data, rig_row, stages, z, u, meas, dt, kz, zs, y, zn)
            else:
                _copy(z, zn)
            code = _status(lo, hi, fall, row, xn, zn, undefined)
            if _all_finite(xn):
                a, b = abs(xn[2]), abs(xn[3])
                max_alpha, max_beta = max(max_alpha, a), max(max_beta, b)
                if max(a, b) > settle:
                    last_outside = (k + 1) * dt
                _copy(xn, x)                        # an ended run keeps its last finite state
            e[0], e[1] = en[0], en[1]
            if _all_finite(zn):
                _copy(zn, z)
            if code != RUNNING:                     # the end state, so the series reaches end_time
                if recording and (k + 1) % stride == 0:
                    j = (k + 1) // stride
                    _sample(j, x, memory, act, imp0, imp1, u[0], u[1], e[0], e[1], last_command, rx, ry, ru, reffort,
                            rdist, rc)
                    if has_estimate:
                        estimate(data, z, x_hat)
                        rx_hat[j] = x_hat
                end_time = (k + 1) * dt
                break
        if code == RUNNING and k1 == n_steps and recording and n_steps % stride == 0:   # the final sample
            imp0, imp1 = impulse_force(window, push, n_steps * dt, dt)
            j = n_steps // stride
            _sample(j, x, memory, act, imp0, imp1, u[0], u[1], e[0], e[1], last_command, rx, ry, ru, reffort, rdist, rc)
            if has_estimate:
                estimate(data, z, x_hat)
                rx_hat[j] = x_hat
        for i in range(2):
            memory[effort_at + i] = e[i]
        st.max_alpha[r], st.max_beta[r], st.last_outside[r] = max_alpha, max_beta, last_outside
        taken = int(n_u - st.n_u[r])                   # one input per step taken (the undefined law's step: none)
        st.sum_u2[r, 0], st.sum_u2[r, 1], st.n_u[r] = sum_u0, sum_u1, n_u
        st.code[r], st.end_time[r] = code, end_time
        st.x[r], st.z[r], st.memory[r], st.actuator[r] = x, z, memory, act
        st.measurement[r], st.command[r], st.instants[r] = meas, last_command, instants
        return taken

    advance_run = _cached(advance_run, key)

    def advance(runs, k0, k1, p0, s, data, flags, rig_row, plant, windows, torque, actuator_noise, measurement_noise,
                commands, st, rec, coming):
        """Integrate steps [k0, k1) of the runs `runs` (indices) still running, then write their Coming at the
        instant after (one call a period for an env: the observation costs no call of its own); the noise and
        command arrays hold control periods p0, p0 + 1, ... (the commands none: the law's). Without the GIL:
        threads may advance disjoint sets of runs at once. Returns (the run-steps taken, whether a run ended)."""
        taken, ended = 0, False
        scratch = np.empty(st.memory.shape[1])
        period = -(-k1 // s.control_steps)
        for r in runs:
            if st.code[r] == RUNNING:
                taken += advance_run(r, k0, k1, p0, s, data, flags, rig_row, plant, windows, torque, actuator_noise,
                                     measurement_noise, commands, st, rec)
                ended |= st.code[r] != RUNNING
                _sense_coming_run(r, rig_row, st, coming, period, s.control_steps, s.dt, scratch)
        return taken, ended

    return _cached(advance, key, nogil=True)
