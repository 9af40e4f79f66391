"""The region of attraction's study (roa/certify.py gives the certificate): the check by simulation, the
simulated basin map beside it, one controller's result and the command's tables.

Check by simulation: M states drawn uniformly in {V <= rho*} (rates, internal state and the rig's
memory included) are run on the loop's engine, started inside the loop (sim.start's initial_state)
and read back every whole number of periods (loop.SampledLoop.state_of). Each run must end neither
fell, left_workspace nor diverged, stay inside the set and have V fall from one sample to the next.

Basin map: the same loop from rest at a grid of initial tilts (alpha0, beta0), started as the
simulator starts a run (the controller's initial_internal, the rig's initial memory): the states of
the certified slice are those of the grid with V <= rho*, so no grid point that falls or leaves the
workspace may lie inside.

Everything here is arrays in, plain data out (RoaResult); roa_tables and figures/roa.py format them.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from spatialpend_cli import sim
from spatialpend_cli.model import dynamics

from .certify import (BasinGrid, Candidate, Level, RoaSpec, certified_level, lyapunov_candidate, quadratic_form,
                      design_candidate, symmetric_part, uniform_in_ellipsoid)
from .loop import SampledLoop, sampled_loop

SLICE_TILT = 1e-3                  # rad, the tilt that gives the slice's matrix
DECREASE_RTOL = 1e-9               # round-off allowance on V between recorded samples of a check run
_I_ALPHA, _I_BETA = (dynamics.STATE_NAMES.index(n) for n in ("alpha", "beta"))


def run_settings(loop: SampledLoop, duration: float, record_interval: float) -> sim.SimulationSettings:
    """The loop's settings for runs of `duration`, recorded every whole number of periods near record_interval."""
    periods = sim.whole_periods(duration, loop.period)
    stride = loop.settings.control_steps * max(1, min(periods, int(round(record_interval / loop.period))))
    return replace(loop.settings, n_steps=periods * loop.settings.control_steps, record_stride=stride)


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
    status, V = _v_stepped(loop, P, xi0, settings)
    recorded = np.isfinite(V)
    with np.errstate(invalid="ignore", divide="ignore"):
        left = np.any(recorded & (V > rho * (1 + DECREASE_RTOL)), axis=1)
        ratio = V[:, 1:] / V[:, :-1]
        rise = np.any(ratio > 1 + DECREASE_RTOL, axis=1)
        worst = np.nanmax(ratio, axis=1)
    ended = np.isin(status, sim.ENDING_STATUSES)
    final = V[np.arange(states), recorded.sum(axis=1) - 1] / quadratic_form(xi0, P)
    ok = ~ended & ~left & ~rise
    statuses = {s: int(np.sum(status == s)) for s in sim.STATUSES if np.any(status == s)}
    return Check(states, int(ok.sum()), int(np.sum(ok & (status == sim.STABILISED))), statuses, int(left.sum()),
                 int(rise.sum()), float(np.nanmax(worst)), float(np.max(final)), settings.duration)


def _v_stepped(loop: SampledLoop, P: np.ndarray, xi0: np.ndarray, settings) -> tuple[np.ndarray, np.ndarray]:
    """(statuses, V (runs, samples)) of runs from loop states xi0, xi read every record_stride."""
    stepper = loop.start(xi0, settings)
    periods = settings.record_stride // settings.control_steps
    V = [quadratic_form(xi0, P)]
    for _ in range(settings.n_steps // settings.record_stride):
        with np.errstate(invalid="ignore", over="ignore"):
            stepper.advance(periods)
        V.append(quadratic_form(loop.state_of(stepper), P))
    with np.errstate(invalid="ignore", over="ignore"):
        stepper.advance()                         # a last part of a sampling interval, where the duration has one
    return stepper.result().status, np.stack(V, axis=1)


@dataclass(frozen=True)
class BasinMap:
    """The simulated basin over (alpha0, beta0) from rest, with V of each grid point's initial loop state."""

    alpha0_deg: np.ndarray             # (points,)
    beta0_deg: np.ndarray
    status: np.ndarray                 # (points,) sim.STATUSES
    V0: np.ndarray                     # (points,) V at the run's initial xi (NaN without a candidate)


def initial_loop_states(loop: SampledLoop, alpha0: np.ndarray, beta0: np.ndarray) -> np.ndarray:
    """xi at t = 0 of runs from rest at tilts (alpha0, beta0) in rad, started as the simulator starts a run."""
    x0 = np.tile(loop.x_eq, (alpha0.size, 1))
    x0[:, _I_ALPHA] += alpha0
    x0[:, _I_BETA] += beta0
    y0 = x0[:, : dynamics.N_Q]
    return loop.xi_of(loop.layout.start(x0, loop.controller.initial_internal(y0), y0))


def slice_matrix(loop: SampledLoop, P: np.ndarray) -> np.ndarray:
    """S (2, 2) with V(xi_0) = [alpha0 beta0] S [alpha0 beta0]^T for the start from rest at a tilt (rad): the
    start is linear in the tilt for every built-in controller (the LQG's measured estimate), so its columns are
    the start at a small tilt divided by it."""
    E = initial_loop_states(loop, np.array([SLICE_TILT, 0.0]), np.array([0.0, SLICE_TILT])).T / SLICE_TILT
    return symmetric_part(E.T @ P @ E)


def basin_map(loop: SampledLoop, P: np.ndarray | None, grid: BasinGrid, duration: float) -> BasinMap:
    """The basin map of the loop (module docstring) on `grid`."""
    a, b = np.meshgrid(np.linspace(*grid.alpha0_range_deg, grid.points_per_axis),
                       np.linspace(*grid.beta0_range_deg, grid.points_per_axis), indexing="ij")
    a, b = a.ravel(), b.ravel()
    xi0 = initial_loop_states(loop, np.deg2rad(a), np.deg2rad(b))
    settings = run_settings(loop, duration, duration)
    result = sim.simulate(loop.plan(loop.x_eq + xi0[:, : dynamics.N_X], settings), loop.engine, record=False)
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
    rig: str                          # the rig the loop runs on (roa.loop.rig_description)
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
        return float(np.sum(self.basin.status == sim.STABILISED) * cell)

    def inside_slice(self) -> np.ndarray:
        """Grid points of the basin map inside the certified slice."""
        return np.nan_to_num(self.basin.V0, nan=np.inf) <= self.rho if self.certified else np.zeros(self.basin.V0.size, bool)

    def failures_inside(self) -> int:
        """Grid points inside the certified slice whose run fell, left the workspace or diverged (must be 0)."""
        failed = np.isin(self.basin.status, sim.ENDING_STATUSES)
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
    candidate = lyapunov_candidate(loop, design_candidate(loop))
    level = check = None
    if candidate.P is not None:
        level = certified_level(loop, candidate.P, spec.samples, rng, spec.confidence, spec.next_level, progress)
        check = check_by_simulation(loop, candidate.P, level.rho, spec.check_states, rng, spec.duration_s,
                                    spec.record_interval_s)
    progress(spec.check_states if level else spec.samples + spec.check_states)
    basin = basin_map(loop, candidate.P, spec.basin, spec.duration_s)
    progress(spec.basin.points_per_axis ** 2)
    return RoaResult(name, loop.state_names(), candidate, loop.period, loop.rig, level, check, basin,
                     np.zeros((2, 2)) if candidate.P is None else slice_matrix(loop, candidate.P))


def run_roa(cfg, spec: RoaSpec, progress: Callable[[int], None] = lambda n: None) -> list[RoaResult]:
    """region_of_attraction of every controller of the spec, each with its own Generator seeded by the spec's
    seed and the controller's name, so a controller's result does not depend on which others run."""
    return [region_of_attraction(name, cfg, spec, np.random.default_rng([spec.seed, zlib.crc32(name.encode())]),
                                 progress) for name in spec.controllers]


RUN_STEPS_PER_SECOND = 7e5
"""run_roa's speed on one CPU, the shell samples and the check's many recorded samples included: the shipped
spec took 4.4e7 run-steps in 63 s on a busy 2-core machine."""


def run_steps(cfg, spec: RoaSpec) -> dict[str, float]:
    """The run-steps of run_roa by the spec key that sizes them (cost.roa_cost's estimate), from the spec and
    cfg's time step alone: per controller, one period of the loop (its control_steps RK4 steps, whichever
    engine takes them) for every shell sample, next-level sample and Jacobian probe (2 per dimension of xi:
    at most the plant's, an estimate's with the commands a delay-aware law keeps, and the rig's memory of
    roa.loop.memory_parts) and, at most, every trial of the local search (roa/certify.py's REFINE_*: its rounds end
    early once no trial fails); and the check's and the map's runs of duration_s each (a run that falls
    ends early). An upper bound: the check and the map are nearly all of it at the shipped sizes."""
    from spatialpend_cli.roa.certify import REFINE_BISECTIONS, REFINE_CANDIDATES, REFINE_ROUNDS, REFINE_STARTS

    s, sensors, actuators = cfg.simulation, cfg.sensors, cfg.actuators
    control_steps = sim.whole_steps(s.control_period_s, s.dt_s, "simulation.control_period_s")
    run = sim.whole_periods(spec.duration_s, control_steps * s.dt_s) * control_steps   # run_settings' whole periods
    refine = REFINE_STARTS * (REFINE_BISECTIONS + REFINE_ROUNDS * (REFINE_CANDIDATES + REFINE_BISECTIONS))
    in_flight = dynamics.N_U * sensors.delay_samples
    rate_limited = actuators.tau2_rate_max_Nm_s is not None or actuators.f5_rate_max_N_s is not None
    memory = (dynamics.N_Q * ((sensors.velocity_source != "true") + (sensors.velocity_source == "filtered"))
              + in_flight + dynamics.N_U * (rate_limited + (actuators.time_constant_s > 0)))
    dimension = 2 * dynamics.N_X + in_flight + memory
    periods = spec.samples + max(1, spec.samples // 10) + 2 * dimension + refine
    n = len(spec.controllers)
    return {"samples": float(n * periods * control_steps), "check_states": float(n * spec.check_states * run),
            "basin.points_per_axis": float(n * spec.basin.points_per_axis ** 2 * run)}


def held_bytes(spec: RoaSpec) -> float:
    """The bytes run_roa holds at once, at most: the check's runs (a loop state and the kernel's per-run state
    of some 80 numbers each) with V at every sample, or a batch of shell samples and their images."""
    from .certify import BATCH

    samples = spec.duration_s / spec.record_interval_s + 2
    return 8.0 * max(spec.check_states * (samples + 80), BATCH * 2 * 80)


def work_units(spec: RoaSpec) -> int:
    """What a progress bar counts: every controller's shell samples, checked states and map points."""
    return (spec.samples + spec.check_states + spec.basin.points_per_axis ** 2) * len(spec.controllers)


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
            lines.append(f"{r.controller}: no region: x_e is unstable on the loop sampled at {r.period * 1e3:g} ms, "
                         f"rig {r.rig} (spectral radius {r.candidate.spectral_radius:.4g} >= 1), so no Lyapunov "
                         f"function exists")
            continue
        level, check = r.level, r.check
        lines.append(
            f"{r.controller}: rho* = {r.rho:.4g} ({r.candidate.source} P, {len(r.state_names)} states, rig {r.rig}), "
            f"the slice from rest "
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
            "controller": r.controller, "rig": r.rig, "region": region, "candidate": r.candidate.source,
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
            "map_points": int(r.basin.status.size), "map_stabilised": int(np.sum(r.basin.status == sim.STABILISED)),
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
