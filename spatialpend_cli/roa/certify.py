"""Regions of attraction a controller provably keeps: a Lyapunov level set of the sampled closed
loop, its level found by sampling, then checked by simulation (beyond the paper; docs/roa.md).

The loop (roa/loop.py) is the controller's law as the simulator runs it, on the configured plant
and rig without noise or impulses. Its state at the control instant t_k is

    xi_k = [x_k - x_e, z_k, m_k]

(x in dynamics.STATE_NAMES order, z the controller's internal state after its update at t_k, m the
rig's memory that reaches the future: the last measurement and filtered rate of an estimated rate,
the commands in flight of a delay, the last applied command of a rate limit, the actuator lag's
output), and one period is the map xi_k+1 = F(xi_k), on the compiled engine (a state where the
simulator would end the run has no F). Quantised encoders have no Lyapunov function of x_e
(roa.loop.rig_problem).

Candidate V(xi) = xi^T P xi:
- the one the controller's design offers (its spec's lyapunov_candidate hook, control/registry.py:
  the LQR's is the Riccati solution of its design, eq 19, a discrete design's DARE on the
  zero-order-hold model, V of the linear loop it was designed on), where it is a matrix on the
  loop's state (the LQR's: where that state is the plant's alone);
- else: the discrete Lyapunov equation J^T P J - P = -T I of the Jacobian J = dF/dxi at 0
  (central differences through the controller contract); T I is the continuous equation's Q = I
  held over one period.
If J's spectral radius is at least 1, x_e is unstable and no Lyapunov function exists: the result
says so (rho* = 0). If the design's P does not fall on the sampled linear loop (J^T P J - P not
negative definite, as for a continuous LQR held too long), the Lyapunov-equation P is used instead.

Level rho* (Najafi, Babuska, Lopes 2016, the fast sampling method): states are drawn uniformly in
{V <= rho}, batch by batch (most of an ellipsoid's volume lies near its shell: half of an 8-D one
has V > 0.84 rho); a state where V does not fall, V(F(xi)) >= V(xi), or that has no F is a
counterexample, and rho shrinks to the smallest V of a batch's counterexamples. It starts where
the ellipsoid touches the fall angle or the slider's travel. Half of the N samples search so; a
local search from the lowest counterexamples (refine_counterexamples) then lowers rho to the
lowest counterexample it finds (uniform samples alone miss the thin sets of them that reach far
in); the other half confirm, shrinking rho again at any counterexample they meet.

The statement that goes with it: the n states drawn after the last shrink of the confirmation are
independent and uniform in {V <= rho*} and none is a counterexample. Had the states where V does not fall taken a
fraction epsilon of the set's volume, all n would miss them with probability (1 - epsilon)^n; so
with confidence 1 - delta they take less than epsilon = ln(1 / delta) / n of it. A sampled
certificate, not a proof: a sum-of-squares program would give one.

The check by simulation and the basin map: roa/study.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Callable

import numpy as np
from pydantic import Field, model_validator

from spatialpend_cli.config import ConfigError
from spatialpend_cli.control import FEEDBACK_BUILT_INS, OPEN_LOOP
from spatialpend_cli.schema import Section
from spatialpend_cli.model import dynamics
from spatialpend_cli.roa.loop import SampledLoop

MAX_SAMPLES = 10_000_000           # shell samples per controller (about a minute each on one core)
MAX_CHECK_STATES = 100_000         # states simulated in the check
MAX_MAP_POINTS_PER_AXIS = 201
BATCH = 500                       # shell samples drawn at one level (the method's sequential step, batched)
REFINE_STARTS, REFINE_ROUNDS, REFINE_CANDIDATES, REFINE_BISECTIONS = 16, 80, 64, 30   # the local search
REFINE_SIGMA, REFINE_SIGMA_MIN, REFINE_FACTOR = 0.3, 1e-3, 0.98
_I_S5, _I_ALPHA, _I_BETA = (dynamics.STATE_NAMES.index(n) for n in ("s5", "alpha", "beta"))


class BasinGrid(Section):
    """The (alpha0, beta0) grid of the simulated basin map, from rest."""

    alpha0_range_deg: tuple[float, float] = (-15.0, 15.0)
    beta0_range_deg: tuple[float, float] = (-15.0, 15.0)
    points_per_axis: Annotated[int, Field(ge=2, le=MAX_MAP_POINTS_PER_AXIS)] = 31


class RoaSpec(Section):
    """What `spatialpend roa` computes (configs/roa.yaml)."""

    controllers: Annotated[list[str], Field(min_length=1)] = list(FEEDBACK_BUILT_INS)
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
        from spatialpend_cli.control import CONTROLLERS, resolve_controller

        for reference in self.controllers:      # a registered name or a controller from outside (control.registry)
            if resolve_controller(reference).name == OPEN_LOOP:
                raise ValueError(f"controllers: {reference} is no feedback law; choose one of "
                                 f"{', '.join(c for c in CONTROLLERS if c != OPEN_LOOP)}, or your own")
        return self


def load_roa_spec(path: Path, updates: dict):
    """The spec at `path` with `updates` applied, validated (ConfigError in one line); read as every YAML
    file is (safe_yaml: a regular file of at most 1 MiB of UTF-8, no alias bomb, no key twice)."""
    from pydantic import ValidationError

    from spatialpend_cli.config import describe_validation_error
    from spatialpend_cli.config.safe_yaml import read_yaml_file

    data = read_yaml_file(path, str(path), "region-of-attraction spec") or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a mapping of settings expected")
    try:
        return RoaSpec.model_validate({**data, **updates})
    except ValidationError as exc:
        raise ConfigError(f"{path}: {describe_validation_error(exc, missing_hint='')}") from None


# ---------------------------------------------------------------------------------------------
# The candidate


@dataclass(frozen=True)
class Candidate:
    """V = xi^T P xi, where it comes from, and the sampled linear loop's spectral radius."""

    P: np.ndarray | None               # None: no Lyapunov function (x_e unstable)
    source: str                        # the design's candidate's name ("riccati"), "lyapunov" or "none"
    spectral_radius: float


def design_candidate(loop: SampledLoop):
    """The Lyapunov candidate the loop's controller design offers (its spec's lyapunov_candidate: the LQR's
    Riccati solution), a control.QuadraticCandidate, or None."""
    from spatialpend_cli.control import resolve_controller

    offer = resolve_controller(loop.name).lyapunov_candidate
    return None if offer is None else offer(loop.controller)


def lyapunov_candidate(loop: SampledLoop, offered=None) -> Candidate:
    """The candidate of the module docstring from the loop's Jacobian (and the design's `offered`
    QuadraticCandidate, used where it is a matrix on the loop's state)."""
    from scipy.linalg import solve_discrete_lyapunov

    J = loop.jacobian()
    radius = float(np.max(np.abs(np.linalg.eigvals(J))))
    if not np.isfinite(J).all() or radius >= 1.0:
        return Candidate(None, "none", radius)
    if offered is not None and offered.P.shape == J.shape and np.linalg.eigvalsh(
            symmetric_part(J.T @ offered.P @ J - offered.P)).max() < 0:
        return Candidate(symmetric_part(offered.P), offered.source, radius)
    P = solve_discrete_lyapunov(J.T, loop.period * np.eye(loop.dimension))
    return Candidate(symmetric_part(P), "lyapunov", radius)


def symmetric_part(M: np.ndarray) -> np.ndarray:
    """(M + M^T) / 2."""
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
    shrinks: int                        # batches of samples whose counterexamples lowered rho (search and confirmation)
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
    """The shell sampling proper: (rho, the REFINE_STARTS lowest counterexamples (k, dimension), the batches
    that lowered rho, samples since the last of them)."""
    drawn, since, shrinks, found = 0, 0, 0, []
    while drawn < samples:
        n = min(BATCH, samples - drawn)
        xi = uniform_in_ellipsoid(P, rho, n, rng)
        bad = counterexamples(loop, P, xi)
        drawn += n
        progress(n)
        if bad.any():
            V = quadratic_form(xi[bad], P)
            found.append(xi[bad][np.argsort(V)[:REFINE_STARTS]])
            rho, since, shrinks = min(rho, float(V.min())), 0, shrinks + 1
        else:
            since += n
    found = np.concatenate(found) if found else np.zeros((0, P.shape[0]))
    return rho, found[np.argsort(quadratic_form(found, P))[:REFINE_STARTS]], shrinks, since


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
    """rho* with `samples` shell samples (module docstring): half search, the lowest counterexamples refined by
    a local search, half confirm (the statement's samples: those after the confirmation's last shrink); then
    the counterexamples among samples // 10 states of {V <= next_level rho*}."""
    search = samples // 2
    rho, found, shrinks, _ = _sample(loop, P, initial_level(loop, P), search, rng, progress)
    if len(found):                              # the lowest ones start the local search
        rho = min(rho, refine_counterexamples(loop, P, found, rng))
    rho, _, confirm_shrinks, confirming = _sample(loop, P, rho, samples - search, rng, progress)
    epsilon = math.log(1.0 / (1.0 - confidence)) / confirming if confirming else 1.0
    n_next = max(1, samples // 10)
    next_bad = int(counterexamples(loop, P, uniform_in_ellipsoid(P, next_level * rho, n_next, rng)).sum())
    return Level(rho, samples, shrinks + confirm_shrinks, confirming, min(1.0, epsilon), confidence, next_level,
                 n_next, next_bad)
