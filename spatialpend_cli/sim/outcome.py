"""What a run ends as, and what every engine reports of a batch: the statuses, `classify`, `BatchResult`,
and intervals as whole steps (the bottom of the closed loop: every engine, sweep and study reads these).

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

A run that ends early is frozen (no longer integrated); its recorded samples after the end are NaN
and ``end_time`` says when it ended, so no NaN is unexplained. While a run is integrated its status
code is RUNNING; the codes are the statuses' indices (the compiled kernel uses the same numbers).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from spatialpend_cli.model import dynamics, kinematics
from spatialpend_cli.sim.disturbances import DISTURBANCE_NAMES

STABILISED, UNSETTLED, FELL, LEFT_WORKSPACE, DIVERGED = (
    "stabilised", "unsettled", "fell", "left_workspace", "diverged")
STATUSES = (STABILISED, UNSETTLED, FELL, LEFT_WORKSPACE, DIVERGED)
ENDING_STATUSES = (FELL, LEFT_WORKSPACE, DIVERGED)       # a run ends early with these
STATUS_CODES = {name: i for i, name in enumerate(STATUSES)}
RUNNING = -1                       # the status code of a run still being integrated
CODE_STABILISED, CODE_UNSETTLED, CODE_FELL, CODE_LEFT_WORKSPACE, CODE_DIVERGED = range(len(STATUSES))

_I_S5, _I_ALPHA, _I_BETA = (dynamics.STATE_NAMES.index(n) for n in ("s5", "alpha", "beta"))


def whole_steps(interval: float, dt: float, what: str) -> int:
    """`interval` as a whole number (>= 1) of steps dt; ValueError naming `what` if it is not one.

    The one rule by which a duration or a control period becomes steps."""
    n = int(round(interval / dt))
    if n < 1 or abs(n * dt - interval) > 1e-9 * max(interval, dt):
        raise ValueError(f"{what} = {interval:g} s is not a whole number of steps simulation.dt_s = {dt:g} s")
    return n


def whole_periods(duration: float, period: float) -> int:
    """The whole number (>= 1) of control periods nearest to `duration` (a study's run length, which need
    not be a multiple of the period)."""
    return max(1, int(round(duration / period)))


def classify(x: np.ndarray, z: np.ndarray, undefined: np.ndarray, settings, params) -> np.ndarray:
    """Status code per run after a step: RUNNING, or the code of the reason it ends (module docstring).

    settings: what the runs share (plan.SimulationSettings: s5_range, fall_angle)."""
    finite = np.isfinite(x).all(axis=1) & np.isfinite(z).all(axis=1)
    s5 = x[:, _I_S5]
    lo, hi = settings.s5_range
    with np.errstate(invalid="ignore"):
        outside = finite & ((s5 < lo) | (s5 > hi))
        invalid = np.zeros_like(finite)
        invalid[finite] = ~np.asarray(dynamics.configuration_valid(x[finite, : dynamics.N_Q], params.select(finite)),
                                      dtype=bool)
        fell = finite & (np.maximum(np.abs(x[:, _I_ALPHA]), np.abs(x[:, _I_BETA])) > settings.fall_angle)
    code = np.full(x.shape[0], RUNNING)
    code[fell] = CODE_FELL
    code[undefined | outside | invalid] = CODE_LEFT_WORKSPACE
    code[~finite & ~undefined] = CODE_DIVERGED
    return code


def final_codes(code: np.ndarray, last_outside: np.ndarray, settings) -> np.ndarray:
    """The status codes at the end of the runs: a run that survived (RUNNING) is stabilised if its angles
    were last outside the settle tolerance before the last settle window, else unsettled."""
    code = code.copy()
    survived = code == RUNNING
    settled = last_outside <= settings.duration - settings.settle_window + 1e-12
    code[survived & settled] = CODE_STABILISED
    code[survived & ~settled] = CODE_UNSETTLED
    return code


@dataclass
class BatchResult:
    """Outcome of one batch (module docstring). Angles in rad, times in s, efforts in N m / N.

    status: one of STATUSES per run; end_time: when the run ended (the duration if it survived);
    settling_time: from t = 0 to the last time either angle was outside the settle tolerance
    (NaN unless stabilised); rms_tau2, rms_f5: RMS of the applied command (after delay, rate
    limit and saturation, without the noise) over the run. When recorded: t (n_t,), x (n_runs,
    n_t, 8), u (n_runs, n_t, 2) the applied command held from each sample, effort (n_runs, n_t, 2)
    the effort on the plant without the noise (u itself without an actuator lag), y (n_runs, n_t,
    4) the measurement of the last control instant (quantised), command (n_runs, n_t, 2) the command
    given there (the law's, or the loop's input; before the rig's delay, rate limit and saturation: NaN
    where the law was undefined, which ends the run), disturbance (n_runs, n_t, 4) in
    disturbances.DISTURBANCE_NAMES order, x_hat (n_runs, n_t, 8) or None; samples after end_time
    are NaN.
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
    command: np.ndarray | None = None
    designs: list | None = None    # every group's design, when the runs had different controllers
    group: np.ndarray | None = None   # (n_runs,) index into designs

    @staticmethod
    def of(code, end_time, max_alpha, max_beta, last_outside, sum_u2, n_u, settings, designs, group=None,
           recording: dict | None = None) -> "BatchResult":
        """The result of runs whose integration left these per-run numbers (both engines keep the same)."""
        code = final_codes(code, last_outside, settings)
        rms = np.sqrt(sum_u2 / np.maximum(n_u, 1)[:, None])
        return BatchResult(
            status=np.array([STATUSES[c] for c in code]), end_time=end_time, max_abs_alpha=max_alpha,
            max_abs_beta=max_beta, settling_time=np.where(code == CODE_STABILISED, np.maximum(last_outside, 0.0), np.nan),
            rms_tau2=rms[:, 0], rms_f5=rms[:, 1], stabilised_definition=settings.stabilised_definition(),
            design=designs[0], designs=designs, group=group, **(recording or {}))

    def runs(self, rows) -> "BatchResult":
        """The runs `rows` (indices or a mask) as a batch of their own: every group's design kept, `design` that
        of the first run's group."""
        shared = ("stabilised_definition", "design", "designs", "t")
        part = replace(self, **{name: value[rows] for name, value in vars(self).items()
                                if name not in shared and value is not None})
        if self.designs is not None and self.group is not None and len(part.group):
            part.design = self.designs[part.group[0]]
        return part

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


_steps_taken = 0                   # RK4 steps taken in this process, summed over runs


def steps_taken() -> int:
    """The RK4 steps taken so far, summed over runs: by the compiled kernel and by the numpy reference
    engine, in this process and in the worker processes whose counts were handed back with
    add_steps_taken (cost.py's estimates are checked against it)."""
    return _steps_taken


def add_steps_taken(n: int) -> None:
    """Count ``n`` run-steps taken for this process: by an engine here, or in another process (a sweep's
    chunk worker)."""
    global _steps_taken
    _steps_taken += int(n)
