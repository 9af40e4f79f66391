"""Identification of the plant's parameters from logged runs (`spatialpend identify`, docs/identify.md).

Two fits, on the same parameters (a chosen subset of regressor.PHYSICAL_NAMES; the rest, and
all lengths, stay at the base plant's values):

1. Regressor least squares. Positions and inputs pass the same zero-phase Butterworth filter
   (scipy.signal.filtfilt, so the filter's lag is the same on both sides of the equation);
   rates and accelerations are central differences of the filtered positions. Each sample gives
   four equations Y(q, q', q'') pi(theta) = [tau2, f5, 0, 0] (model/regressor.py). pi is linear in
   the inertial parameters except for the pendulum's (hp = mp d, Jp = Ip + mp d^2), so the fit
   is a Gauss-Newton least squares on theta, weighted per equation row by the inverse of that
   row's residual spread from a first, unweighted pass. Standard errors from the weighted
   Jacobian, s^2 (J^T J)^-1; its condition number (columns scaled to unit norm) says how well
   the log excites the parameters.
2. Output error. Differentiating quantised positions biases the regressor fit, so it is refined
   by simulating the plant (the compiled engine through the loop's input commands, sim.integrate_held_input, at the base
   config's RK4 step) under the logged inputs and fitting the logged positions with
   scipy.optimize.least_squares. The pendulum is unstable open loop, so the log is cut into
   short segments (multiple shooting), each starting from its own initial state, fitted beside
   the parameters. Jacobians by forward differences, every perturbed plant one row of a batch.
   Its standard errors are cluster-robust, the clusters blocks of CLUSTER_SAMPLES consecutive
   samples of a segment (the sandwich B M B, B = (J^T J)^-1, M the sum over blocks of each one's
   score outer product, times G / (G - 1) for G blocks): neighbouring residuals are correlated (the
   encoders' quantisation of a slowly moving angle: its lag-1 autocorrelation is 0.5 on the
   shipped experiment and 0.86 on a weak one, gone by lag 10), and s^2 (J^T J)^-1, which assumes
   them independent, was 2-4 times too small on short or weakly exciting logs. A fit stopped by its
   evaluation budget continues once from where it stopped.

The last `holdout_fraction` of every log is not fitted: the predicted positions there (segments
from the filtered state at each segment's start) are compared with the measured ones.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model import dynamics, regressor
from . import IdentificationError, IdentifyOptions, checks
from .log import Log

N_Q = dynamics.N_Q
STATE_SCALE = np.array([1e-3, 1e-4, 1e-3, 1e-3, 1e-2, 1e-3, 1e-2, 1e-2])   # rad, m, rad/s, m/s: segment states
MAX_CONDITION = 1e7


@dataclass
class Identification:
    """Result of `identify`: plain data, SI."""

    names: tuple[str, ...]
    start: np.ndarray
    regressor_fit: np.ndarray
    regressor_se: np.ndarray
    fitted: np.ndarray
    standard_error: np.ndarray
    condition_number: float
    regressor_rms: list[float]             # weighted LS residual per equation row (theta2, s5, alpha, beta), SI
    output_error_rms: list[float] | None   # output-error residual per coordinate, SI
    heldout_rms_of_range: list[float]      # RMS prediction error / range, per coordinate
    heldout: dict = field(repr=False)      # t, measured, predicted (n, 4) of the held-out segments of the first log
    refined: bool = False
    message: str = ""
    converged: bool = True                 # the output-error fit ended on a tolerance, not on its budget
    evaluations: int = 0                   # of the output-error fit's residuals
    flags: list[str] = field(default_factory=list)   # why the fit is not to be trusted (checks.py); [] if it is
    regressor_start_used: bool = True      # the regressor fit was physical, so a candidate start of the output error

    def fitted_values(self) -> dict[str, float]:
        return dict(zip(self.names, map(float, self.fitted)))


def structural_check(params: dynamics.PlantParams, names: tuple[str, ...]) -> None:
    """IdentificationError if the parameters `names` are only identifiable in combination (a null direction of
    Y d pi / d theta over random states): says which."""
    values = regressor.physical_values(params)
    J = _theta_jacobian(values, names)
    Y = regressor.regressor(*regressor.sample_states(params, 200, 1), params).reshape(-1, regressor.N_STANDARD)
    A = Y @ J
    A = A / np.maximum(np.linalg.norm(A, axis=0), 1e-300)
    _, s, vt = np.linalg.svd(A, full_matrices=False)
    if s[-1] < 1e-8 * s[0]:
        together = [names[i] for i in np.flatnonzero(np.abs(vt[-1]) > 1e-3)]
        raise IdentificationError(f"{', '.join(together)} are only identifiable in combination (the dynamics depend on "
                                  "them only together): keep one of them at its --config value")


def _theta_jacobian(values: dict, names) -> np.ndarray:
    cols = [regressor.PHYSICAL_NAMES.index(n) for n in names]
    return regressor.standard_jacobian(values)[:, cols]


def _with(values: dict, names, theta) -> dict:
    return {**values, **dict(zip(names, map(float, theta)))}


@dataclass(frozen=True)
class _Prepared:
    """One log split and filtered: training and held-out index ranges, filtered q, qd, qdd, tau."""

    log: Log
    train: slice
    test: slice
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


def prepare(log: Log, options: IdentifyOptions) -> _Prepared:
    """Filter and differentiate a log (zero-phase; the same filter on positions and inputs)."""
    import scipy.signal  # here, not at the top: what imports this module without fitting pays no scipy

    dt = log.dt
    nyquist = 0.5 / dt
    b, a = scipy.signal.butter(4, min(options.cutoff_hz / nyquist, 0.99))
    q = scipy.signal.filtfilt(b, a, log.q, axis=0)
    # tau_k is held over [t_k, t_k+1): the central differences at t_k see the mean of tau_k-1 and tau_k
    centred = np.concatenate([log.tau[:1], 0.5 * (log.tau[1:] + log.tau[:-1])])
    tau = scipy.signal.filtfilt(b, a, centred, axis=0)
    qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    return _Prepared(log, *_split(log.t.size, options.holdout_fraction), q, qd, qdd, tau)


def _split(n: int, holdout_fraction: float) -> tuple[slice, slice]:
    """The training and held-out index ranges of a log of n samples."""
    split = int(round(n * (1 - holdout_fraction)))
    return slice(0, split), slice(split, n)


def _regressor_rows(prepared: list[_Prepared], params, edge: int):
    """Stacked Y (m, 4, N_STANDARD) and right-hand sides (m, 4) of the training parts (filter edges dropped)."""
    Ys, rhs = [], []
    for p in prepared:
        rows = np.arange(p.train.start + edge, p.train.stop - edge)
        Y = regressor.regressor(p.q[rows], p.qd[rows], p.qdd[rows], params)
        ok = np.isfinite(Y).all(axis=(1, 2))
        Ys.append(Y[ok])
        rhs.append(np.column_stack([p.tau[rows[ok]], np.zeros((ok.sum(), 2))]))
    return np.concatenate(Ys), np.concatenate(rhs)


def regressor_fit(Y: np.ndarray, rhs: np.ndarray, params, names, edge: int):
    """(theta, standard errors, condition number, rms per row) of the weighted least squares of step 1 on the rows
    of _regressor_rows (filter edges of `edge` samples dropped)."""
    values = regressor.physical_values(params)
    if Y.shape[0] < 10 * len(names):
        raise IdentificationError(f"the logs' training parts hold {Y.shape[0]} usable samples once the filter's "
                                  f"{edge} at each end are dropped; log longer (or raise --cutoff-hz)")
    theta = np.array([values[n] for n in names], dtype=float)
    weights = np.ones(N_Q)
    for _ in range(2):                 # pass 1 unweighted, pass 2 weighted by each row's residual spread
        for _ in range(8):             # Gauss-Newton: pi(theta) is nearly linear
            current = _with(values, names, theta)
            A = np.einsum("nij,jk->nik", Y, _theta_jacobian(current, names)) * weights[:, None]
            r = (np.einsum("nij,j->ni", Y, regressor.standard_parameters(current)) - rhs) * weights
            A2, r2 = A.reshape(-1, len(names)), r.reshape(-1)
            scale = np.maximum(np.linalg.norm(A2, axis=0), 1e-300)
            step = np.linalg.lstsq(A2 / scale, -r2, rcond=None)[0] / scale
            theta = theta + step
            if np.all(np.abs(step) <= 1e-12 * np.maximum(np.abs(theta), 1e-300)):
                break
        current = _with(values, names, theta)
        residual = np.einsum("nij,j->ni", Y, regressor.standard_parameters(current)) - rhs
        spread = np.sqrt(np.mean(residual**2, axis=0))
        weights = 1.0 / np.maximum(spread, 1e-12 * max(spread.max(), 1e-300))
    _excitation_check(A2, scale, names)
    dof = max(A2.shape[0] - len(names), 1)
    s2 = float(r2 @ r2) / dof
    cov = np.linalg.pinv((A2 / scale).T @ (A2 / scale)) / np.outer(scale, scale) * s2
    singular = np.linalg.svd(A2 / scale, compute_uv=False)
    return theta, np.sqrt(np.diag(cov)), float(singular[0] / singular[-1]), spread.tolist()


def _excitation_check(A: np.ndarray, scale: np.ndarray, names) -> None:
    """IdentificationError naming the parameters the log does not excite (a rank-deficient regressor)."""
    dead = [n for n, s in zip(names, scale) if s <= 1e-9 * scale.max()]
    if dead:
        raise IdentificationError(f"the log does not excite {', '.join(dead)} (its regressor column vanishes): "
                                  "log with an excitation (disturbance.excitation) or drop it from --params")
    _, s, vt = np.linalg.svd(A / scale, full_matrices=False)
    if s[-1] < s[0] / MAX_CONDITION:
        weak = [names[i] for i in np.flatnonzero(np.abs(vt[-1]) > 0.3)]
        raise IdentificationError(f"the log does not excite {', '.join(weak)} (regressor condition number "
                                  f"{s[0] / s[-1]:.2g} > {MAX_CONDITION:.0e}): log with an excitation "
                                  "(disturbance.excitation) or drop it from --params")


@dataclass(frozen=True)
class _Segments:
    """Multiple-shooting segments: initial states (n, 8), inputs (n, L, 2), measured positions (n, L + 1, 4)."""

    x0: np.ndarray
    tau: np.ndarray
    q: np.ndarray
    t: np.ndarray          # (n, L + 1) times in the log


def _segment_starts(part: slice, length: int, budget: int | None, edge: int) -> np.ndarray:
    """First samples of the segments of `length` samples in `part` of a log (at most `budget`, spread evenly)."""
    first, last = part.start + edge, part.stop - edge - length - 1
    starts = np.arange(first, max(last, first) + 1, length) if last >= first else np.array([], dtype=int)
    if budget is not None and starts.size > budget:
        starts = starts[np.linspace(0, starts.size - 1, budget).round().astype(int)]
    return starts


def _segments(p: _Prepared, part: slice, length: int, budget: int | None, edge: int) -> _Segments:
    """Segments of `length` samples in `part` of a log (at most `budget` of them, spread evenly)."""
    starts = _segment_starts(part, length, budget, edge)
    qd = p.log.qd if p.log.qd is not None else p.qd
    q0 = p.log.q if p.log.qd is not None else p.q     # true rates: the log is exact, else the filtered state
    idx = starts[:, None] + np.arange(length + 1)
    return _Segments(np.column_stack([q0[starts], qd[starts]]), p.log.tau[idx[:, :-1]], p.log.q[idx], p.log.t[idx])


def _join(parts: list[_Segments]) -> _Segments:
    return _Segments(*(np.concatenate([getattr(s, f) for s in parts]) for f in ("x0", "tau", "q", "t")))


def simulate_segments(rows: np.ndarray, x0: np.ndarray, tau: np.ndarray, dt: float, substeps: int) -> np.ndarray:
    """Positions (n, L + 1, 4) of the plant rows from x0 under held tau (n, L, 2), RK4 at dt / substeps."""
    from .. import sim

    held = np.repeat(tau, substeps, axis=1)
    with np.errstate(all="ignore"):
        x = sim.integrate_held_input(rows, x0, held, dt / substeps)
    return x[:, ::substeps, :N_Q]


def _plant_rows(params, values_list) -> np.ndarray:
    from ..model.dynamics_compiled import plant_row

    return np.array([plant_row(regressor.with_physical_values(params, v)) for v in values_list])


class _OutputError:
    """Residuals and forward-difference Jacobian of the output-error fit over z = [theta / theta_scale,
    (x0 - x0_start) / STATE_SCALE per segment]."""

    def __init__(self, params, names, theta0, seg: _Segments, dt: float, substeps: int, weights: np.ndarray):
        self.params, self.names, self.seg, self.dt, self.substeps = params, names, seg, dt, substeps
        self.values = regressor.physical_values(params)
        self.theta_scale = np.where(np.abs(theta0) > 0, np.abs(theta0), 1.0)
        self.weights = weights
        self.n_seg, self.n_theta = seg.x0.shape[0], len(names)

    def unpack(self, z):
        theta = z[: self.n_theta] * self.theta_scale
        x0 = self.seg.x0 + z[self.n_theta:].reshape(self.n_seg, 8) * STATE_SCALE
        return theta, x0

    def _residual(self, q_sim) -> np.ndarray:
        """(variants, n_seg, L * 4) weighted residuals of simulated positions (variants * n_seg, L + 1, 4)."""
        q_sim = q_sim.reshape(-1, self.n_seg, *q_sim.shape[1:])
        r = (q_sim[:, :, 1:] - self.seg.q[None, :, 1:]) * self.weights
        return np.nan_to_num(r, nan=1e3, posinf=1e3, neginf=-1e3).reshape(q_sim.shape[0], self.n_seg, -1)

    def _run(self, theta_list, x0_list) -> np.ndarray:
        rows = np.repeat(_plant_rows(self.params, [_with(self.values, self.names, th) for th in theta_list]),
                         self.n_seg, axis=0)
        return simulate_segments(rows, np.concatenate(x0_list), np.tile(self.seg.tau, (len(theta_list), 1, 1)),
                                 self.dt, self.substeps)

    def fun(self, z) -> np.ndarray:
        theta, x0 = self.unpack(z)
        return self._residual(self._run([theta], [x0])).reshape(-1)

    def jac(self, z) -> np.ndarray:
        theta, x0 = self.unpack(z)
        h = 1e-7
        thetas = [theta] + [theta + h * self.theta_scale * np.eye(self.n_theta)[j] for j in range(self.n_theta)]
        x0s = [x0] * len(thetas) + [x0 + h * STATE_SCALE * np.eye(8)[k] for k in range(8)]
        r = self._residual(self._run(thetas + [theta] * 8, x0s))
        base = r[0]
        J = np.zeros((self.n_seg, base.shape[1], self.n_theta + 8 * self.n_seg))
        J[:, :, : self.n_theta] = np.moveaxis((r[1: 1 + self.n_theta] - base) / h, 0, -1)
        for k in range(8):
            cols = self.n_theta + 8 * np.arange(self.n_seg) + k
            J[np.arange(self.n_seg), :, cols] = (r[1 + self.n_theta + k] - base) / h
        return J.reshape(-1, J.shape[-1])


@dataclass(frozen=True)
class _OutputErrorFit:
    theta: np.ndarray
    standard_error: np.ndarray     # cluster-robust (module docstring)
    rms: list[float]               # residual per coordinate, SI
    message: str
    converged: bool
    evaluations: int


def output_error_fit(params, names, starts, seg: _Segments, dt, substeps, weights, max_nfev) -> _OutputErrorFit:
    """The output-error least squares of step 2 from the better (lower output error) of the candidate starts;
    one that stops on its budget of max_nfev evaluations continues once from where it stopped."""
    import scipy.optimize

    starts = [np.asarray(s, dtype=float) for s in starts]
    problem = _OutputError(params, names, starts[0], seg, dt, substeps, weights)
    candidates = [np.concatenate([s / problem.theta_scale, np.zeros(8 * problem.n_seg)]) for s in starts]
    z0 = min(candidates, key=lambda z: float(np.sum(problem.fun(z) ** 2)))
    tolerances = dict(x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    # Levenberg-Marquardt converges in a few iterations here; trust-region reflective with bounds (no negative
    # mass or friction) only where it left some parameter negative, from there
    evaluations = 0

    def solve(z, **bounded):
        nonlocal evaluations
        for _ in range(2):                     # the budget, then once more from where it stopped
            sol = scipy.optimize.least_squares(problem.fun, z, jac=problem.jac, max_nfev=max_nfev, **bounded,
                                               **tolerances)
            evaluations += sol.nfev
            if sol.status != 0:
                break
            z = sol.x
        return sol

    sol = solve(z0, method="lm")
    if np.any(sol.x[: len(names)] < 0):
        lower = np.concatenate([np.zeros(len(names)), np.full(8 * problem.n_seg, -np.inf)])
        sol = solve(np.clip(sol.x, lower, None), method="trf", bounds=(lower, np.inf))
    theta, _ = problem.unpack(sol.x)
    se = _clustered_standard_errors(sol.jac, sol.fun, problem.n_seg, len(names)) * problem.theta_scale
    residual = sol.fun.reshape(problem.n_seg, -1, N_Q) / weights
    return _OutputErrorFit(theta, se, np.sqrt(np.mean(residual**2, axis=(0, 1))).tolist(), str(sol.message),
                           sol.status != 0, evaluations)


CLUSTER_SAMPLES = 25
"""Consecutive log samples per cluster of the standard errors. Over 8 seeds of the shipped experiment (12 s of
log, 12 segments fitted) the truth lay within one standard error of 71 % of the fits and within two of 98 % with
these (blocks of 10: 82 %, 100 %; of 50: 68 %, 91 %; whole segments: 61 %, 93 %, and with 4 segments only a
rank-deficient sum; independent samples: 48 %, 89 %)."""


def _clustered_standard_errors(J: np.ndarray, r: np.ndarray, n_seg: int, n_theta: int) -> np.ndarray:
    """Standard errors of the first n_theta unknowns, cluster-robust with blocks of CLUSTER_SAMPLES samples
    of each segment as clusters (rows segment-major, then by sample, N_Q coordinates each): sqrt(diag(B M B)),
    B = (J^T J)^+, M = G / (G - 1) sum_g s_g s_g^T, s_g = J_g^T r_g (module docstring)."""
    samples = J.shape[0] // (n_seg * N_Q)
    per_sample = np.einsum("nlcp,nlc->nlp", J.reshape(n_seg, samples, N_Q, -1), r.reshape(n_seg, samples, N_Q))
    scores = np.add.reduceat(per_sample, np.arange(0, samples, CLUSTER_SAMPLES), axis=1).reshape(-1, J.shape[1])
    clusters = scores.shape[0]
    bread = np.linalg.pinv(J.T @ J)
    meat = scores.T @ scores * clusters / max(clusters - 1, 1)
    return np.sqrt(np.clip(np.diag(bread @ meat @ bread)[:n_theta], 0, None))


def initial_states(params, seg: _Segments, dt, substeps, weights) -> np.ndarray:
    """(n, 8) initial states of the segments fitted to their positions with the plant params fixed (as a
    validation by simulation estimates them: 8 numbers per segment, the parameters untouched). The
    segments are independent, so each is its own small problem."""
    import scipy.optimize

    x0 = np.empty_like(seg.x0)
    for i in range(seg.x0.shape[0]):
        one = _Segments(*(getattr(seg, f)[i: i + 1] for f in ("x0", "tau", "q", "t")))
        problem = _OutputError(params, (), np.zeros(0), one, dt, substeps, weights)
        sol = scipy.optimize.least_squares(problem.fun, np.zeros(8), jac=problem.jac, method="lm", x_scale="jac",
                                           max_nfev=20)
        x0[i] = problem.unpack(sol.x)[1][0]
    return x0


@dataclass(frozen=True)
class _Plan:
    """How identify cuts logs at interval dt: RK4 substeps per sample, the filter's edge (samples dropped at
    each end), the segment length (samples) and the segments per log fitted (output error) and held out."""

    substeps: int
    edge: int
    length: int
    fitted_per_log: int
    heldout_per_log: int

    @staticmethod
    def of(dt: float, n_logs: int, options: IdentifyOptions) -> "_Plan":
        """IdentificationError for segments of fewer than MIN_SEGMENT_SAMPLES samples (each adds 8 states to fit)."""
        length = int(round(options.segment_s / dt))
        if length < MIN_SEGMENT_SAMPLES:
            raise IdentificationError(f"--segment-s {options.segment_s:g}: {length} log samples of {dt:g} s; a segment "
                                      f"needs at least {MIN_SEGMENT_SAMPLES} ({MIN_SEGMENT_SAMPLES * dt:g} s)")
        fitted = max(1, int(options.refine_s / (length * dt)))
        heldout = max(1, int(max(options.refine_s, options.segment_s) / (length * dt)))
        return _Plan(2 if options.integration_dt is None else max(1, int(round(dt / options.integration_dt))),
                     int(np.ceil(3.0 / (options.cutoff_hz * dt))),        # filtfilt's transients at the ends
                     length, -(-fitted // n_logs), -(-heldout // n_logs))


# Jacobians an output-error fit typically evaluates (scipy's Levenberg-Marquardt; max_nfev bounds it): 16 and
# 18 on the report's quick and full experiments, 3 to 7 for each held-out segment's initial state
FIT_ITERATIONS, HELDOUT_ITERATIONS = 18, 4
MIN_SEGMENT_SAMPLES = 10
# 8 initial states each beside the parameters: MINPACK's QR grows as the cube of the segments and cannot be
# interrupted; at 24 one iteration returns to Python within half a second (Ctrl-C), at 50 it took 2 s
MAX_FITTED_SEGMENTS = 24
SOLVER_FLOPS_PER_SECOND = 1e9   # MINPACK's QR of the fit's Jacobian: 80 segments of 200 samples, 9.6e11 in 16 min


def _check_fitted(segments: int, options: IdentifyOptions) -> None:
    if segments > MAX_FITTED_SEGMENTS:
        raise IdentificationError(f"--refine-s {options.refine_s:g} in segments of --segment-s {options.segment_s:g}: "
                                  f"{segments} segments to fit (8 states each); at most {MAX_FITTED_SEGMENTS} (a shorter "
                                  "--refine-s or longer --segment-s)")


def run_steps(samples: list[int], dt: float, n_params: int, options: IdentifyOptions = IdentifyOptions()
              ) -> tuple[float, float, float, int]:
    """(run-steps, solver seconds, bytes held at once, RK4 steps per log sample) of identify on logs of `samples`
    samples each at interval dt, fitting n_params parameters (cost.identify_cost's estimate): every segment run (length x
    substeps steps) of the output-error fit (two starts tried, then per iteration the residual and a
    forward-difference Jacobian of 1 + n_params + 8 runs per segment) and of each held-out segment's
    initial-state fit (1 + 8 runs per iteration, then the prediction), at the typical iteration counts
    FIT_ITERATIONS and HELDOUT_ITERATIONS (max_nfev allows about twice as many, four times where a fit stopped by it
    continues); at once, one Jacobian's
    runs with their held inputs and recorded states, or the fit's dense Jacobian and the solver's copy; the
    solver's time, a QR of that Jacobian (2 m n^2 flops) per iteration."""
    plan = _Plan.of(dt, len(samples), options)
    parts = [_split(n, options.holdout_fraction) for n in samples]
    fitted = sum(_segment_starts(train, plan.length, plan.fitted_per_log, plan.edge).size for train, _ in parts)
    if options.refine_s > 0:
        _check_fitted(fitted, options)
    heldout = sum(_segment_starts(test, plan.length, plan.heldout_per_log, 0).size for _, test in parts)
    runs = heldout * (HELDOUT_ITERATIONS * (1 + 1 + 8) + 1)
    if options.refine_s > 0:
        runs += fitted * (2 + FIT_ITERATIONS * (1 + 1 + n_params + 8))
    steps = plan.length * plan.substeps
    runs_at_once = max(fitted * (1 + n_params + 8), 1 + 8) * (steps + 1) * (2 + 2 * dynamics.N_X) * 8.0
    rows, columns = fitted * plan.length * N_Q, n_params + 8 * fitted
    at_once = max(runs_at_once, 2 * rows * columns * 8.0)
    solver_s = FIT_ITERATIONS * 2.0 * rows * columns**2 / SOLVER_FLOPS_PER_SECOND if options.refine_s > 0 else 0.0
    return float(runs * steps), solver_s, at_once, plan.substeps


def _checked_rows(logs: list[Log], params, options: IdentifyOptions, edge: int):
    """The logs prepared, their regressor rows and right-hand sides; IdentificationError where a logged force
    is of the wrong size for the logged motion (checks.check_force_scale)."""
    prepared = [prepare(log, options) for log in logs]
    Y, rhs = _regressor_rows(prepared, params, edge)
    checks.check_force_scale(Y, rhs, params)
    return prepared, Y, rhs


def check_logs(logs: list[Log], params: dynamics.PlantParams, options: IdentifyOptions = IdentifyOptions()) -> None:
    """What identify refuses of the logs before any fit (IdentificationError, one line): the command checks it
    first, so a log of the wrong units costs nothing and says only that."""
    _checked_rows(logs, params, options, _Plan.of(logs[0].dt, len(logs), options).edge)


def identify(logs: list[Log], params: dynamics.PlantParams, names: tuple[str, ...],
             options: IdentifyOptions = IdentifyOptions()) -> Identification:
    """Fit the parameters `names` (regressor.PHYSICAL_NAMES) of the plant params to the logs (module docstring).

    IdentificationError if they are only identifiable in combination, the logs do not excite them, a logged
    force is of the wrong size for the motion, or the fitted values are physically impossible (checks.py); the
    result's flags say why a fit is not to be trusted (too little excitation, residuals the model does not
    explain, no convergence), [] where it is.
    """
    structural_check(params, names)
    dts = {round(log.dt, 12) for log in logs}
    if len(dts) > 1:
        raise IdentificationError(f"the logs have different sample intervals ({', '.join(map(str, sorted(dts)))} s)")
    dt = logs[0].dt
    plan = _Plan.of(dt, len(logs), options)
    substeps, edge, length = plan.substeps, plan.edge, plan.length
    prepared, Y, rhs = _checked_rows(logs, params, options, edge)
    values = regressor.physical_values(params)
    start = np.array([values[n] for n in names], dtype=float)
    steps = checks.encoder_steps(logs)
    flags = checks.excitation_flags(logs, steps)
    theta_ls, se_ls, condition, rms_ls = regressor_fit(Y, rhs, params, names, edge)
    weights = 1.0 / np.maximum(np.concatenate([p.log.q[p.train] for p in prepared]).std(axis=0), 1e-9)
    theta, se, rms_oe, message, refined = theta_ls, se_ls, None, "regressor fit only (refine_s = 0)", False
    converged, evaluations = True, 0
    physical_start = checks.fit_bound_problem(names, theta_ls, start) is None
    if options.refine_s > 0:
        seg = _join([_segments(p, p.train, length, plan.fitted_per_log, edge) for p in prepared])
        _check_fitted(seg.x0.shape[0], options)
        if seg.x0.shape[0]:
            fit = output_error_fit(params, names, [theta_ls, start] if physical_start else [start], seg, dt,
                                   substeps, weights, options.max_nfev)
            theta, se, rms_oe, message, refined = fit.theta, fit.standard_error, fit.rms, fit.message, True
            converged, evaluations = fit.converged, fit.evaluations
            flags += checks.segment_flags(seg.x0.shape[0], options.segment_s, steps)
    checks.check_fit_bounds(names, theta, start)
    if not refined and any(s is not None for s in steps):
        flags.append("a regressor fit alone (--refine-s 0) on quantised logs: differentiating the encoders' steps "
                     "biases it by tens of percent, and its standard errors assume independent samples")
    if not converged:
        flags.append(f"the output-error fit did not converge within {evaluations} evaluations ({message})")
    flags += checks.residual_flags(rms_oe, steps)
    fitted_plant = regressor.with_physical_values(params, _with(values, names, theta))
    fitted_rows = _plant_rows(fitted_plant, [{}])
    scores, shown = [], None
    for part in (_segments(p, p.test, length, plan.heldout_per_log, 0) for p in prepared):
        if not part.x0.shape[0]:
            continue
        x0 = initial_states(fitted_plant, part, dt, substeps, weights)
        predicted = simulate_segments(np.repeat(fitted_rows, x0.shape[0], axis=0), x0, part.tau, dt, substeps)
        scores.append((part.q[:, 1:], predicted[:, 1:]))
        if shown is None:
            shown = {"t": part.t.ravel(), "measured": part.q.reshape(-1, N_Q),
                     "predicted": predicted.reshape(-1, N_Q)}
    if not scores:
        raise IdentificationError("the held-out part of the logs is shorter than one segment: lengthen the logs "
                                  "or raise the held-out fraction")
    measured = np.concatenate([m.reshape(-1, N_Q) for m, _ in scores])
    predicted = np.concatenate([p.reshape(-1, N_Q) for _, p in scores])
    span = np.maximum(measured.max(axis=0) - measured.min(axis=0), 1e-12)
    heldout = (np.sqrt(np.nanmean((predicted - measured) ** 2, axis=0)) / span).tolist()
    return Identification(tuple(names), start, theta_ls, se_ls, np.asarray(theta), np.asarray(se), condition, rms_ls,
                          rms_oe, heldout, shown, refined, str(message), converged, evaluations, flags, physical_start)
