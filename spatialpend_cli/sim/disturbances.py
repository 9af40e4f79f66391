"""The disturbances of a batch of runs (section 4): initial tilt, impulse windows, held noise.

`Disturbances` holds them per run (SI), `disturbances_from_configs` reads them from each config's
`disturbance` section, `impulse_force` spreads an impulse over the steps it overlaps, and
`NoiseStreams` draws each run's actuator and measurement noise from its own seeded Generators,
held per control period (the numbers both simulation engines see).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from spatialpend_cli.model import dynamics
from spatialpend_cli.sim.excitation import excitation_signal

DISTURBANCE_NAMES = ("noise_tau2", "noise_f5", "impulse_alpha", "impulse_beta")  # N m, N, N m, N m
NOISE_CHUNK = 256                  # control periods drawn per Generator call (keeps draws off the hot loop)

_I_ALPHA, _I_BETA = (dynamics.STATE_NAMES.index(n) for n in ("alpha", "beta"))


@dataclass(frozen=True)
class Disturbances:
    """Per-run disturbances (SI), one row per run."""

    x0: np.ndarray                 # (n, 8) initial state
    impulse_torque: np.ndarray     # (n, k, 2) torque on [alpha, beta] while impulse window k is open
    impulse_windows: np.ndarray    # (n, k, 2) [start, end) in s; NaN rows (zero torque) pad runs with fewer windows
    actuator_band: np.ndarray      # (n, 2) noise band on [tau2, f5]: half-width (uniform) or sigma
    gaussian: np.ndarray           # (n,) bool: Gaussian actuator noise instead of uniform
    measurement_std: np.ndarray    # (n, 4) std of the noise on y = [theta2, s5, alpha, beta]
    seeds: np.ndarray              # (n,) int
    excitation: np.ndarray         # (n, periods, 2) identification signal added to the actuator noise

    @property
    def n_runs(self) -> int:
        return self.x0.shape[0]


def disturbances_from_configs(configs: Sequence, q_eq: np.ndarray) -> Disturbances:
    """Disturbances from each config's `disturbance` section; the state starts at rest at q_e + tilt.

    Impulse windows per run: the impulse at impulse_start_s and its repeats (impulse_mNm on
    impulse_axis), then the pushes (each with its own alpha and beta torques).
    """
    d = [c.disturbance for c in configs]
    n = len(d)
    x0 = np.tile(dynamics.equilibrium_state(q_eq), (n, 1))
    x0[:, _I_ALPHA] += np.deg2rad([e.alpha0_deg for e in d])
    x0[:, _I_BETA] += np.deg2rad([e.beta0_deg for e in d])
    starts = [(e.impulse_start_s, *e.impulse_repeat_starts_s, *(p.start_s for p in e.pushes)) for e in d]
    windows = np.full((n, max(map(len, starts)), 2), np.nan)
    torque = np.zeros(windows.shape)
    for i, (e, s) in enumerate(zip(d, starts)):
        windows[i, : len(s), 0] = s
        windows[i, : len(s), 1] = np.asarray(s) + e.impulse_duration_s
        n_impulses = len(s) - len(e.pushes)
        torque[i, :n_impulses, 0 if e.impulse_axis == "alpha" else 1] = e.impulse_mNm * 1e-3
        torque[i, n_impulses : len(s)] = np.reshape([(p.alpha_mNm, p.beta_mNm) for p in e.pushes], (-1, 2)) * 1e-3
    periods = [round(c.simulation.duration_s / c.simulation.control_period_s) + 1 for c in configs]
    signals = [excitation_signal(e.excitation, c.simulation.control_period_s, p)
               for e, c, p in zip(d, configs, periods)]
    excitation = np.zeros((n, max(periods) if any(e.excitation.active for e in d) else 0, 2))
    for i, signal in enumerate(signals):
        excitation[i, : min(signal.shape[0], excitation.shape[1])] = signal[: excitation.shape[1]]
    angle_std = np.deg2rad([e.measurement_noise_angle_deg for e in d])
    s5_std = np.array([e.measurement_noise_s5_mm * 1e-3 for e in d])
    return Disturbances(
        x0=x0, impulse_torque=torque, impulse_windows=windows,
        actuator_band=np.array([[e.noise_tau2_Nm, e.noise_f5_N] for e in d]),
        gaussian=np.array([e.noise_distribution == "gaussian" for e in d]),
        measurement_std=np.column_stack([angle_std, s5_std, angle_std, angle_std]),
        seeds=np.array([e.seed for e in d]), excitation=excitation)


def impulse_force(windows: np.ndarray, torque: np.ndarray, t: float, dt: float) -> np.ndarray:
    """Generalised force (n, 2) on [alpha, beta] over the step [t, t + dt): each window's torque
    (n, k, 2) times its open fraction, summed over the windows.

    The fraction is the overlap of the step with a window divided by dt, so the angular impulse
    is exact; fractions within 1e-9 of 0 or 1 are snapped (round-off of k dt).
    """
    overlap = np.minimum(windows[..., 1], t + dt) - np.maximum(windows[..., 0], t)
    fraction = np.clip(np.nan_to_num(overlap), 0.0, None) / dt
    fraction = np.where(fraction < 1e-9, 0.0, np.where(np.abs(fraction - 1.0) < 1e-9, 1.0, fraction))
    return np.einsum("nk,nkc->nc", fraction, torque)


class NoiseStreams:
    """Held actuator and measurement noise per control period, from per-run seeded Generators.

    Each run owns two Generators spawned from SeedSequence(seed) (actuator, measurement), made at its
    first draw, and draws NOISE_CHUNK periods at a time, so its noise sequence depends only on its own
    seed. Actuator noise: uniform in +-band (NOTES item 9) or Gaussian with sigma = band.
    """

    def __init__(self, dist: Disturbances):
        self.dist = dist
        n = dist.n_runs
        self.actuator_on = bool(np.any(dist.actuator_band > 0)) or dist.excitation.shape[1] > 0
        self.measurement_on = bool(np.any(dist.measurement_std > 0))
        self.seeds = np.array(dist.seeds, dtype=object)
        self._rngs: list[tuple[np.random.Generator, np.random.Generator] | None] = [None] * n   # made on first draw
        self.chunk = np.full(n, -1)                 # the chunk of periods each run holds
        # a stream that is off holds no chunk: its noise is zero (a quiet batch of many runs allocates nothing)
        self.actuator = np.zeros((n, NOISE_CHUNK if self.actuator_on else 1, dynamics.N_U))
        self.measurement = np.zeros((n, NOISE_CHUNK if self.measurement_on else 1, dynamics.N_Q))

    def restart(self, row: int, seed: int) -> None:
        """Run `row` from its first period again with streams from SeedSequence(seed) (a new episode)."""
        self.seeds[row], self._rngs[row], self.chunk[row] = int(seed), None, -1

    def _refill(self, rows: np.ndarray, chunks: np.ndarray) -> None:
        for i, chunk in zip(rows, chunks):          # a run's chunks are drawn in order, one at a time
            if self._rngs[i] is None:
                self._rngs[i] = tuple(np.random.default_rng(s) for s in np.random.SeedSequence(int(self.seeds[i])).spawn(2))
            actuator_rng, measurement_rng = self._rngs[i]
            if self.actuator_on:
                shape = (NOISE_CHUNK, dynamics.N_U)
                draw = actuator_rng.standard_normal(shape) if self.dist.gaussian[i] else actuator_rng.uniform(-1.0, 1.0, shape)
                self.actuator[i] = draw * self.dist.actuator_band[i]
                self._add_excitation(i, chunk)
            if self.measurement_on:
                self.measurement[i] = (measurement_rng.standard_normal((NOISE_CHUNK, dynamics.N_Q))
                                       * self.dist.measurement_std[i])
            self.chunk[i] = chunk

    def _add_excitation(self, i: int, chunk: int) -> None:
        signal = self.dist.excitation[i, chunk * NOISE_CHUNK: (chunk + 1) * NOISE_CHUNK]
        self.actuator[i, : signal.shape[0]] += signal

    def at(self, rows: np.ndarray, periods: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(actuator (m, 2), measurement (m, 4)) noise of runs `rows`, each held over its control period `periods`."""
        if not (self.actuator_on or self.measurement_on):
            return np.zeros((len(rows), dynamics.N_U)), np.zeros((len(rows), dynamics.N_Q))
        chunks = periods // NOISE_CHUNK
        stale = chunks != self.chunk[rows]
        if stale.any():
            self._refill(rows[stale], chunks[stale])
        slot = periods % NOISE_CHUNK
        return (self.actuator[rows, slot] if self.actuator_on else np.zeros((len(rows), dynamics.N_U)),
                self.measurement[rows, slot] if self.measurement_on else np.zeros((len(rows), dynamics.N_Q)))

    def period(self, p: int) -> tuple[np.ndarray, np.ndarray]:
        """(actuator (n, 2), measurement (n, 4)) noise held over control period p, for all runs."""
        n = self.dist.n_runs
        return self.at(np.arange(n), np.full(n, p))


def quiet_disturbances(x0: np.ndarray) -> Disturbances:
    """Runs from the states x0 (n, 8) with no impulse and no noise."""
    n = x0.shape[0]
    return Disturbances(x0=np.asarray(x0, dtype=float), impulse_torque=np.zeros((n, 1, 2)),
                        impulse_windows=np.full((n, 1, 2), np.nan), actuator_band=np.zeros((n, dynamics.N_U)),
                        gaussian=np.zeros(n, dtype=bool), measurement_std=np.zeros((n, dynamics.N_Q)),
                        seeds=np.zeros(n, dtype=int), excitation=np.zeros((n, 0, dynamics.N_U)))
