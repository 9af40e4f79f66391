"""The compiled closed loop (`simulation.engine: compiled`): simulate.simulate_batch in numba.

simulate.simulate_configs dispatches here; this package never imports simulate (no import cycle):
it is handed the noise streams and returns the BatchResult fields. Same contract, rules and
results as the numpy reference engine in simulate.py (equal to 1e-10,
tests/test_engine.py): plant (the generated M, C and the LDL^T solve, compiled from the same
code, model/dynamics_compiled.py), RK4, impulse and noise injection, statuses, and the controller's law and
internal state through its compiled law (control/base.py, CompiledLaw; engine/controllers.py),
looping over steps and runs in one compiled function per law (engine/kernel.py) that releases
the GIL, so a batch is dealt round-robin to `threads()` threads (one dispatcher to compile,
nothing to launch for a single run). Why numba: it compiles the generated straight-line code as
it is and caches the machine code on disk.

Noise is drawn in numpy by simulate.NoiseStreams (per-run seeded Generators, created by the
caller) and handed to the kernel in segments of whole noise chunks, so both engines see identical
noise and memory stays bounded for long runs. Plant parameters are per run: `params` is one PlantParams or a sequence
of one per run. `start` gives a Stepper, which advances a batch a number of control periods at a
time and keeps its state between calls (simulate_batch is one Stepper run to the end).

A controller whose class has no compiled law gets None back, and one notice per class
(EngineNotice): the caller runs it on the numpy engine. The first run of a law after an install
or a change of the engine's or the law's code compiles its kernel for about 10 s and says so once
(EngineNotice); later processes load it from numba's on-disk cache. Importing this package does
not import numba.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

PACKAGE_DIR = Path(__file__).resolve().parent.parent
CONTROL_DIR = PACKAGE_DIR / "control"
STATUSES = ("stabilised", "unsettled", "fell", "left_workspace", "diverged")   # simulate.STATUSES, kernel codes
SEGMENT_RUN_PERIODS = 1 << 19      # noise handed over per call: runs x control periods (24 MB)
RUN_STEPS_PER_CALL = 1 << 16       # runs x steps per kernel call: some 0.05 s, then Python runs again
_warned: set[str] = set()
_digest: str | None = None
_steps_taken = 0                   # RK4 steps the kernel took in this process, summed over runs
_threads: int | None = None
_pools: dict[tuple[int, int], ThreadPoolExecutor] = {}


class EngineNotice(UserWarning):
    """What the compiled engine tells the user: compiling now, or running a controller on numpy."""


def _notify(key: str, message: str) -> None:
    if key not in _warned:
        _warned.add(key)
        warnings.warn(message, EngineNotice, stacklevel=3)


def _source_digest() -> str:
    """Hash of the code compiled into the kernels (numba's cache tracks only each function's own file):
    the engine, the dynamics and the built-in controllers' compiled laws; once per process."""
    global _digest
    if _digest is None:
        digest = hashlib.sha256()
        for path in sorted(Path(__file__).parent.glob("*.py")) + sorted(CONTROL_DIR.glob("*_compiled.py")) + [
                PACKAGE_DIR / "model" / "_dynamics_generated.py", PACKAGE_DIR / "model" / "dynamics.py",
                PACKAGE_DIR / "model" / "dynamics_compiled.py"]:
            digest.update(path.read_bytes())
        _digest = digest.hexdigest()[:16]
    return _digest


def _drop_stale(cache_path: Path, patterns: tuple[str, ...]) -> None:
    """Delete the cache indexes matching `patterns` in `cache_path` if the code they were built from changed."""
    stamp = cache_path / "spatialpend_kernel.digest"
    digest = _source_digest()
    if not stamp.is_file() or stamp.read_text() != digest:
        for pattern in patterns:              # callees are cached by their own file only
            for index in cache_path.glob(pattern):
                index.unlink()
        cache_path.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)


def _prepare_cache(form, name: str) -> None:
    """Drop cached machine code built from code that changed since; say when compiling `name`'s kernel.

    Once per kernel and process (after that numba holds the machine code in memory)."""
    advance = form.advance
    if advance.signatures:
        return
    try:
        cache = advance._cache
        _drop_stale(Path(cache.cache_path), ("kernel.*.nbi", "controllers.*.nbi", "plant.*.nbi"))
        law_cache = getattr(getattr(form.law.output, "_cache", None), "cache_path", None)
        if law_cache and Path(law_cache).resolve().parent == CONTROL_DIR:   # the built-in laws' cache
            _drop_stale(Path(law_cache), ("*_compiled.*.nbi",))
        cached = any(key[2][1] == cache.law_key for key in cache._cache_file._load_index())
    except (AttributeError, OSError, TypeError, IndexError):   # another numba layout, no cache or a read-only one
        cached = False
    if not cached:
        _notify(f"compiling:{name}", f"compiling the simulation kernel for {name} (once; numba caches it on disk), "
                                     "about 10 s ...")


def _form(controller):
    """The controller's compiled form (engine.controllers), its cache made ready; None without a compiled law."""
    from spatialpend_cli.engine import controllers

    form = controllers.compiled_form(controller, _source_digest())
    if form is not None:
        _prepare_cache(form, controller.name)
    return form


class Stepper:
    """A batch on the compiled kernel, advanced a number of control periods at a time (`advance`), its
    state kept between calls: stepping in segments gives the runs of one simulate_batch call.

    `state` (kernel.RunState) is the runs' state between segments; a caller may write the controller's
    internal state `state.z` (n, n_internal) there (control.ExternalCommand: the command to hold over
    the next segment). `rig_state()` is the rig's memory there in the numpy engine's form. `period` is
    the number of control periods done, `done` says whether every run has ended or reached the duration;
    `result()` is simulate_batch's (the BatchResult fields). Build one with `start`.
    """

    def __init__(self, controller, form, params, settings, dist, noise, record: bool, rig, initial_internal,
                 initial_rig):
        from spatialpend_cli.engine import kernel
        from spatialpend_cli.model import dynamics_compiled as plant
        from spatialpend_cli.rig import quantise

        self.controller, self.form, self.settings, self.noise, self.record = controller, form, settings, noise, record
        self.rig = kernel.rig_data(settings) if rig is None else rig
        n, cs = dist.n_runs, settings.control_steps
        x = np.array(dist.x0, dtype=float)
        y0 = quantise(x[:, :4] + noise.period(0)[1], self.rig.quantum)
        z0 = controller.initial_internal(y0) if initial_internal is None else initial_internal
        z0 = _internal_state(z0, n, controller.n_internal)
        self.chunk = noise.actuator.shape[1]       # periods per Generator draw (simulate.NOISE_CHUNK)
        self.state = kernel.RunState.start(x, z0, y0, self.rig.delay, settings.duration, settings.settle_tolerance)
        if initial_rig is not None:
            _seed_rig(self.state, initial_rig, self.rig.delay)
        self.recording = kernel.Recording.empty(n, settings.n_steps // settings.record_stride + 1 if record else 0)
        self.loop = kernel.LoopSettings(settings.dt, settings.n_steps, cs, settings.record_stride, settings.fall_angle,
                                        settings.settle_tolerance, settings.s5_range[0], settings.s5_range[1],
                                        np.asarray(settings.u_max, dtype=float))
        self.rows = plant.plant_rows(params, n)
        self.windows = np.ascontiguousarray(dist.impulse_windows, dtype=float)
        torque = np.asarray(dist.impulse_torque, dtype=float)      # (n, 2) one torque for all windows, or (n, k, 2)
        self.torque = np.ascontiguousarray(torque if torque.ndim == 3 else np.broadcast_to(torque[:, None],
                                                                                          self.windows.shape))
        self.n_periods = -(-settings.n_steps // cs)
        noisy = noise.actuator_on or noise.measurement_on
        self.periods_per_call = max(1, SEGMENT_RUN_PERIODS // (n * self.chunk)) * self.chunk if noisy else self.n_periods
        self.period = 0

    @property
    def done(self) -> bool:
        from spatialpend_cli.engine import kernel

        return self.period >= self.n_periods or not np.any(self.state.code == kernel.RUNNING)

    def advance(self, periods: int | None = None) -> "Stepper":
        """Integrate the next `periods` control periods (None: to the end of the runs)."""
        if periods is not None and periods < 1:
            raise ValueError(f"periods must be at least 1, got {periods}")
        cs, n = self.settings.control_steps, self.state.x.shape[0]
        target = self.n_periods if periods is None else min(self.n_periods, self.period + periods)
        while self.period < target and not self.done:
            first = self.period
            last = min(target, first + self.periods_per_call)
            actuator, measurement = _noise_segment(self.noise, first, last, n, self.chunk)
            _advance(self.form.advance, first * cs, min(self.settings.n_steps, last * cs), first, self.loop,
                     self.form.data, self.form.flags, self.rig, self.rows, self.windows, self.torque, actuator,
                     measurement, self.state, self.recording)
            self.period = last
        return self

    def rig_state(self):
        """The rig's memory before the next control instant P = `period`, as rig.RigState (the numpy
        engine's form, what `start` takes as initial_rig): y_P-1, v_P-1, the commands in flight c_P-d ..
        c_P-1 oldest first (read from the ring buffer, c_j in slot j mod (d + 1)), c_P-1, u_P-1, e(t_P)."""
        from spatialpend_cli.rig import RigState

        st, d = self.state, self.rig.delay
        slots = [(self.period - j) % (d + 1) for j in range(d, 0, -1)]
        return RigState(st.y.copy(), st.rates.copy(), st.in_flight[:, slots].copy(), st.command.copy(), st.u.copy(),
                        st.effort.copy())

    def result(self) -> dict:
        return _result(self.controller, self.settings, self.state, self.recording, self.form.flags.has_estimate,
                       self.record)


def _seed_rig(state, memory, delay: int) -> None:
    """Write the rig's memory before the first instant (rig.RigState, held (n, delay, 2)) into a fresh RunState:
    c_-d .. c_-1 into ring slots 1 .. d (c_j in slot j mod (d + 1))."""
    n = state.x.shape[0]
    held = np.asarray(memory.held, dtype=float)
    if held.shape != (n, delay, 2):
        raise ValueError(f"initial_rig.held of shape {held.shape}: the rig's commands in flight are ({n}, {delay}, 2)")
    for target, value in ((state.y, memory.y_previous), (state.rates, memory.rate), (state.command, memory.command),
                          (state.u, memory.applied), (state.effort, memory.effort)):
        target[:] = value
    state.in_flight[:, 1:] = held


def _internal_state(z0, n: int, n_internal: int) -> np.ndarray:
    z0 = np.array(z0, dtype=float)
    if z0.shape != (n, n_internal):
        raise ValueError(f"initial_internal of shape {z0.shape}: the controller's internal state is ({n}, {n_internal})")
    return z0


def start(controller, params, settings, dist, noise, record: bool = True, rig=None,
          initial_internal: np.ndarray | None = None, initial_rig=None) -> Stepper | None:
    """A Stepper of the batch simulate_batch would run, at t = 0; None (and a notice) if the controller has
    no compiled form. initial_internal (n, n_internal): the controller's internal state at t = 0 in place
    of its initial_internal(y0) (an estimate error, a held command). initial_rig (rig.RigState, held
    (n, d, 2)): the rig's memory before the first instant in place of rig.initial_rig_state(y0, d) (the
    last measurement and filtered rate, the commands in flight, the last applied command, the lag's
    output), as simulate.simulate_batch takes it."""
    form = _form(controller)
    if form is None:
        _notify(f"fallback:{type(controller).__name__}",
                f"controller {controller.name!r} has no compiled form: it runs on the numpy engine")
        return None
    return Stepper(controller, form, params, settings, dist, noise, record, rig, initial_internal, initial_rig)


def simulate_batch(controller, params, settings, dist, noise, record: bool = True, rig=None,
                   initial_internal: np.ndarray | None = None, initial_rig=None) -> dict | None:
    """simulate.simulate_batch on the compiled kernel: the fields of its BatchResult, or None (and a
    warning) if the controller has no compiled form.

    noise: simulate.NoiseStreams(dist), fresh; params: one PlantParams or one per run; rig: a
    kernel.RigData, or None for the settings' own rig; initial_internal and initial_rig as for `start`.
    """
    stepper = start(controller, params, settings, dist, noise, record, rig, initial_internal, initial_rig)
    return None if stepper is None else stepper.advance().result()


def integrate_held_input(params, x0: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """(n, n_steps + 1, 8): the plant alone from x0 (n, 8) under the input tau (n, n_steps, 2), each
    row held over its step, RK4 (validate's open loops).

    The kernel with no controller, no fall angle and no slider limit: a run ends (NaN after) where
    its loop cannot close or nears its tangent assembly (dynamics.configuration_valid) or the state
    stops being finite."""
    from spatialpend_cli.control import ZeroInput
    from spatialpend_cli.engine import kernel
    from spatialpend_cli.model import dynamics_compiled as plant

    n, n_steps = tau.shape[:2]
    none = _form(ZeroInput())
    x = np.array(x0, dtype=float)
    state = kernel.RunState.start(x, np.zeros((n, 0)), x[:, :4].copy(), 0, n_steps * dt, 0.0)
    recording = kernel.Recording.empty(n, n_steps + 1)
    loop = kernel.LoopSettings(dt, n_steps, 1, 1, np.inf, 0.0, -np.inf, np.inf, np.full(2, np.inf))
    ideal = kernel.RigData(dt, np.zeros(4), kernel.VELOCITY_TRUE, 1.0, 0, np.full(2, np.inf), 0.0)
    no_push = np.full((n, 1, 2), np.nan)
    _advance(none.advance, 0, n_steps, 0, loop, none.data, none.flags, ideal, plant.plant_rows(params, n), no_push,
             np.zeros((n, 1, 2)), np.ascontiguousarray(tau, dtype=float), np.zeros((n, 0, 4)), state, recording)
    return recording.x


def load_kernel() -> None:
    """Compile the kernels of the built-in controllers and of control.ExternalCommand (the Gymnasium
    env's), or load them from the disk cache, now (before forking processes that use them): one step of
    each on a placeholder plant, whose NaN ends the run at once."""
    from spatialpend_cli.config import DEFAULT_CONFIG, load_config
    from spatialpend_cli.control import BUILT_IN, ExternalCommand
    from spatialpend_cli.engine import kernel
    from spatialpend_cli.model.dynamics_compiled import PLANT_ROW_NAMES

    cfg = load_config(DEFAULT_CONFIG)
    with np.errstate(all="ignore"):
        for controller in [spec.build(cfg) for spec in BUILT_IN] + [ExternalCommand()]:
            form = _form(controller)
            if form is None:
                continue
            state = kernel.RunState.start(np.zeros((1, 8)), np.zeros((1, controller.n_internal)), np.zeros((1, 4)), 0,
                                          1e-4, 0.0)
            loop = kernel.LoopSettings(1e-4, 1, 1, 1, np.inf, 0.0, -np.inf, np.inf, np.full(2, np.inf))
            ideal = kernel.RigData(1e-4, np.zeros(4), kernel.VELOCITY_TRUE, 1.0, 0, np.full(2, np.inf), 0.0)
            _advance(form.advance, 0, 1, 0, loop, form.data, form.flags, ideal, np.zeros((1, len(PLANT_ROW_NAMES))),
                     np.full((1, 1, 2), np.nan), np.zeros((1, 1, 2)), np.zeros((1, 0, 2)), np.zeros((1, 0, 4)), state,
                     kernel.Recording.empty(1, 0))


def simulate_groups(controllers, settings, group: np.ndarray, params, dist, noise_streams, record: bool = True
                    ) -> dict | None:
    """simulate.simulate_groups on the compiled kernel: the fields of its BatchResult, or None (and a
    warning) if a group's controller has no compiled form.

    settings: one SimulationSettings per run (its control period and rig), group: each run's index
    into controllers. One kernel call per set of runs sharing controller and settings; the runs are
    independent, so splitting the batch changes no run. noise_streams(dist) makes the noise streams
    of a part of the batch (simulate.NoiseStreams); params as for simulate_batch.
    """
    from spatialpend_cli.control.base import has_compiled_law
    from spatialpend_cli.model import dynamics_compiled as plant

    missing = [c for c in controllers if not has_compiled_law(type(c))]
    if missing:
        _notify(f"fallback:{type(missing[0]).__name__}",
                f"controller {missing[0].name!r} has no compiled form: the batch runs on the numpy engine")
        return None
    rows = plant.plant_rows(params, dist.n_runs)
    sets: dict[tuple, list[int]] = {}
    for i, (g, run_settings) in enumerate(zip(group, settings)):
        sets.setdefault((int(g), id(run_settings)), []).append(i)
    parts = []
    for (g, _), members in sets.items():
        runs = np.array(members)
        part = dataclasses.replace(dist, **{f.name: getattr(dist, f.name)[runs] for f in dataclasses.fields(dist)})
        parts.append((runs, simulate_batch(controllers[g], rows[runs], settings[members[0]], part, noise_streams(part),
                                           record)))
    fields = {}
    for name, value in parts[0][1].items():       # per-run arrays back in run order, NaN where a group has none
        arrays = [f[name] for _, f in parts]
        if name in ("t", "stabilised_definition", "design") or all(a is None for a in arrays):
            fields[name] = value
            continue
        like = next(a for a in arrays if a is not None)
        dtype = np.result_type(*(a for a in arrays if a is not None))   # statuses: the longest string of any group
        merged = np.full((dist.n_runs, *like.shape[1:]), np.nan) if like.dtype.kind == "f" else np.empty(
            (dist.n_runs, *like.shape[1:]), dtype=dtype)
        for (runs, _), array in zip(parts, arrays):
            if array is not None:
                merged[runs] = array
        fields[name] = merged
    designs = [c.design() for c in controllers]
    return fields | {"design": designs[0], "designs": designs, "group": group}


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity where the system has one, else all of them)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def threads() -> int:
    """Threads a batch is split over: set_threads(n), else the CPUs this process may use
    (NUMBA_NUM_THREADS overrides, as for numba's own thread pool)."""
    return _threads or int(os.environ.get("NUMBA_NUM_THREADS") or usable_cpus())


def set_threads(n: int | None) -> None:
    """Split batches over n threads from now on (None: back to the default of `threads`)."""
    global _threads
    if n is not None and n < 1:
        raise ValueError(f"threads must be at least 1, got {n}")
    _threads = n


def _advance(advance, k0, k1, p0, *args) -> None:
    """The kernel `advance` (kernel.kernel_for) of every running run over steps [k0, k1), in calls of at
    most RUN_STEPS_PER_CALL run-steps (whole control periods), so that Python (and Ctrl-C) gets its turn
    every 0.05 s or so;
    splitting changes no result (a run's state is carried in `state` from call to call)."""
    from spatialpend_cli.engine import kernel

    loop, state = args[0], args[-2]
    k = k0
    while k < k1:
        running = np.flatnonzero(state.code == kernel.RUNNING)
        if not len(running):
            return
        periods = max(1, RUN_STEPS_PER_CALL // (len(running) * loop.control_steps))
        end = min(k1, (k // loop.control_steps + periods) * loop.control_steps)
        _advance_share(advance, running, k, end, p0, *args)
        _count_steps(running, k, end, loop.dt, state)
        k = end


def _count_steps(runs, k0: int, k1: int, dt: float, state) -> None:
    """Add the steps the runs `runs` took in [k0, k1): up to k1, or to the step at which a run ended."""
    from spatialpend_cli.engine import kernel

    global _steps_taken
    ended = np.rint(state.end_time[runs] / dt).astype(np.int64)
    last = np.where(state.code[runs] == kernel.RUNNING, k1, np.clip(ended, k0, k1))
    _steps_taken += int(np.sum(last - k0))


def steps_taken() -> int:
    """The RK4 steps taken so far, summed over runs: by the compiled kernel and by the numpy reference
    engine (simulate.rk4_step adds its rows), in this process and in the worker processes whose counts
    were handed back with add_steps_taken (cost.py's estimates are checked against it)."""
    return _steps_taken


def add_steps_taken(n: int) -> None:
    """Count ``n`` run-steps taken for this process: by the numpy engine here, or by the kernel in another
    process (a sweep's chunk worker)."""
    global _steps_taken
    _steps_taken += int(n)


def _advance_share(advance, running, k0, k1, p0, *args) -> None:
    """`advance` of the runs `running`, dealt round-robin to `threads()` threads (the kernel
    releases the GIL; neighbouring runs of a sweep cost alike, so the shares stay even)."""
    n_threads = min(threads(), len(running))
    if n_threads <= 1:
        advance(running, k0, k1, p0, *args)
        return
    pool = _thread_pool(n_threads - 1)           # the calling thread takes the first share itself
    shares = [pool.submit(advance, running[i::n_threads].copy(), k0, k1, p0, *args) for i in range(1, n_threads)]
    advance(running[::n_threads].copy(), k0, k1, p0, *args)
    for share in shares:
        share.result()


def _thread_pool(n_threads: int) -> ThreadPoolExecutor:
    """A pool of n_threads threads of this process, kept between calls (a forked child makes its own:
    it inherits the pool but not its threads)."""
    key = (os.getpid(), n_threads)
    if key not in _pools:
        _pools[key] = ThreadPoolExecutor(n_threads, thread_name_prefix="spatialpend-engine")
    return _pools[key]


def _noise_segment(noise, first: int, last: int, n: int, chunk: int):
    """Held noise of control periods [first, last), (n, periods, 2) and (n, periods, 4); 0 periods when off."""
    if not (noise.actuator_on or noise.measurement_on):
        return np.zeros((n, 0, 2)), np.zeros((n, 0, 4))
    parts = []
    for c in range(first // chunk, -(-last // chunk)):
        noise.period(c * chunk)               # refills the chunk's arrays (simulate.NoiseStreams), maybe in place
        parts.append((noise.actuator.copy(), noise.measurement.copy()))
    actuator = np.concatenate([a for a, _ in parts], axis=1)[:, first % chunk: first % chunk + last - first]
    measurement = np.concatenate([m for _, m in parts], axis=1)[:, first % chunk: first % chunk + last - first]
    return np.ascontiguousarray(actuator), np.ascontiguousarray(measurement)


def _result(controller, settings, state, recording, has_estimate: bool, record: bool) -> dict:
    """The BatchResult fields from the kernel's run state: final statuses as in simulate.simulate_batch."""
    code = state.code.copy()
    survived = code == -1
    settled = state.last_outside <= settings.duration - settings.settle_window + 1e-12
    code[survived] = np.where(settled[survived], STATUSES.index("stabilised"), STATUSES.index("unsettled"))
    rms = np.sqrt(state.sum_u2 / np.maximum(state.n_u, 1)[:, None])
    fields = dict(
        status=np.array([STATUSES[c] for c in code]), end_time=state.end_time, max_abs_alpha=state.max_alpha,
        max_abs_beta=state.max_beta, settling_time=np.where(code == 0, np.maximum(state.last_outside, 0.0), np.nan),
        rms_tau2=rms[:, 0], rms_f5=rms[:, 1], stabilised_definition=settings.stabilised_definition(),
        design=controller.design())
    if record:
        fields |= dict(t=np.arange(recording.x.shape[1]) * settings.record_stride * settings.dt, x=recording.x,
                       u=recording.u, disturbance=recording.disturbance,
                       x_hat=recording.x_hat if has_estimate else None)
        fields |= dict(y=recording.y, effort=recording.effort)
    return fields
