"""The compiled engine (`simulation.engine: compiled`): the numpy reference engine's loop in numba (kernel.py).

Same contract, rules and results as numpy_engine.py (equal to 1e-10, tests/test_engine.py): the
plant (model/dynamics_compiled.py: the generated M, C and the LDL^T solve, compiled from the same
code), RK4, impulse and noise injection, the rig's steps (rig.py's numba forms), the statuses, and
the controller's law and internal state through its compiled law (control/base.py, CompiledLaw),
looping over steps and runs in one compiled function per law that releases the GIL, so a batch is
dealt round-robin to `threads()` threads (one dispatcher to compile, nothing to launch for a single
run). Why numba: it compiles the generated straight-line code as it is and caches the machine code
on disk.

Noise is drawn in numpy by disturbances.NoiseStreams (per-run seeded Generators) and handed to the
kernel in segments of whole noise chunks, so both engines see identical noise and memory stays
bounded for long runs. A Stepper runs one set of runs sharing controller and settings; `simulate`
splits a mixed plan into such sets (the runs are independent, so splitting changes no run).

A controller whose class has no compiled law gets None back, and one notice per class
(EngineNotice): the caller runs it on the numpy engine. The first run of a law after an install
or a change of the engine's or the law's code compiles its kernel for about 10 s and says so once
(EngineNotice); later processes load it from numba's on-disk cache. Importing this module does
not import numba.
"""
from __future__ import annotations

import hashlib
import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from spatialpend_cli.model import dynamics
import spatialpend_cli.sim.rig as rig_model
from spatialpend_cli.sim.disturbances import NOISE_CHUNK, NoiseStreams
from spatialpend_cli.sim.loop_state import LoopLayout
from spatialpend_cli.sim.outcome import RUNNING, BatchResult, add_steps_taken

PACKAGE_DIR = Path(__file__).resolve().parent.parent
SEGMENT_RUN_PERIODS = 1 << 19      # noise handed over per call: runs x control periods (24 MB)
RUN_STEPS_PER_CALL = 1 << 16       # runs x steps per kernel call: some 0.05 s, then Python runs again
_warned: set[str] = set()
_digest: str | None = None
_threads: int | None = None
_pools: dict[tuple[int, int], ThreadPoolExecutor] = {}
_kernels: dict[int, tuple] = {}    # id(law) -> (law, its kernel); the law kept so its id stays its own


class EngineNotice(UserWarning):
    """What the compiled engine tells the user: compiling now, or running a controller on numpy."""


def notify(key: str, message: str) -> None:
    """Warn `message` (EngineNotice) once per process and `key`."""
    if key not in _warned:
        _warned.add(key)
        warnings.warn(message, EngineNotice, stacklevel=3)


def _source_digest() -> str:
    """Hash of the code compiled into the kernels (numba's cache tracks only each function's own file):
    the kernel, the rig's numba forms, the status codes, the dynamics and the built-in controllers'
    compiled laws; once per process."""
    global _digest
    if _digest is None:
        digest = hashlib.sha256()
        sim, model = PACKAGE_DIR / "sim", PACKAGE_DIR / "model"
        for path in [sim / "kernel.py", sim / "rig.py", sim / "outcome.py", model / "_dynamics_generated.py",
                     model / "dynamics.py", model / "dynamics_compiled.py",
                     *sorted((PACKAGE_DIR / "control").glob("*_compiled.py"))]:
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


class CompiledForm(NamedTuple):
    """What the kernel runs a controller with."""

    advance: object              # kernel.kernel_for(law): the numba dispatcher
    data: tuple                  # law.pack(controller)
    flags: object                # kernel.LawFlags
    law: object                  # the control.base.CompiledLaw


def compiled_form(controller) -> CompiledForm | None:
    """The controller's CompiledForm, its kernel made once per process and its cache made ready; None if its
    class has no compiled law (control/base.py)."""
    from spatialpend_cli.control.base import compiled_law_of, has_compiled_law
    import spatialpend_cli.sim.kernel as kernel

    if not has_compiled_law(type(controller)):
        return None
    law = compiled_law_of(type(controller))
    entry = _kernels.get(id(law))
    made = entry is None
    if made:
        entry = _kernels[id(law)] = (law, kernel.kernel_for(law, kernel.law_key(law, _source_digest())))
    n_internal = int(controller.n_internal)
    has_estimate = law.estimate is not None and controller.state_estimate(np.zeros((1, n_internal))) is not None
    flags = kernel.LawFlags(updates=law.update is not None and n_internal > 0
                            and bool(getattr(controller, "updates_internal", True)),
                            integrates=law.derivative is not None and n_internal > 0
                            and bool(getattr(controller, "integrates_internal", True)),
                            has_estimate=has_estimate)
    form = CompiledForm(entry[1], tuple(law.pack(controller)), flags, law)
    if made:
        _prepare_cache(form, controller.name)
    return form


def _prepare_cache(form: CompiledForm, name: str) -> None:
    """Drop cached machine code built from code that changed since; say when compiling `name`'s kernel.

    Once per kernel and process, when compiled_form makes the kernel (after that numba holds the machine code in
    memory)."""
    from spatialpend_cli.model import dynamics_compiled

    advance = form.advance
    if advance.signatures:
        return
    try:
        cache = advance._cache
        _drop_stale(Path(cache.cache_path), ("kernel.*.nbi",))
        _drop_stale(Path(dynamics_compiled.configuration_valid._cache.cache_path), ("dynamics_compiled.*.nbi",))
        law_cache = getattr(getattr(form.law.output, "_cache", None), "cache_path", None)
        if law_cache and Path(law_cache).resolve().parent == PACKAGE_DIR / "control":   # the built-in laws' cache
            _drop_stale(Path(law_cache), ("*_compiled.*.nbi",))
        cached = any(key[2][1] == cache.law_key for key in cache._cache_file._load_index())
    except (AttributeError, OSError, TypeError, IndexError):   # another numba layout, no cache or a read-only one
        cached = False
    if not cached:
        notify(f"compiling:{name}", f"compiling the simulation kernel for {name} (once; numba caches it on disk), "
                                    "about 10 s ...")


class Stepper:
    """A set of runs on the compiled kernel (one controller and settings), advanced a number of control
    periods at a time, its state kept between calls: stepping in segments gives the runs of one call.

    Between periods: `loop_state()` is every run's loop state (loop_state.py), `seen` what a full-state
    law would see at the coming instant, `steps_since_start`, `x`, `codes` and `applied()` the steps since
    each run started, the plant's states, the status codes and the commands applied over the last period.
    `advance(periods, commands)` integrates, the loop's input commands in place of the law's where given; `restart(rows, ...)` begins new runs in some rows (a Gymnasium env's episodes: each
    row its own clock for the impulses, the noise and the update of its first instant). `result()` is
    the BatchResult. Build one with `start`.
    """

    def __init__(self, plan, form: CompiledForm, record: bool, initial_state: np.ndarray | None):
        from spatialpend_cli.control.bank import ControllerBank
        from spatialpend_cli.model.dynamics_compiled import plant_rows
        import spatialpend_cli.sim.kernel as kernel

        (self.controller,), (settings,) = plan.controllers, plan.settings
        self.plan, self.form, self.settings, self.record = plan, form, settings, record
        self.rig = rig_model.rig_data(settings.rig)
        self.rig_rows = settings.rig.take(np.zeros(plan.n_runs, dtype=int))    # every run's row (one settings)
        self.layout = LoopLayout(self.controller.n_internal, self.rig.delay)
        self.noise = NoiseStreams(plan.disturbances)
        n, cs = plan.n_runs, settings.control_steps
        _, measurement0 = self.noise.period(0)
        self.bank = ControllerBank([self.controller])
        state = plan.fresh_state(self.layout, self.bank, measurement0) if initial_state is None else initial_state
        self.state = kernel.RunState.start(*self.layout.split(state), settings.duration, settings.settle_tolerance)
        self.recording = kernel.Recording.empty(n, settings.n_steps // settings.record_stride + 1 if record else 0)
        self.loop = kernel.LoopSettings(settings.dt, settings.n_steps, cs, settings.record_stride, settings.fall_angle,
                                        settings.settle_tolerance, settings.s5_range[0], settings.s5_range[1],
                                        np.asarray(settings.u_max, dtype=float))
        dist = plan.disturbances
        self.rows = plant_rows(plan.plant, n)
        self.windows = np.ascontiguousarray(dist.impulse_windows, dtype=float)
        torque = np.asarray(dist.impulse_torque, dtype=float)      # (n, 2) one torque for all windows, or (n, k, 2)
        self.torque = np.ascontiguousarray(torque if torque.ndim == 3 else np.broadcast_to(torque[:, None],
                                                                                          self.windows.shape))
        self.n_periods = -(-settings.n_steps // cs)
        noisy = self.noise.actuator_on or self.noise.measurement_on
        self.periods_per_call = (max(1, SEGMENT_RUN_PERIODS // (n * NOISE_CHUNK)) * NOISE_CHUNK if noisy
                                 else self.n_periods)
        self.started = np.zeros(n, dtype=np.int64)     # the period each run started at
        self.period = 0
        self._kernel = FastCall(form.advance)
        # the kernel's arguments that stay the same objects (restart writes into rows, windows and torque)
        self._fixed_arguments = (self.loop, form.data, form.flags, self.rig, self.rows, self.windows, self.torque)
        self._running = np.flatnonzero(self.state.code == RUNNING)   # the runs running after the last kernel call
        self.coming = kernel.Coming(noise=np.zeros((n, dynamics.N_Q)), started=self.started,
                                    seen=np.zeros((n, dynamics.N_X)), steps=np.zeros(n, dtype=np.int64))
        self._sense_coming = FastCall(kernel.sense_coming)
        self._applied_columns = rig_model.memory_columns(self.rig.delay)["applied"]
        self._no_inputs = np.zeros((n, 0, dynamics.N_U))
        self._noise_off = (np.zeros((n, 0, dynamics.N_U)), np.zeros((n, 0, dynamics.N_Q)))

    @property
    def done(self) -> bool:
        return self.period >= self.n_periods or not np.any(self.state.code == RUNNING)

    @property
    def x(self) -> np.ndarray:
        return self.state.x

    @property
    def codes(self) -> np.ndarray:
        return self.state.code

    def applied(self) -> np.ndarray:
        """(n, 2) the commands applied over the last period (after delay, rate limit and saturation): a view of
        the state, which advance and restart write in place."""
        return self.state.memory[:, self._applied_columns]

    def _noise(self, first: int, last: int) -> tuple[np.ndarray, np.ndarray]:
        """Held noise of control periods [first, last), (n, periods, 2) and (n, periods, 4), each run's from
        the period it started at; 0 periods for a stream that is off."""
        n, noise = self.state.x.shape[0], self.noise
        if not (noise.actuator_on or noise.measurement_on):
            return self._noise_off
        if np.any(self.started):                  # runs started at other periods: each period of each run
            rows = np.arange(n)
            parts = [noise.at(rows, p - self.started) for p in range(first, last)]
            return (np.ascontiguousarray(np.stack([a for a, _ in parts], axis=1)),
                    np.ascontiguousarray(np.stack([m for _, m in parts], axis=1)))
        parts = []
        for c in range(first // NOISE_CHUNK, -(-last // NOISE_CHUNK)):
            noise.period(c * NOISE_CHUNK)         # refills the chunk's arrays (NoiseStreams), maybe in place
            parts.append((noise.actuator.copy(), noise.measurement.copy()))
        window = slice(first % NOISE_CHUNK, first % NOISE_CHUNK + last - first)
        actuator = np.concatenate([a for a, _ in parts], axis=1)[:, window] if noise.actuator_on else np.zeros((n, 0, 2))
        measurement = (np.concatenate([m for _, m in parts], axis=1)[:, window] if noise.measurement_on
                       else np.zeros((n, 0, 4)))
        return np.ascontiguousarray(actuator), np.ascontiguousarray(measurement)

    def advance(self, periods: int | None = None, commands: np.ndarray | None = None) -> "Stepper":
        """Integrate the next `periods` control periods (None: to the end of the runs). commands (n, periods,
        2): the loop's input over those periods in place of the law's commands (ended runs' rows unread)."""
        if periods is not None and periods < 1:
            raise ValueError(f"periods must be at least 1, got {periods}")
        cs, n_steps = self.settings.control_steps, self.settings.n_steps
        target = self.n_periods if periods is None else min(self.n_periods, self.period + periods)
        given = None if commands is None else np.asarray(commands, dtype=float)
        if given is not None and given.shape != (self.state.x.shape[0], target - self.period, dynamics.N_U):
            raise ValueError(f"commands of shape {given.shape} for {self.state.x.shape[0]} runs and "
                             f"{target - self.period} periods")
        origin = self.period
        while self.period < target and len(self._running):     # until the target, or every run has ended
            first = self.period
            last = min(target, first + self.periods_per_call)
            actuator, measurement = self._noise(first, last)
            if given is None:
                inputs = self._no_inputs
            elif last - first == given.shape[1] and given.flags.c_contiguous:    # an env's period: as given
                inputs = given
            else:
                inputs = np.ascontiguousarray(given[:, first - origin: last - origin])
            if self.noise.measurement_on:         # the measurement at the instant after, for `coming`
                self.coming.noise[:] = self._noise(last, last + 1)[1][:, 0]
            self._running = _advance(self._kernel, first * cs, min(n_steps, last * cs), first, self._running,
                                     (*self._fixed_arguments, actuator, measurement, inputs, self.state,
                                      self.recording, self.coming))
            self.period = last
        return self

    @property
    def seen(self) -> np.ndarray:
        """(n, 8) what a full-state law sees at the coming instant (rig.sense_run with the noise the kernel gets
        there), before any command is known: a policy's observation (a run that has ended: at its end).
        Written in place by every advance and restart."""
        return self.coming.seen

    @property
    def steps_since_start(self) -> np.ndarray:
        """(n,) int64 each run's steps since it started (its end step where it ended), written in place."""
        return self.coming.steps

    def loop_state(self) -> np.ndarray:
        """(n, layout.size) every run's loop state at the coming instant P (loop_state.py: z after the jump
        there, which sees period P's measurement); NaN rows where a run has ended."""
        state = self.state
        z = state.z
        updating = state.instants > 0
        if updating.any():
            _, measurement = self._noise(self.period, self.period + 1)
            noise = measurement[:, 0] if measurement.shape[1] else np.zeros((state.x.shape[0], dynamics.N_Q))
            applied = state.memory[:, self._applied_columns]
            with np.errstate(invalid="ignore", over="ignore"):
                y = rig_model.measure(self.rig_rows, state.x[:, : dynamics.N_Q], noise)
                updated = self.controller.internal_update(y, state.command, applied, z)
            z = np.where(updating[:, None], updated, z)
        out = self.layout.pack(state.x, z, state.memory)
        out[state.code != RUNNING] = np.nan
        return out

    def restart(self, rows, x0: np.ndarray | None = None, state: np.ndarray | None = None,
                seeds: np.ndarray | None = None, plant=None) -> None:
        """Begin new runs in `rows` at the coming instant: from plant states x0 (the controller and the rig
        starting as at t = 0) or from loop states `state`; their noise from their own period 0 (with
        `seeds`, new streams), their impulses shifted to their start, `plant` (PlantParams, one per row) if
        given. The other rows go on as they were."""
        from spatialpend_cli.model.dynamics_compiled import plant_row
        import spatialpend_cli.sim.kernel as kernel

        rows = np.asarray(rows, dtype=int)
        for i, row in enumerate(rows):
            if seeds is not None:
                self.noise.restart(row, seeds[i])
            if plant is not None:
                self.rows[row] = plant_row(plant[i])
        self.windows[rows] = self.plan.disturbances.impulse_windows[rows] + self.period * self.settings.period
        self.started[rows] = self.period
        if state is None:
            _, measurement = self.noise.at(rows, np.zeros(len(rows), dtype=int))
            x0 = np.asarray(x0, dtype=float).reshape(len(rows), dynamics.N_X)
            rig = self.settings.rig.take(np.zeros(len(rows), dtype=int))
            y0 = rig_model.measure(rig, x0[:, : dynamics.N_Q], measurement)
            state = self.layout.start(x0, self.controller.initial_internal(y0), y0)
        fresh = kernel.RunState.start(*self.layout.split(state), self.settings.duration, self.settings.settle_tolerance)
        for name, value in fresh._asdict().items():
            getattr(self.state, name)[rows] = value
        self._running = np.flatnonzero(self.state.code == RUNNING)
        if self.noise.measurement_on:
            self.coming.noise[:] = self._noise(self.period, self.period + 1)[1][:, 0]
        self._sense_coming.call(self.rig, self.state, self.coming, self.period, self.settings.control_steps,
                                self.settings.dt)

    def result(self) -> BatchResult:
        st = self.state
        recording = {}
        if self.record:
            r = self.recording
            recording = dict(t=np.arange(r.x.shape[1]) * self.settings.record_stride * self.settings.dt, x=r.x, u=r.u,
                             disturbance=r.disturbance, x_hat=r.x_hat if self.form.flags.has_estimate else None,
                             y=r.y, effort=r.effort, command=r.command)
        return BatchResult.of(st.code, st.end_time, st.max_alpha, st.max_beta, st.last_outside, st.sum_u2, st.n_u,
                              self.settings, [self.controller.design()], self.plan.controller_of, recording)


def start(plan, record: bool = True, initial_state: np.ndarray | None = None) -> Stepper | None:
    """A Stepper of a plan of one controller and settings at t = 0, from the loop states `initial_state`
    (loop_state.py) or as the runs start fresh; None (and a notice) if the controller has no compiled form."""
    if len(plan.controllers) != 1 or len(plan.settings) != 1:
        raise ValueError("a compiled Stepper runs one controller and one set of settings (sim.simulate splits a "
                         "mixed plan)")
    form = compiled_form(plan.controllers[0])
    if form is None:
        controller = plan.controllers[0]
        notify(f"fallback:{type(controller).__name__}",
               f"controller {controller.name!r} has no compiled form: it runs on the numpy engine")
        return None
    return Stepper(plan, form, record, initial_state)


def simulate(plan, record: bool = True, initial_state: np.ndarray | None = None,
             commands: np.ndarray | None = None) -> BatchResult | None:
    """The plan to its end on the compiled kernel, one Stepper per set of runs sharing controller and settings
    (Plan.parts), merged back in run order; None (and a notice) if a controller has no compiled form."""
    from spatialpend_cli.control.base import has_compiled_law

    missing = [c for c in plan.controllers if not has_compiled_law(type(c))]
    if missing:
        notify(f"fallback:{type(missing[0]).__name__}",
               f"controller {missing[0].name!r} has no compiled form: the batch runs on the numpy engine")
        return None
    parts = plan.parts()
    results = []
    for rows, part in parts:
        stepper = start(part, record, None if initial_state is None else initial_state[rows])
        results.append(stepper.advance(None, None if commands is None else commands[rows]).result())
    if len(parts) == 1:           # the part's own result names its controller alone (a design costs eigenvalues)
        return results[0] if len(plan.controllers) == 1 else replace(
            results[0], designs=[c.design() for c in plan.controllers], group=plan.controller_of)
    return _merged(plan, [rows for rows, _ in parts], results)


def _merged(plan, rows: list[np.ndarray], results: list[BatchResult]) -> BatchResult:
    """The per-run arrays of the parts' results back in run order (NaN where a part records none)."""
    fields = {}
    for name, value in vars(results[0]).items():
        arrays = [getattr(r, name) for r in results]
        if name in ("t", "stabilised_definition", "design", "designs", "group") or all(a is None for a in arrays):
            fields[name] = value
            continue
        like = next(a for a in arrays if a is not None)
        dtype = np.result_type(*(a for a in arrays if a is not None))   # statuses: the longest string of any part
        merged = np.full((plan.n_runs, *like.shape[1:]), np.nan) if like.dtype.kind == "f" else np.empty(
            (plan.n_runs, *like.shape[1:]), dtype=dtype)
        for part_rows, array in zip(rows, arrays):
            if array is not None:
                merged[part_rows] = array
        fields[name] = merged
    designs = [c.design() for c in plan.controllers]
    return BatchResult(**fields | {"design": designs[0], "designs": designs, "group": plan.controller_of})


def load_kernel() -> None:
    """Compile the kernels of the built-in controllers and of every network policy, or load them from the disk
    cache, now (before forking processes that use them): one step of each (`none`'s is the kernel of the loop's
    input commands too; one kernel serves every network policy, the env's trained ones included)."""
    from spatialpend_cli.config import DEFAULT_CONFIG, load_config
    from spatialpend_cli.control import BUILT_IN
    from spatialpend_cli.control.network import NetworkPolicy
    from spatialpend_cli.sim.disturbances import quiet_disturbances
    from spatialpend_cli.sim.plan import Plan, plan_from_configs, settings_from_config, simulated_plant

    for spec in BUILT_IN:
        cfg = load_config(DEFAULT_CONFIG, ["simulation.duration_s=1e-4", "simulation.dt_s=1e-4",
                                           "simulation.control_period_s=1e-4", f"simulation.controller={spec.name}"])
        stepper = start(plan_from_configs([cfg]), record=False)
        if stepper is not None:
            stepper.advance()
    still = NetworkPolicy([{"weight": np.zeros((dynamics.N_U, dynamics.N_X)), "bias": np.zeros(dynamics.N_U),
                            "activation": "identity"}])
    start(Plan.single(still, simulated_plant(cfg), settings_from_config(cfg),
                      quiet_disturbances(dynamics.equilibrium_state()[None])), record=False).advance()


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


class FastCall:
    """A numba dispatcher called with arguments whose types never change (a Stepper's arrays, an env's
    buffers), as `fast.call(*args)`: once found, `call` is the machine code compiled for those
    types itself, without the dispatcher's typing of every call (for the kernel's some 40 arrays about
    8 us: as much as a single run's control period costs) or a Python frame of its own. The first call
    compiles or loads the code; the next ones look for it (typing the arguments in Python, some 0.4 ms for
    the kernel, until found), so a run taken to its end in one call never pays that."""

    def __init__(self, dispatcher):
        self.dispatcher = dispatcher
        self.call = self._typed_call
        self._calls = 0

    def _typed_call(self, *args):
        self._calls += 1
        if 2 <= self._calls <= 4:                 # after the first call (a thread of its batch may still be in it)
            overload = self.dispatcher.overloads.get(tuple(self.dispatcher.typeof_pyval(value) for value in args))
            if overload is not None:
                self.call = overload.entry_point
        return self.dispatcher(*args)


def _advance(kernel: FastCall, k0, k1, p0, running: np.ndarray, args: tuple) -> np.ndarray:
    """The kernel (kernel.kernel_for's advance) of the runs `running` (those running) over steps [k0, k1), in
    calls of at most RUN_STEPS_PER_CALL run-steps (whole control periods), so that Python (and Ctrl-C) gets
    its turn every 0.05 s or so; splitting changes no result (a run's state is carried in `state` from call
    to call). `args`: the kernel's after p0. Returns the runs still running."""
    loop, state = args[0], args[-3]
    k = k0
    while k < k1 and len(running):
        periods = max(1, RUN_STEPS_PER_CALL // (len(running) * loop.control_steps))
        end = min(k1, (k // loop.control_steps + periods) * loop.control_steps)
        taken, ended = _advance_share(kernel, running, k, end, p0, args)
        add_steps_taken(taken)
        if ended:
            running = np.flatnonzero(state.code == RUNNING)
        k = end
    return running


def _advance_share(kernel: FastCall, running, k0, k1, p0, args: tuple) -> tuple[int, bool]:
    """The kernel of the runs `running`, dealt round-robin to `threads()` threads (the kernel
    releases the GIL; neighbouring runs of a sweep cost alike, so the shares stay even): the run-steps taken
    and whether a run ended."""
    n_threads = 1 if len(running) == 1 else min(threads(), len(running))    # one run: no affinity call
    if n_threads <= 1:
        return kernel.call(running, k0, k1, p0, *args)
    pool = _thread_pool(n_threads - 1)           # the calling thread takes the first share itself
    shares = [pool.submit(kernel.call, running[i::n_threads].copy(), k0, k1, p0, *args) for i in range(1, n_threads)]
    results = [kernel.call(running[::n_threads].copy(), k0, k1, p0, *args), *(share.result() for share in shares)]
    return sum(taken for taken, _ in results), any(ended for _, ended in results)


def _thread_pool(n_threads: int) -> ThreadPoolExecutor:
    """A pool of n_threads threads of this process, kept between calls (a forked child makes its own:
    it inherits the pool but not its threads)."""
    key = (os.getpid(), n_threads)
    if key not in _pools:
        _pools[key] = ThreadPoolExecutor(n_threads, thread_name_prefix="spatialpend-engine")
    return _pools[key]
