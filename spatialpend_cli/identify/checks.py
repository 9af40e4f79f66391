"""What identify checks around its fits (docs/identify.md, "What a fit needs"): refusals of logs and
fits it cannot trust, and the flags of a fit whose numbers are not to be taken at face value.

Refused (IdentificationError, one line, nothing written):
- a force of the wrong size: the logged force against the one the --config plant needs for the
  logged motion (the regressor's actuator rows at the --config values, least squares): a factor
  beyond FORCE_SCALE_LIMIT is a unit (mN for N gives 1000) or a wrong column, not a plant;
- a fit outside physical bounds: a value beyond its config key's range (config/sections.py), or a
  mass, inertia or centre of mass more than FIT_FACTOR_LIMIT from its --config value.

Flagged (the fit is written, its first line and summary.json say why, the command exits 1):
- too little excitation: on quantised logs (the encoders' step, found in the logged values) a
  pendulum angle that moves less than MIN_MOTION_COUNTS encoder steps RMS;
- residuals the model does not explain: an angle's output-error residual above
  MAX_RESIDUAL_OF_QUANTISATION times the quantisation's own (step / sqrt(12));
- a fit on quantised logs that rests on fewer than MIN_FITTED_SEGMENTS output-error segments;
- a fit that did not converge within its budget, or a regressor fit alone on quantised logs.
"""
from __future__ import annotations

import math

import numpy as np

from ..model import dynamics, regressor
from . import IdentificationError
from .keys import config_key, key_range

FORCE_SCALE_LIMIT = 5.0
"""Logged force / the force the --config plant needs: 1.04 (tau2) and 1.09 (f5) on the shipped experiment,
0.96 to 1.09 on its multisine, unexcited, faster and 500 Hz variants; 1000 with f5 in mN."""
FORCE_FLOOR = 1e-6             # N, N m RMS: a motion that needs less says nothing of the logged force's size
FIT_FACTOR_LIMIT = 10.0
MIN_MOTION_COUNTS = 5.0
"""Encoder steps RMS a pendulum angle must move (measured, 4096-count encoders, 20 s logs): the shipped PRBS
moves alpha 7.6 and beta 9.0 and its fits lie within two standard errors; PRBS levels held 40 ms, 5.4 and 7.0;
the documented multisine at the same peaks 2.6 and 3.3, its pendulum mass and centre of mass 5-20 % off (up
to 4 of its standard errors, consistently high); with no excitation 1.3 and 1.8."""
MAX_RESIDUAL_OF_QUANTISATION = 2.0
"""An angle's residual over its quantisation's (step / sqrt(12)): 0.97 to 1.02 on every fit of the shipped
experiment and its variants at 1 kHz; 2.7 to 4 on theta2 with the same experiment logged at 500 Hz (each row's
force the first of its two control periods')."""
MIN_FITTED_SEGMENTS = 12
"""Output-error segments a fit on quantised logs needs for its standard errors (the default --refine-s 6 in
segments of 0.5 s): with 12, 8 seeds of the shipped experiment lay within 2.04 standard errors of the truth;
with 8 (--refine-s 4) one of 7 logs was 4.5 away, with 4 one of 7 was 3.3 away."""
FORCE_COLUMNS = ("tau2_applied_Nm", "f5_applied_N")
INERTIAL = ("m2", "m3", "m4", "m5", "I2z", "I3z", "I4z", "pendulum_mass", "pendulum_com_distance", "Ipx", "Ipy", "Ipz")
ANGLES = (0, 2, 3)          # theta2, alpha, beta in dynamics.OUTPUT_NAMES
PENDULUM = (2, 3)


def check_force_scale(Y: np.ndarray, rhs: np.ndarray, params) -> list[float]:
    """The factor from the force the plant `params` needs for the logged motion (Y at its standard
    parameters) to the logged force, per actuator; IdentificationError naming the column beyond the limit."""
    needed = np.einsum("nij,j->ni", Y[:, :2], regressor.standard_parameters(regressor.physical_values(params)))
    logged = rhs[:, :2]
    factors = [float(np.sum(needed[:, j] * logged[:, j]) / max(np.sum(needed[:, j] ** 2), 1e-300)) for j in range(2)]
    for j, (column, factor, unit) in enumerate(zip(FORCE_COLUMNS, factors, ("mN m for N m", "mN for N"))):
        if np.sqrt(np.mean(needed[:, j] ** 2)) < FORCE_FLOOR:
            continue                       # a log at rest says nothing of the force's size
        if not 1 / FORCE_SCALE_LIMIT <= factor <= FORCE_SCALE_LIMIT:
            raise IdentificationError(
                f"{column}: the logged force is {factor:.3g} times the one the --config plant needs for the logged "
                f"motion (more than {FORCE_SCALE_LIMIT:g} times off): a unit ({unit} gives 1000), a wrong or missing "
                "column, or a --config far from the rig")
    return factors


def encoder_steps(logs) -> list[float | None]:
    """The quantisation step of each measured coordinate (rad, m) where every log's values lie on one
    grid of it (encoders), else None (an exact or analogue measurement)."""
    steps = []
    for j in range(dynamics.N_Q):
        found = [_grid_step(log.q[:, j]) for log in logs]
        same = None not in found and max(found) <= min(found) * (1 + 1e-6)
        steps.append(found[0] if same else None)
    return steps


def _grid_step(values: np.ndarray) -> float | None:
    """The smallest gap between distinct values where every gap is a whole number of it, else None."""
    gaps = np.diff(np.unique(values))
    if gaps.size < 2:
        return None
    step = float(gaps.min())
    ratio = gaps / step
    return step if np.max(np.abs(ratio - np.round(ratio))) <= 0.02 else None


def excitation_flags(logs, steps: list[float | None]) -> list[str]:
    """Too little motion of a pendulum angle for its quantisation (MIN_MOTION_COUNTS)."""
    flags = []
    for j in PENDULUM:
        if steps[j] is None:
            continue
        q = np.concatenate([log.q[:, j] - log.q[:, j].mean() for log in logs])
        counts = float(np.sqrt(np.mean(q**2)) / steps[j])
        if counts < MIN_MOTION_COUNTS:
            flags.append(f"too little excitation: {dynamics.OUTPUT_NAMES[j]} moved {counts:.2g} encoder steps RMS (at "
                         f"least {MIN_MOTION_COUNTS:g} needed), so the quantisation biases the fit beyond its standard "
                         "errors; log with a stronger excitation (disturbance.excitation)")
    return flags


def residual_flags(rms: list[float] | None, steps: list[float | None]) -> list[str]:
    """Output-error residuals of an angle the quantisation does not explain (MAX_RESIDUAL_OF_QUANTISATION)."""
    flags = []
    for j in ANGLES:
        if rms is None or steps[j] is None:
            continue
        ratio = rms[j] / (steps[j] / math.sqrt(12))
        if ratio > MAX_RESIDUAL_OF_QUANTISATION:
            flags.append(f"the fitted model leaves residuals {ratio:.2g} times the quantisation's on "
                         f"{dynamics.OUTPUT_NAMES[j]}: the log does not match the model (a sample interval longer "
                         "than the control period, a column off, an effect the model lacks)")
    return flags


def segment_flags(fitted_segments: int, segment_s: float, steps: list[float | None]) -> list[str]:
    """Too few output-error segments on a quantised log for its standard errors (MIN_FITTED_SEGMENTS)."""
    if fitted_segments >= MIN_FITTED_SEGMENTS or all(step is None for step in steps):
        return []
    return [f"the output-error fit rests on {fitted_segments} segments of {segment_s:g} s, too few for its standard "
            f"errors on quantised logs (at least {MIN_FITTED_SEGMENTS}: --refine-s {MIN_FITTED_SEGMENTS * segment_s:g} "
            "or more, on a log long enough)"]


def fit_bound_problem(names, values, start) -> str | None:
    """Why the fitted values are physically impossible, or None: the first parameter beyond its config key's
    range, or a mass, inertia or centre of mass more than FIT_FACTOR_LIMIT from its --config value (SI)."""
    from ..schema import interval_text

    for name, value, initial in zip(names, values, start):
        key, factor = config_key(name)
        low, high, above = key_range(name)
        shown = value * factor
        if not np.isfinite(shown) or shown < low or shown > high or (above and shown <= low):
            return f"{key} = {shown:.3g} is outside its range {interval_text(low, high, above)}"
        if name in INERTIAL and initial > 0 and not 1 / FIT_FACTOR_LIMIT <= value / initial <= FIT_FACTOR_LIMIT:
            return (f"{key} = {shown:.3g} is {value / initial:.3g} times its --config value {initial * factor:.3g} "
                    f"(more than {FIT_FACTOR_LIMIT:g} times off)")
    return None


def check_fit_bounds(names, values, start) -> None:
    """IdentificationError naming the parameter whose fitted value is physically impossible, and the likely causes."""
    problem = fit_bound_problem(names, values, start)
    if problem is not None:
        raise IdentificationError(f"{problem}: not a plant; likely a unit off in a column (N, N m, deg, mm), a "
                                  "missing or wrong column, or too little excitation (docs/identify.md)")
