"""Excitation signals for identification experiments (`disturbance.excitation`; `spatialpend excitation`).

The pendulum cannot be logged open loop for long, so the signal is added to the command of a
stabilising controller (closed-loop identification). It is held per control period and enters
through the same per-run stream as the actuator noise (disturbances.NoiseStreams), so both
engines see identical values: it adds to the effort on the plant after the command's delay,
saturation and lag, like a disturbance injected at the actuator. Kinds (amplitudes are peaks):

- prbs: a random binary sequence, +-amplitude, each level held 1 / (2 f_high) (whole periods);
  its power is flat up to about f_high;
- chirp: a linear sweep from f_low to f_high over the excitation's duration (f5 a quarter period
  behind tau2, so the two inputs are not proportional);
- multisine: 24 log-spaced lines in [f_low, f_high] with Schroeder phases (low crest factor),
  scaled to the peak, tau2 and f5 with their own random phase offsets.

Each channel's signal is independent of the other's amplitude, and depends only on the seed.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import model_validator

from .config.base import Ranged, RangedTuple, Section, Seed

KINDS = ("none", "prbs", "chirp", "multisine")
MULTISINE_LINES = 24
COLUMNS = ("t_s", "tau2_Nm", "f5_N")


class ExcitationConfig(Section):
    """`disturbance.excitation`: a signal added to the command (kind none: off)."""

    kind: Literal[KINDS]
    tau2_Nm: Ranged(0, 10, "peak amplitude on tau2")
    f5_N: Ranged(0, 100, "peak amplitude on f5")
    band_hz: RangedTuple(0, 1e5, "[f_low, f_high]", above=True)
    start_s: Ranged(0, 1e6, "when it starts")
    duration_s: Ranged(0, 1e6, "how long it plays; null: to the end of the run", above=True, optional=True)
    seed: Seed

    @model_validator(mode="after")
    def _band(self) -> "ExcitationConfig":
        low, high = self.band_hz
        if not 0 < low < high:
            raise ValueError(f"band_hz [{low}, {high}] must satisfy 0 < low < high")
        return self

    @property
    def active(self) -> bool:
        return self.kind != "none" and (self.tau2_Nm > 0 or self.f5_N > 0)


def excitation_signal(excitation: ExcitationConfig, period_s: float, n_periods: int) -> np.ndarray:
    """(n_periods, 2) signal on [tau2, f5] (N m, N) held over each control period of period_s.

    Zero outside [start_s, start_s + duration_s). ValueError if f_high is above the Nyquist
    frequency 1 / (2 period_s).
    """
    out = np.zeros((n_periods, 2))
    if not excitation.active:
        return out
    low, high = excitation.band_hz
    nyquist = 0.5 / period_s
    if high > nyquist:
        raise ValueError(f"disturbance.excitation.band_hz: f_high {high:g} Hz is above the Nyquist frequency "
                         f"{nyquist:g} Hz of the control period {period_s:g} s")
    t = np.arange(n_periods) * period_s
    end = np.inf if excitation.duration_s is None else excitation.start_s + excitation.duration_s
    on = (t >= excitation.start_s - 1e-12) & (t < end - 1e-12)
    tt = t[on] - excitation.start_s
    span = (excitation.duration_s if excitation.duration_s is not None else n_periods * period_s - excitation.start_s)
    rng = np.random.default_rng(excitation.seed)
    if excitation.kind == "prbs":
        hold = max(1, int(round(0.5 / high / period_s)))
        levels = rng.choice([-1.0, 1.0], size=(-(-tt.size // hold), 2))
        unit = np.repeat(levels, hold, axis=0)[: tt.size]
    elif excitation.kind == "chirp":
        rate = (high - low) / max(span, period_s)
        phase = 2 * np.pi * (low * tt + 0.5 * rate * tt**2)
        unit = np.column_stack([np.sin(phase), np.cos(phase)])
    else:
        freqs = np.geomspace(low, high, MULTISINE_LINES)
        k = np.arange(1, MULTISINE_LINES + 1)
        schroeder = -np.pi * k * (k - 1) / MULTISINE_LINES
        unit = np.empty((tt.size, 2))
        for channel in range(2):
            phases = schroeder + rng.uniform(0, 2 * np.pi)
            wave = np.sin(2 * np.pi * np.outer(tt, freqs) + phases).sum(axis=1)
            unit[:, channel] = wave / max(np.max(np.abs(wave)), 1e-300)
    out[on] = unit * np.array([excitation.tau2_Nm, excitation.f5_N])
    return out
