"""The rig between the plant and the control law: encoders, rate estimation, computation delay,
slew-rate limit, saturation and actuator lag (the semantics both engines implement: docs/RIG.md).

At each control instant t_k = k T (T the control period):

1. sense: y_k = quantise(q(t_k) + offset + measurement noise), with the encoders' zero errors as the
   offset and the quantum 2 pi / counts_per_rev on theta2, alpha, beta and s5_resolution on s5
   (np.round: half to even);
2. the rates the full-state laws see: the true q'(t_k), the backward difference
   (y_k - y_k-1) / T (y_-1 = y_0, so zero at the first instant), or that difference through a
   first-order low-pass v_k = v_k-1 + a (fd_k - v_k-1), a = 1 - exp(-2 pi f_c T), v_-1 = 0;
3. the law computes c_k;
4. delay: the command applied from t_k is c_k-d (c_j = 0 for j < 0);
5. slew-rate limit then saturation: u_k = clip(u_k-1 + clip(c_k-d - u_k-1, -r T, r T), -u_max, u_max),
   u_-1 = 0; without a rate limit u_k = clip(c_k-d, -u_max, u_max) exactly;
6. lag: the effort e on the plant follows e' = (u_k - e) / tau inside the RK4 step (e(0) = 0);
   tau = 0: e = u_k.

The rig's memory, one packed row per run (the last part of the loop state, loop_state.py), in this
order: y_k-1 (4, the last measurement), v_k-1 (4, the filtered rate), c_k-D .. c_k-1 (2 D, the
commands in flight, oldest first; D the batch's largest delay), u_k-1 (2, the last applied command)
and e (2, the lag's output: the effort on the plant, u_k-1 itself without a lag). MEMORY_PARTS names
the parts; memory_columns gives their columns.

Each step is written twice, side by side: a numpy form on batches ((n, ...) arrays, settings per run:
the reference engine, and what reads the loop from outside) and a numba form for one run, working in
place on its memory (plain Python here, compiled by the kernel: sim/kernel.py; this module imports no
numba). A new effect is its config key, its settings field and its two forms here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from spatialpend_cli.model import dynamics

VELOCITY_SOURCES = ("true", "finite_difference", "filtered")
TRUE_RATES, FINITE_DIFFERENCE, FILTERED = range(3)
MEASUREMENT_AT, RATE_AT, HELD_AT = 0, dynamics.N_Q, 2 * dynamics.N_Q   # the memory's columns before the commands
MEMORY_PARTS = ("y_previous", "rate", "held", "applied", "effort")
NUMBA_FORMS = ("quantise_run", "measure_run", "sense_run", "clip_run", "actuate_run")   # the kernel compiles these


def memory_size(delay: int) -> int:
    """Columns of the rig's memory with `delay` commands in flight."""
    return 2 * dynamics.N_Q + dynamics.N_U * (delay + 2)


def memory_columns(delay: int) -> dict[str, slice]:
    """Each part of the memory (MEMORY_PARTS) as its columns, with `delay` commands in flight."""
    applied = HELD_AT + dynamics.N_U * delay
    return {"y_previous": slice(MEASUREMENT_AT, RATE_AT), "rate": slice(RATE_AT, HELD_AT),
            "held": slice(HELD_AT, applied), "applied": slice(applied, applied + dynamics.N_U),
            "effort": slice(applied + dynamics.N_U, applied + 2 * dynamics.N_U)}


def memory_names(delay: int) -> list[str]:
    """The names of the memory's columns (a loop state's entries, roa.csv's rows)."""
    q, u = dynamics.OUTPUT_NAMES, dynamics.INPUT_NAMES
    return [*(f"{n}_measured_k-1" for n in q), *(f"{n}_dot_filtered_k-1" for n in q),
            *(f"{n}_command_k-{j}" for j in range(delay, 0, -1) for n in u), *(f"{n}_applied_k-1" for n in u),
            *(f"{n}_effort" for n in u)]


def initial_memory(y0: np.ndarray, delay: int) -> np.ndarray:
    """(n, memory_size) before the first instant: y_-1 = y_0, v_-1 = 0, c_j = u_-1 = e(0) = 0."""
    memory = np.zeros((y0.shape[0], memory_size(delay)))
    memory[:, MEASUREMENT_AT:RATE_AT] = y0
    return memory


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
    offset: np.ndarray             # (n, 4) encoders' zero errors on y = [theta2, s5, alpha, beta]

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

    def parts_in_use(self) -> tuple[str, ...]:
        """The memory parts (MEMORY_PARTS) that reach the loop's future on this rig (any of its rows): the last
        measurement for estimated rates, the filtered rate, the commands in flight of a delay, the last applied
        command of a rate limit, the lag's output."""
        used = {"y_previous": np.any(self.velocity_source != TRUE_RATES), "rate": np.any(self.velocity_source == FILTERED),
                "held": self.max_delay > 0, "applied": np.isfinite(self.rate_step_max).any(), "effort": self.lagged}
        return tuple(part for part in MEMORY_PARTS if used[part])

    @staticmethod
    def ideal(n_runs: int, period: float) -> "RigSettings":
        """The paper's ideal rig for n_runs runs: exact encoders, true rates, no delay, limit or lag."""
        return RigSettings(np.full(n_runs, period), np.zeros((n_runs, 4)), np.full(n_runs, TRUE_RATES), np.ones(n_runs),
                           np.zeros(n_runs, dtype=int), np.full((n_runs, 2), np.inf), np.zeros(n_runs),
                           np.zeros((n_runs, 4)))

    @staticmethod
    def stack(rigs: "list[RigSettings]") -> "RigSettings":
        return RigSettings(*(np.concatenate([getattr(r, f.name) for r in rigs]) for f in fields(RigSettings)))


class RigData(NamedTuple):
    """RigSettings of one group of runs as plain numbers (SI), as the numba forms read it."""

    period: float
    quantum: np.ndarray            # (4,)
    velocity_source: int
    low_pass_coefficient: float
    delay: int
    rate_step_max: np.ndarray      # (2,)
    time_constant: float
    offset: np.ndarray             # (4,)


def rig_data(rig: RigSettings) -> RigData:
    """The first row of `rig` (the rig of one group of runs) as RigData."""
    return RigData(*(np.ascontiguousarray(value[0], dtype=float) if value.ndim == 2 else value[0].item()
                     for value in (getattr(rig, f.name) for f in fields(rig))))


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
        time_constant=np.full(n_runs, a.time_constant_s),
        offset=np.tile(np.deg2rad(np.insert(np.asarray(s.encoder_offset_deg, dtype=float), 1, 0.0)), (n_runs, 1)))


# ---------------------------------------------------------------------------------------------
# numpy forms: batches of runs, (n, ...) arrays, a rig row per run


def quantise(y: np.ndarray, quantum: np.ndarray) -> np.ndarray:
    """round(y / D) D elementwise with D = quantum (> 0, (4,) or (n, 4)); where it is 0, y passes unchanged."""
    if not np.any(quantum > 0):
        return y
    step = np.where(quantum > 0, quantum, 1.0)
    return np.where(quantum > 0, np.round(y / step) * step, y)


def measure(rig: RigSettings, q: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Step 1: y = quantise(q + offset + noise) of positions q (n, 4) with the held measurement noise."""
    return quantise(q + rig.offset + noise, rig.quantum)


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


def sense(rig: RigSettings, memory: np.ndarray, x: np.ndarray, noise: np.ndarray):
    """Steps 1-2: (y_k, x_seen, memory') from the true state x (n, 8) and the held measurement noise.

    x_seen = [y_k, rates] is the state a full-state law sees; memory' remembers y_k and v_k."""
    y = measure(rig, x[:, : dynamics.N_Q], noise)
    rate, rates = memory[:, RATE_AT:HELD_AT], x[:, dynamics.N_Q :]
    source = rig.velocity_source[:, None]
    if np.any(source != TRUE_RATES):
        difference = finite_difference(y, memory[:, MEASUREMENT_AT:RATE_AT], rig.period[:, None])
        rate = np.where(source == FILTERED, low_pass(rate, difference, rig.low_pass_coefficient[:, None]), rate)
        rates = np.where(source == TRUE_RATES, rates, np.where(source == FILTERED, rate, difference))
    memory = memory.copy()
    memory[:, MEASUREMENT_AT:RATE_AT], memory[:, RATE_AT:HELD_AT] = y, rate
    return y, np.concatenate([y, rates], axis=1), memory


def actuate(rig: RigSettings, memory: np.ndarray, command: np.ndarray, u_max: np.ndarray):
    """Steps 4-5: (u_k, memory') from the law's command c_k; memory' holds u_k, the commands in flight and
    the effort (u_k itself on a run without a lag)."""
    n, columns = memory.shape[0], memory_columns((memory.shape[1] - memory_size(0)) // dynamics.N_U)
    delayed, held = delay_line(memory[:, columns["held"]].reshape(n, -1, dynamics.N_U), command, rig.delay)
    applied = rate_limit_and_saturate(memory[:, columns["applied"]], delayed, rig.rate_step_max, u_max)
    memory = memory.copy()
    memory[:, columns["held"]] = held.reshape(n, -1)
    memory[:, columns["applied"]] = applied
    memory[:, columns["effort"]] = np.where((rig.time_constant > 0)[:, None], memory[:, columns["effort"]], applied)
    return applied, memory


# ---------------------------------------------------------------------------------------------
# numba forms: one run, in place on its memory (compiled by sim/kernel.py)


def quantise_run(value, quantum):
    """quantise for one value: round(y / D) D (half to even); D = 0 passes it unchanged."""
    return np.round(value / quantum) * quantum if quantum > 0.0 else value


def measure_run(rig, q, noise, out):
    """measure for one run: y = quantise(q + offset + noise) into out[:4] (q: the first four entries of a state)."""
    for i in range(4):
        out[i] = quantise_run(q[i] + rig.offset[i] + noise[i], rig.quantum[i])


def sense_run(rig, x, noise, memory, seen):
    """sense for one run: y_k and the rates of the velocity source into seen (8,) (what a full-state law
    sees), y_k and v_k into the memory."""
    measure_run(rig, x, noise, seen)
    for i in range(4):
        if rig.velocity_source == TRUE_RATES:
            seen[4 + i] = x[4 + i]
        else:
            rate = (seen[i] - memory[MEASUREMENT_AT + i]) / rig.period
            if rig.velocity_source == FILTERED:
                rate = memory[RATE_AT + i] + rig.low_pass_coefficient * (rate - memory[RATE_AT + i])
                memory[RATE_AT + i] = rate
            seen[4 + i] = rate
        memory[MEASUREMENT_AT + i] = seen[i]


def clip_run(value, limit):
    """np.clip(value, -limit, limit); NaN stays NaN."""
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value


def actuate_run(rig, u_max, memory, command):
    """actuate for one run: c_k joins the commands in flight, c_k-d passes the rate limit and saturation into
    u_k (the memory's applied command), and the effort follows at once without a lag."""
    held_end = HELD_AT + 2 * rig.delay
    applied, effort = held_end, held_end + 2
    for i in range(2):
        target = memory[HELD_AT + i] if rig.delay > 0 else command[i]
        if math.isfinite(rig.rate_step_max[i]):
            step = rig.rate_step_max[i]
            target = memory[applied + i] + min(max(target - memory[applied + i], -step), step)
        memory[applied + i] = clip_run(target, u_max[i])
        if rig.time_constant <= 0.0:
            memory[effort + i] = memory[applied + i]
    for j in range(HELD_AT, held_end - 2):       # the oldest command leaves, c_k joins last
        memory[j] = memory[j + 2]
    if rig.delay > 0:
        memory[held_end - 2], memory[held_end - 1] = command[0], command[1]
