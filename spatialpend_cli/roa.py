"""Regions of attraction a controller provably keeps: a Lyapunov level set of the sampled closed
loop, its level found by sampling, then checked by simulation (beyond the paper; docs/roa.md).

The loop is the controller's law as the simulator runs it: evaluated at the control instants
t_k = k T and held over each period, on the ideal rig (exact encoders, true rates, no delay, rate
limit or lag) without noise or impulses. Its state at t_k is

    xi_k = [x_k - x_e, z_k]

(x in dynamics.STATE_NAMES order, z the controller's internal state after its update at t_k: the
LQG's estimate x_hat - x_e), and one period is the map xi_k+1 = F(xi_k): the command
c_k = output(y_k, x_k, z_k), saturated, held over the period's RK4 steps of the nonlinear plant and
of z's derivative (simulate.rk4_step, the numpy reference engine's step), then z's jump
internal_update at t_k+1. A state where the simulator would end the run (simulate.classify: the
fall angle, the slider's travel, a loop that cannot close, an undefined law) has no F.

Candidate V(xi) = xi^T P xi:
- an LQR: the Riccati solution of its design (eq 19; a discrete design's DARE on the
  zero-order-hold model), V of the linear loop it was designed on;
- any other controller: the discrete Lyapunov equation J^T P J - P = -T I of the Jacobian
  J = dF/dxi at 0 (central differences through the controller contract); T I is the continuous
  equation's Q = I held over one period.
If J's spectral radius is at least 1, x_e is unstable and no Lyapunov function exists: the result
says so (rho* = 0). If an LQR's Riccati P does not fall on the sampled linear loop (J^T P J - P
not negative definite, as for a continuous design held too long), the Lyapunov-equation P is
used instead.

Level rho* (Najafi, Babuska, Lopes 2016, the fast sampling method): states are drawn uniformly in
{V <= rho}, batch by batch (most of an ellipsoid's volume lies near its shell: half of an 8-D one
has V > 0.92 rho); a state where V does not fall, V(F(xi)) >= V(xi), or that has no F is a
counterexample, and rho shrinks to the smallest V of a batch's counterexamples. It starts where
the ellipsoid touches the fall angle or the slider's travel. After N samples rho* is the level
reached.

The statement that goes with it: the n states drawn after the last shrink are independent and
uniform in {V <= rho*} and none is a counterexample. Had the states where V does not fall taken a
fraction epsilon of the set's volume, all n would miss them with probability (1 - epsilon)^n; so
with confidence 1 - delta they take less than epsilon = ln(1 / delta) / n of it. A sampled
certificate, not a proof: a sum-of-squares program would give one.

Check by simulation: M states drawn uniformly in {V <= rho*} (rates and internal state included)
are run on the compiled engine (the numpy one for a controller without a compiled form); each
must end neither fell, left_workspace nor diverged, stay inside the set and have V fall from one
recorded sample (every whole number of periods) to the next.

Basin map: the same loop from rest at a grid of initial tilts (alpha0, beta0), the internal state
as the controller starts it (initial_internal): the states of the certified slice are those of
the grid with V <= rho*, so no grid point that falls or leaves the workspace may lie inside.

Everything here is arrays in, plain data out (RoaResult); roa_table and the figures format them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Annotated, Callable

import numpy as np
from pydantic import Field, model_validator

from spatialpend_cli import dynamics, simulate
from spatialpend_cli.config_base import Section
from spatialpend_cli.control import build_controller
from spatialpend_cli.control.bank import ControllerBank

MAX_SAMPLES = 10_000_000           # shell samples per controller (about a minute each on one core)
MAX_CHECK_STATES = 100_000         # states simulated in the check
MAX_MAP_POINTS_PER_AXIS = 201
BATCH = 1000                       # shell samples drawn at one level (the method's sequential step, batched)
FD_STEP = 1e-6                     # central-difference step of the Jacobian, SI units of xi
REFINE_STARTS, REFINE_ROUNDS, REFINE_CANDIDATES, REFINE_BISECTIONS = 8, 80, 64, 30   # the local search
REFINE_SIGMA, REFINE_SIGMA_MIN, REFINE_FACTOR = 0.3, 1e-3, 0.98
SLICE_TILT = 1e-3                  # rad, the tilt that gives the slice's matrix
DECREASE_RTOL = 1e-9               # round-off allowance on V between recorded samples of a check run
_I_S5, _I_ALPHA, _I_BETA = (dynamics.STATE_NAMES.index(n) for n in ("s5", "alpha", "beta"))


class BasinGrid(Section):
    """The (alpha0, beta0) grid of the simulated basin map, from rest."""

    alpha0_range_deg: tuple[float, float] = (-15.0, 15.0)
    beta0_range_deg: tuple[float, float] = (-15.0, 15.0)
    points_per_axis: Annotated[int, Field(ge=2, le=MAX_MAP_POINTS_PER_AXIS)] = 31


class RoaSpec(Section):
    """What `spatialpend roa` computes (configs/roa.yaml)."""

    controllers: Annotated[list[str], Field(min_length=1)] = ["lqr", "lqg", "sosmc"]
    samples: Annotated[int, Field(ge=1, le=MAX_SAMPLES)] = 20_000          # N per controller
    check_states: Annotated[int, Field(ge=1, le=MAX_CHECK_STATES)] = 1000  # M per controller
    duration_s: Annotated[float, Field(gt=0, le=60.0)] = 1.0               # every check and map run
    record_interval_s: Annotated[float, Field(gt=0)] = 1e-2                # V compared at these steps
    confidence: Annotated[float, Field(gt=0, lt=1)] = 0.99                 # 1 - delta of the statement
    next_level: Annotated[float, Field(gt=1, le=10)] = 1.1                 # counterexamples sought up to this x rho*
    seed: Annotated[int, Field(ge=0)] = 0
    basin: BasinGrid = BasinGrid()

    @model_validator(mode="after")
    def _known_controllers(self) -> "RoaSpec":
        from spatialpend_cli.control import CONTROLLERS

        unknown = [c for c in self.controllers if c not in CONTROLLERS or c == "none"]
        if unknown:
            raise ValueError(f"controllers: {', '.join(unknown)} not one of "
                             f"{', '.join(c for c in CONTROLLERS if c != 'none')}")
        return self


def ideal_rig_problem(cfg) -> str | None:
    """Why `cfg`'s rig is not the ideal one the region is computed for (None if it is)."""
    s, a = cfg.sensors, cfg.actuators
    settings = {"sensors.delay_samples": (s.delay_samples, 0), "sensors.counts_per_rev": (s.counts_per_rev, None),
                "sensors.s5_resolution_um": (s.s5_resolution_um, None),
                "sensors.velocity_source": (s.velocity_source, "true"), "actuators.time_constant_s": (a.time_constant_s, 0.0),
                "actuators.tau2_rate_max_Nm_s": (a.tau2_rate_max_Nm_s, None),
                "actuators.f5_rate_max_N_s": (a.f5_rate_max_N_s, None)}
    for key, (value, ideal) in settings.items():
        if value != ideal:
            return (f"{key} = {value}: the region of attraction is computed for the ideal rig "
                    f"({key} = {ideal}), whose loop state is the plant's and the controller's alone")
    return None


@dataclass
class SampledLoop:
    """One controller's sampled closed loop on the configured plant (module docstring): F and its state."""

    name: str
    controller: object
    params: dynamics.PlantParams
    settings: simulate.SimulationSettings
    x_eq: np.ndarray

    @property
    def dimension(self) -> int:
        return dynamics.N_X + self.controller.n_internal

    @property
    def period(self) -> float:
        return self.settings.control_steps * self.settings.dt

    def state_names(self) -> list[str]:
        """Names of xi's entries: the plant's deviations, then the internal state (an estimate's as *_hat)."""
        n = self.controller.n_internal
        if n == dynamics.N_X and self.controller.state_estimate(np.zeros((1, n))) is not None:
            internal = [f"{name}_hat" for name in dynamics.STATE_NAMES]
        else:
            internal = [f"internal_{i}" for i in range(n)]
        return [*dynamics.STATE_NAMES, *internal]

    def ended(self, xi: np.ndarray, undefined: np.ndarray | None = None) -> np.ndarray:
        """Rows where the simulator would end the run at state xi (simulate.classify), NaN rows too."""
        x, z = self.x_eq + xi[:, : dynamics.N_X], xi[:, dynamics.N_X :]
        undefined = np.zeros(xi.shape[0], dtype=bool) if undefined is None else undefined
        with np.errstate(invalid="ignore"):
            return simulate.classify(x, z, undefined, self.settings, self.params) != simulate.RUNNING_CODE

    def step(self, xi: np.ndarray) -> np.ndarray:
        """F(xi): the loop's state one control period on (n, dimension); NaN rows where a run would end."""
        n = xi.shape[0]
        x, z = self.x_eq + xi[:, : dynamics.N_X], xi[:, dynamics.N_X :].copy()
        bank, group = ControllerBank([self.controller]), np.zeros(n, dtype=int)
        no_force, no_noise = np.zeros((n, dynamics.N_U)), np.zeros((n, dynamics.N_Q))
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            command = self.controller.output(0.0, x[:, : dynamics.N_Q], x, z)
            applied = np.clip(command, -self.settings.u_max, self.settings.u_max)
            undefined = ~np.isfinite(applied).all(axis=1)
            ended = self.ended(xi)
            for _ in range(self.settings.control_steps):
                x, z, _, singular = simulate.rk4_step(bank, group, self.params, x, z, applied, applied, no_force,
                                                      no_force, no_noise, self.settings.rig, self.settings.dt)
                undefined |= singular
                ended |= self.ended(np.hstack([x - self.x_eq, z]), undefined)
            z = self.controller.internal_update(x[:, : dynamics.N_Q], command, applied, z)
        out = np.hstack([x - self.x_eq, z])
        out[ended] = np.nan
        return out

    def jacobian(self) -> np.ndarray:
        """dF/dxi at xi = 0 by central differences (one batched call)."""
        d = self.dimension
        probes = np.vstack([np.eye(d), -np.eye(d)]) * FD_STEP
        images = self.step(probes)
        return ((images[:d] - images[d:]) / (2 * FD_STEP)).T


def sampled_loop(name: str, cfg) -> SampledLoop:
    """The sampled loop of controller `name` designed from `cfg` (ValueError for a rig it does not cover)."""
    problem = ideal_rig_problem(cfg)
    if problem:
        raise ValueError(problem)
    controller = build_controller(name, cfg)
    n = controller.n_internal
    if n and not _internal_state_is_estimate(controller):
        raise ValueError(f"controller {name!r} keeps an internal state that is not its state estimate: the check by "
                         f"simulation could not follow V along a run")
    settings = simulate.settings_from_config(cfg)
    return SampledLoop(name, controller, simulate.simulated_plant(cfg), settings,
                       dynamics.equilibrium_state(np.asarray(cfg.equilibrium_q())))


def _internal_state_is_estimate(controller) -> bool:
    """Is z the deviation of the controller's state estimate from x_e (so a recorded estimate gives z back)?"""
    z = np.random.default_rng(0).standard_normal((2, controller.n_internal))
    estimate = controller.state_estimate(z)
    if estimate is None or controller.n_internal != dynamics.N_X:
        return False
    return bool(np.allclose(estimate - estimate[:1], z - z[:1], rtol=0, atol=1e-12))


# ---------------------------------------------------------------------------------------------
# The candidate


@dataclass(frozen=True)
class Candidate:
    """V = xi^T P xi, where it comes from, and the sampled linear loop's spectral radius."""

    P: np.ndarray | None               # None: no Lyapunov function (x_e unstable)
    source: str                        # "riccati", "lyapunov" or "none"
    spectral_radius: float


def riccati_matrix(name: str, cfg) -> np.ndarray | None:
    """The Riccati solution of an LQR's design (continuous eq 19, or discrete on the zero-order-hold model); None else."""
    if name != "lqr":
        return None
    from scipy.linalg import solve_continuous_are, solve_discrete_are

    from spatialpend_cli.control.discrete import zero_order_hold
    from spatialpend_cli.control.lqg import lqr_weights, plant_linearisation

    A, B, _ = plant_linearisation(cfg)
    Q, R = lqr_weights(cfg.lqr.rho, cfg.lqr.gamma)
    if cfg.lqr.design == "continuous":
        return solve_continuous_are(A, B, Q, R)
    return solve_discrete_are(*zero_order_hold(A, B, cfg.simulation.control_period_s), Q, R)


def lyapunov_candidate(loop: SampledLoop, riccati: np.ndarray | None = None) -> Candidate:
    """The candidate of the module docstring from the loop's Jacobian (and an LQR's Riccati P)."""
    from scipy.linalg import solve_discrete_lyapunov

    J = loop.jacobian()
    radius = float(np.max(np.abs(np.linalg.eigvals(J))))
    if not np.isfinite(J).all() or radius >= 1.0:
        return Candidate(None, "none", radius)
    if riccati is not None and np.linalg.eigvalsh(_symmetric(J.T @ riccati @ J - riccati)).max() < 0:
        return Candidate(_symmetric(riccati), "riccati", radius)
    P = solve_discrete_lyapunov(J.T, loop.period * np.eye(loop.dimension))
    return Candidate(_symmetric(P), "lyapunov", radius)


def _symmetric(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


# ---------------------------------------------------------------------------------------------
# Sampling


def quadratic_form(xi: np.ndarray, P: np.ndarray) -> np.ndarray:
    """V = xi^T P xi per row (NaN rows give NaN)."""
    return np.einsum("ni,ij,nj->n", xi, P, xi)


def uniform_in_ellipsoid(P: np.ndarray, rho: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """n states uniform in {xi^T P xi <= rho}: a direction uniform on the sphere, radius U^(1/d), mapped by P^-1/2."""
    d = P.shape[0]
    direction = rng.standard_normal((n, d))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    w = direction * (rng.random(n) ** (1.0 / d))[:, None] * math.sqrt(rho)
    L = np.linalg.cholesky(P)                   # P = L L^T, V = |L^T xi|^2 = |w|^2
    return np.linalg.solve(L.T, w.T).T


def counterexamples(loop: SampledLoop, P: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Rows where V does not fall over one period, or where the loop has no next state."""
    V, V_next = quadratic_form(xi, P), quadratic_form(loop.step(xi), P)
    return ~(V_next < V)                        # NaN (a run that would end) counts


def initial_level(loop: SampledLoop, P: np.ndarray) -> float:
    """The largest level whose ellipsoid stays within the fall angle and the slider's travel."""
    P_inv = np.linalg.inv(P)
    x_eq, (lo, hi) = loop.x_eq, loop.settings.s5_range
    limits = {_I_ALPHA: loop.settings.fall_angle, _I_BETA: loop.settings.fall_angle,
              _I_S5: min(hi - x_eq[_I_S5], x_eq[_I_S5] - lo)}
    return min(limit**2 / P_inv[i, i] for i, limit in limits.items())


@dataclass(frozen=True)
class Level:
    """The shell sampling's outcome: rho*, the samples, and the statement's numbers."""

    rho: float
    samples: int
    shrinks: int                        # counterexamples that lowered rho
    confirming: int                     # samples drawn after the last shrink (none a counterexample)
    epsilon: float                      # bound on the volume fraction where V does not fall, at `confidence`
    confidence: float
    next_level: float                   # rho* times this ...
    next_samples: int                   # ... where this many were drawn ...
    next_counterexamples: int           # ... and this many failed


def _whitening(P: np.ndarray) -> np.ndarray:
    """L^T with P = L L^T: w = L^T xi has |w|^2 = V."""
    return np.linalg.cholesky(P).T


def _sample(loop: SampledLoop, P: np.ndarray, rho: float, samples: int, rng: np.random.Generator,
            progress: Callable[[int], None]) -> tuple[float, np.ndarray, int, int]:
    """The shell sampling proper: (rho, the counterexamples that lowered it (k, dimension), shrinks, samples
    since the last one)."""
    drawn, since, found = 0, 0, []
    while drawn < samples:
        n = min(BATCH, samples - drawn)
        xi = uniform_in_ellipsoid(P, rho, n, rng)
        bad = counterexamples(loop, P, xi)
        drawn += n
        progress(n)
        if bad.any():
            V = quadratic_form(xi[bad], P)
            found.append(xi[bad][np.argmin(V)])
            rho, since = min(rho, float(V.min())), 0
        else:
            since += n
    return rho, np.reshape(found, (len(found), P.shape[0])), len(found), since


def _first_failure(loop: SampledLoop, P: np.ndarray, directions: np.ndarray, s_bad: np.ndarray) -> np.ndarray:
    """Per whitened unit direction d, a radius s <= s_bad at which d s is a counterexample, by bisection
    from s_bad (a counterexample) towards 0 (V falls near x_e): the lowest crossing it can tell."""
    back = np.linalg.inv(_whitening(P))
    lo, hi = np.zeros(len(directions)), np.array(s_bad, dtype=float)
    for _ in range(REFINE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        bad = counterexamples(loop, P, (directions * mid[:, None]) @ back.T)
        hi, lo = np.where(bad, mid, hi), np.where(bad, lo, mid)
    return hi


def refine_counterexamples(loop: SampledLoop, P: np.ndarray, found: np.ndarray, rng: np.random.Generator) -> float:
    """The lowest level of counterexamples `found` (k, dimension) after a local search from each over directions
    (random perturbations of the direction on V's unit sphere, each tried just below the best level of its
    start so far, the step halved when none fails there; the k searches batched). Every level it returns is
    that of a counterexample it evaluated."""
    W = _whitening(P)
    back = np.linalg.inv(W)
    w = found @ W.T
    d = w / np.linalg.norm(w, axis=1, keepdims=True)
    s = _first_failure(loop, P, d, np.linalg.norm(w, axis=1))
    sigma = np.full(len(d), REFINE_SIGMA)
    for _ in range(REFINE_ROUNDS):
        active = np.flatnonzero(sigma >= REFINE_SIGMA_MIN)
        if not active.size:
            break
        trial = d[active, None, :] + sigma[active, None, None] * rng.standard_normal((active.size, REFINE_CANDIDATES,
                                                                                      d.shape[1]))
        trial /= np.linalg.norm(trial, axis=2, keepdims=True)
        target = REFINE_FACTOR * s[active]
        bad = counterexamples(loop, P, (trial * target[:, None, None]).reshape(-1, d.shape[1]) @ back.T)
        bad = bad.reshape(active.size, REFINE_CANDIDATES)
        better = bad.any(axis=1)
        sigma[active[~better]] *= 0.5
        if better.any():
            rows = active[better]
            d[rows] = trial[better, np.argmax(bad[better], axis=1)]
            s[rows] = _first_failure(loop, P, d[rows], target[better])
    return float(np.min(s) ** 2)


def certified_level(loop: SampledLoop, P: np.ndarray, samples: int, rng: np.random.Generator, confidence: float,
                    next_level: float, progress: Callable[[int], None] = lambda n: None) -> Level:
    """rho* with `samples` shell samples (module docstring): half search, the lowest counterexample refined by
    a local search, half confirm (the statement's samples: those after the confirmation's last shrink); then
    counterexamples up to next_level rho*."""
    search = samples // 2
    rho, found, shrinks, _ = _sample(loop, P, initial_level(loop, P), search, rng, progress)
    if len(found):                              # the lowest ones start the local search
        rho = min(rho, refine_counterexamples(loop, P, found[-REFINE_STARTS:], rng))
    rho, _, confirm_shrinks, confirming = _sample(loop, P, rho, samples - search, rng, progress)
    epsilon = math.log(1.0 / (1.0 - confidence)) / confirming if confirming else 1.0
    n_next = max(1, samples // 10)
    next_bad = int(counterexamples(loop, P, uniform_in_ellipsoid(P, next_level * rho, n_next, rng)).sum())
    return Level(rho, samples, shrinks + confirm_shrinks, confirming, min(1.0, epsilon), confidence, next_level,
                 n_next, next_bad)


# ---------------------------------------------------------------------------------------------
# Simulation: the check and the basin map


def quiet_disturbances(x0: np.ndarray) -> simulate.Disturbances:
    """Runs from x0 (n, 8) with no impulse and no noise."""
    n = x0.shape[0]
    return simulate.Disturbances(x0=x0, impulse_torque=np.zeros((n, 1, 2)), impulse_windows=np.full((n, 1, 2), np.nan),
                                 actuator_band=np.zeros((n, 2)), gaussian=np.zeros(n, dtype=bool),
                                 measurement_std=np.zeros((n, dynamics.N_Q)), seeds=np.zeros(n, dtype=int))


def run_settings(loop: SampledLoop, duration: float, record_interval: float) -> simulate.SimulationSettings:
    """The loop's settings for runs of `duration`, recorded every whole number of periods near record_interval."""
    periods = max(1, int(round(duration / loop.period)))
    stride = loop.settings.control_steps * max(1, min(periods, int(round(record_interval / loop.period))))
    return replace(loop.settings, n_steps=periods * loop.settings.control_steps, record_stride=stride)


def simulate_from(loop: SampledLoop, x0: np.ndarray, settings: simulate.SimulationSettings,
                  internal: np.ndarray | None = None) -> simulate.BatchResult:
    """Runs of the loop from x0 (and the internal state `internal`, else the controller's own start) on the
    compiled engine, or on numpy for a controller without a compiled form."""
    from spatialpend_cli import engine

    dist = quiet_disturbances(x0)
    fields = engine.simulate_batch(loop.controller, loop.params, settings, dist, simulate.NoiseStreams(dist),
                                   record=True, initial_internal=internal)
    if fields is not None:
        return simulate.BatchResult(**fields)
    return simulate.simulate_batch(loop.controller, loop.params, settings, dist, record=True, initial_internal=internal)


def recorded_states(loop: SampledLoop, result: simulate.BatchResult) -> np.ndarray:
    """xi at every recorded sample (runs, samples, dimension): the plant's deviation and the recorded estimate's."""
    xi = [result.x - loop.x_eq]
    if loop.controller.n_internal:
        xi.append(result.x_hat - loop.x_eq)
    return np.concatenate(xi, axis=2)


@dataclass(frozen=True)
class Check:
    """The check by simulation of states uniform in {V <= rho*}."""

    states: int
    successes: int                     # none ended, left the set or had V rise
    stabilised: int                    # of them, stabilised at the end of the run (simulate's definition)
    statuses: dict                     # status -> count
    left_set: int                      # V rose above rho* somewhere
    v_rose: int                        # V rose between two recorded samples
    worst_v_ratio: float               # max over runs and recorded samples of V(t_i+1) / V(t_i)
    worst_final_ratio: float           # max over runs of V(end) / V(0)
    duration: float


def check_by_simulation(loop: SampledLoop, P: np.ndarray, rho: float, states: int, rng: np.random.Generator,
                        duration: float, record_interval: float) -> Check:
    """M = `states` runs from states uniform in {V <= rho} (module docstring)."""
    xi0 = uniform_in_ellipsoid(P, rho, states, rng)
    settings = run_settings(loop, duration, record_interval)
    result = simulate_from(loop, loop.x_eq + xi0[:, : dynamics.N_X], settings,
                           xi0[:, dynamics.N_X :] if loop.controller.n_internal else None)
    xi = recorded_states(loop, result)
    V = np.einsum("nti,ij,ntj->nt", xi, P, xi)
    V0 = quadratic_form(xi0, P)
    recorded = np.isfinite(V)
    with np.errstate(invalid="ignore", divide="ignore"):
        left = np.any(recorded & (V > rho * (1 + DECREASE_RTOL)), axis=1)
        ratio = V[:, 1:] / V[:, :-1]
        rise = np.any(ratio > 1 + DECREASE_RTOL, axis=1)
    ended = np.isin(result.status, [simulate.FELL, simulate.LEFT_WORKSPACE, simulate.DIVERGED])
    ok = ~ended & ~left & ~rise
    last = V[np.arange(states), recorded.sum(axis=1) - 1]
    statuses = {s: int(np.sum(result.status == s)) for s in simulate.STATUSES if np.any(result.status == s)}
    return Check(states, int(ok.sum()), int(np.sum(ok & (result.status == simulate.STABILISED))), statuses,
                 int(left.sum()), int(rise.sum()), float(np.nanmax(ratio)), float(np.max(last / V0)), settings.duration)


@dataclass(frozen=True)
class BasinMap:
    """The simulated basin over (alpha0, beta0) from rest, with V of each grid point's initial loop state."""

    alpha0_deg: np.ndarray             # (points,)
    beta0_deg: np.ndarray
    status: np.ndarray                 # (points,) simulate.STATUSES
    V0: np.ndarray                     # (points,) V at the run's initial xi (NaN without a candidate)


def initial_loop_states(loop: SampledLoop, alpha0: np.ndarray, beta0: np.ndarray) -> np.ndarray:
    """xi at t = 0 of runs from rest at tilts (alpha0, beta0) in rad, the internal state as the controller starts it."""
    x0 = np.tile(loop.x_eq, (alpha0.size, 1))
    x0[:, _I_ALPHA] += alpha0
    x0[:, _I_BETA] += beta0
    z0 = loop.controller.initial_internal(x0[:, : dynamics.N_Q])
    return np.hstack([x0 - loop.x_eq, z0])


def slice_matrix(loop: SampledLoop, P: np.ndarray) -> np.ndarray:
    """S (2, 2) with V(xi_0) = [alpha0 beta0] S [alpha0 beta0]^T for the start from rest at a tilt (rad): the
    start is linear in the tilt for every built-in controller (the LQG's measured estimate), so its columns are
    the start at a small tilt divided by it."""
    E = initial_loop_states(loop, np.array([SLICE_TILT, 0.0]), np.array([0.0, SLICE_TILT])).T / SLICE_TILT
    return _symmetric(E.T @ P @ E)


def basin_map(loop: SampledLoop, P: np.ndarray | None, grid: BasinGrid, duration: float) -> BasinMap:
    """The basin map of the loop (module docstring) on `grid`."""
    a, b = np.meshgrid(np.linspace(*grid.alpha0_range_deg, grid.points_per_axis),
                       np.linspace(*grid.beta0_range_deg, grid.points_per_axis), indexing="ij")
    a, b = a.ravel(), b.ravel()
    xi0 = initial_loop_states(loop, np.deg2rad(a), np.deg2rad(b))
    result = simulate_from(loop, loop.x_eq + xi0[:, : dynamics.N_X], run_settings(loop, duration, duration))
    V0 = np.full(a.size, np.nan) if P is None else quadratic_form(xi0, P)
    return BasinMap(a, b, result.status, V0)


# ---------------------------------------------------------------------------------------------
# One controller's result


@dataclass(frozen=True)
class RoaResult:
    """Everything `spatialpend roa` reports for one controller (rho = 0 and no level where there is no region)."""

    controller: str
    state_names: list
    candidate: Candidate
    period: float
    level: Level | None
    check: Check | None
    basin: BasinMap
    slice_matrix: np.ndarray          # (2, 2): V of the start from rest at tilts (alpha0, beta0) in rad (quadratic)

    @property
    def rho(self) -> float:
        return 0.0 if self.level is None else self.level.rho

    @property
    def certified(self) -> bool:
        return self.level is not None and self.level.rho > 0

    def semi_axes(self) -> np.ndarray:
        """The ellipsoid's semi-axes sqrt(rho / eig P), SI units of xi along P's eigenvectors (empty: no region)."""
        if not self.certified:
            return np.zeros(0)
        return np.sqrt(self.rho / np.linalg.eigvalsh(self.candidate.P))

    def volume(self) -> float:
        """Volume of {V <= rho*} in the SI units of xi: the unit ball's times the product of the semi-axes."""
        if not self.certified:
            return 0.0
        d = len(self.state_names)
        return float(math.pi ** (d / 2) / math.gamma(d / 2 + 1) * np.prod(self.semi_axes()))

    def slice_extent_deg(self, axis: str) -> float:
        """Where the certified slice (from rest, the controller's own start) crosses the alpha or beta axis, deg."""
        if not self.certified:
            return 0.0
        i = 0 if axis == "alpha" else 1
        return float(np.rad2deg(math.sqrt(self.rho / self.slice_matrix[i, i])))

    def slice_area_deg2(self) -> float:
        """Area of the certified slice {(alpha0, beta0): V <= rho*} in deg^2."""
        if not self.certified:
            return 0.0
        return float(math.pi * self.rho / math.sqrt(np.linalg.det(self.slice_matrix)) * np.rad2deg(1.0) ** 2)

    def basin_area_deg2(self) -> float:
        """Area of the map's stabilised grid points, each its cell of the grid, deg^2."""
        a, b = np.unique(self.basin.alpha0_deg), np.unique(self.basin.beta0_deg)
        cell = (a[-1] - a[0]) / (a.size - 1) * (b[-1] - b[0]) / (b.size - 1)
        return float(np.sum(self.basin.status == simulate.STABILISED) * cell)

    def inside_slice(self) -> np.ndarray:
        """Grid points of the basin map inside the certified slice."""
        return np.nan_to_num(self.basin.V0, nan=np.inf) <= self.rho if self.certified else np.zeros(self.basin.V0.size, bool)

    def failures_inside(self) -> int:
        """Grid points inside the certified slice whose run fell, left the workspace or diverged (must be 0)."""
        failed = np.isin(self.basin.status, [simulate.FELL, simulate.LEFT_WORKSPACE, simulate.DIVERGED])
        return int(np.sum(failed & self.inside_slice()))

    def basin_share(self) -> float:
        """The certified slice's area as a share of the map's stabilised area."""
        basin = self.basin_area_deg2()
        return self.slice_area_deg2() / basin if basin > 0 else 0.0


def region_of_attraction(name: str, cfg, spec: RoaSpec, rng: np.random.Generator,
                         progress: Callable[[int], None] = lambda n: None) -> RoaResult:
    """Candidate, rho*, check and basin map of controller `name` on `cfg`'s plant (module docstring).

    ValueError where the rig is not the ideal one or the controller cannot be designed."""
    loop = sampled_loop(name, cfg)
    candidate = lyapunov_candidate(loop, riccati_matrix(name, cfg))
    level = check = None
    if candidate.P is not None:
        level = certified_level(loop, candidate.P, spec.samples, rng, spec.confidence, spec.next_level, progress)
        check = check_by_simulation(loop, candidate.P, level.rho, spec.check_states, rng, spec.duration_s,
                                    spec.record_interval_s)
    else:
        progress(spec.samples)
    return RoaResult(name, loop.state_names(), candidate, loop.period, level, check,
                     basin_map(loop, candidate.P, spec.basin, spec.duration_s),
                     np.zeros((2, 2)) if candidate.P is None else slice_matrix(loop, candidate.P))


def run_roa(cfg, spec: RoaSpec, progress: Callable[[int], None] = lambda n: None) -> list[RoaResult]:
    """region_of_attraction of every controller of the spec, each with its own seeded Generator
    (SeedSequence of the spec's seed and the controller's position), so a run does not depend on the others'."""
    seeds = np.random.SeedSequence(spec.seed).spawn(len(spec.controllers))
    return [region_of_attraction(name, cfg, spec, np.random.default_rng(seed), progress)
            for name, seed in zip(spec.controllers, seeds)]


def work_units(spec: RoaSpec) -> int:
    """What a progress bar counts: the shell samples of every controller."""
    return spec.samples * len(spec.controllers)


def roa_tables(results: list[RoaResult]) -> dict:
    """The command's tables as pandas DataFrames: roa (one row per controller), roa_P, roa_map."""
    import pandas as pd

    return {"roa": pd.DataFrame(roa_rows(results)), "roa_P": pd.DataFrame(p_rows(results), columns=["controller", "row", "column", "P"]),
            "roa_map": pd.DataFrame(map_rows(results))}


def summary_lines(results: list[RoaResult]) -> list[str]:
    """What the command says about each controller, one or two lines each."""
    lines = []
    for r in results:
        if not r.certified:
            lines.append(f"{r.controller}: no region: x_e is unstable on the loop sampled at {r.period * 1e3:g} ms "
                         f"(spectral radius {r.candidate.spectral_radius:.4g} >= 1), so no Lyapunov function exists")
            continue
        level, check = r.level, r.check
        lines.append(
            f"{r.controller}: rho* = {r.rho:.4g} ({r.candidate.source} P, {len(r.state_names)} states), the slice from rest "
            f"reaches {r.slice_extent_deg('alpha'):.3g} deg on alpha, {r.slice_extent_deg('beta'):.3g} deg on beta; "
            f"no counterexample in the {level.confirming} samples after the last of {level.shrinks} shrinks: with "
            f"{100 * level.confidence:g} % confidence V falls on all but {100 * level.epsilon:.2g} % of the set")
        lines.append(
            f"  check: {check.successes}/{check.states} states stayed in the set with V falling for {check.duration:g} s "
            f"({check.stabilised} stabilised; worst V ratio between samples {check.worst_v_ratio:.4g}, at the end "
            f"{check.worst_final_ratio:.3g}); map: {int(r.inside_slice().sum())} of {r.basin.status.size} grid points in "
            f"the slice, {r.failures_inside()} of them falling; slice {100 * r.basin_share():.3g} % of the basin's area")
    return lines


def roa_rows(results: list[RoaResult]) -> list[dict]:
    """One row per controller for roa.csv (plain floats, ints, str)."""
    rows = []
    for r in results:
        region = ("certified" if r.certified else
                  f"none: x_e is unstable on the sampled loop (spectral radius {r.candidate.spectral_radius:.4g} >= 1), "
                  f"no Lyapunov function exists" if r.candidate.P is None else "none: rho* = 0")
        level, check, axes = r.level, r.check, r.semi_axes()
        rows.append({
            "controller": r.controller, "region": region, "candidate": r.candidate.source,
            "spectral_radius": r.candidate.spectral_radius, "control_period_s": r.period,
            "state_dimension": len(r.state_names), "rho_star": r.rho,
            "semi_axis_min": float(axes.min()) if axes.size else 0.0,
            "semi_axis_max": float(axes.max()) if axes.size else 0.0,
            "semi_axes": " ".join(f"{a:.6g}" for a in axes), "volume": r.volume(),
            "slice_alpha_extent_deg": r.slice_extent_deg("alpha"), "slice_beta_extent_deg": r.slice_extent_deg("beta"),
            **{f"slice_S_{k}_per_rad2": float(r.slice_matrix[i, j])
               for k, (i, j) in {"alpha_alpha": (0, 0), "alpha_beta": (0, 1), "beta_beta": (1, 1)}.items()},
            "slice_area_deg2": r.slice_area_deg2(), "basin_area_deg2": r.basin_area_deg2(),
            "samples": level.samples if level else 0, "shrinks": level.shrinks if level else 0,
            "confirming_samples": level.confirming if level else 0,
            "confidence": level.confidence if level else float("nan"),
            "epsilon": level.epsilon if level else float("nan"),
            "next_level_factor": level.next_level if level else float("nan"),
            "next_level_samples": level.next_samples if level else 0,
            "next_level_counterexamples": level.next_counterexamples if level else 0,
            "check_states": check.states if check else 0, "check_successes": check.successes if check else 0,
            "check_stabilised": check.stabilised if check else 0,
            "check_left_set": check.left_set if check else 0, "check_v_rose": check.v_rose if check else 0,
            "check_worst_v_ratio": check.worst_v_ratio if check else float("nan"),
            "check_worst_final_v_ratio": check.worst_final_ratio if check else float("nan"),
            "check_duration_s": check.duration if check else 0.0,
            "map_points": int(r.basin.status.size), "map_stabilised": int(np.sum(r.basin.status == simulate.STABILISED)),
            "map_points_in_slice": int(r.inside_slice().sum()), "map_failures_in_slice": r.failures_inside(),
            "slice_share_of_basin": r.basin_share(),
        })
    return rows


def p_rows(results: list[RoaResult]) -> list[dict]:
    """roa_P.csv in long form: controller, row and column state, P entry (SI units of xi)."""
    return [{"controller": r.controller, "row": a, "column": b, "P": float(r.candidate.P[i, j])}
            for r in results if r.candidate.P is not None
            for i, a in enumerate(r.state_names) for j, b in enumerate(r.state_names)]


def map_rows(results: list[RoaResult]) -> list[dict]:
    """The basin maps as rows: controller, alpha0_deg, beta0_deg, status, V0 / rho*, inside the slice."""
    return [{"controller": r.controller, "alpha0_deg": float(a), "beta0_deg": float(b), "status": str(s),
             "v_over_rho": float(v / r.rho) if r.certified else float("nan"), "in_slice": bool(inside)}
            for r in results
            for a, b, s, v, inside in zip(r.basin.alpha0_deg, r.basin.beta0_deg, r.basin.status, r.basin.V0,
                                          r.inside_slice())]
