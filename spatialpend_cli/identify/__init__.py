"""Identification of the plant's parameters from logged runs (`spatialpend identify`, docs/identify.md).

The contract: logs in the format of log.py (read and checked there) go into fit.identify with the
base plant and the names of the parameters to fit; out comes an Identification (plain data: the
regressor fit, the output-error fit with standard errors, the held-out scores, and the flags that
say why a fit is not to be trusted) or an IdentificationError (one line) for what cannot be fitted.
checks.py holds what is refused and flagged, keys.py the parameters as config keys, outputs.py the
run folder's files. The excitation a log is made with is a disturbance of the simulator
(disturbance.excitation).

This module holds what the command can be told (the parameters it fits, IdentifyOptions) and loads
no numpy, so the command line's option defaults cost nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

DEFAULT_PARAMETERS = ("m4_kg,m5_kg,pendulum_mass_kg,pendulum_com_distance_mm,friction.s5_viscous_Ns_m,"
                      "friction.s5_coulomb_N,friction.pendulum_viscous_Nms")
"""What `identify --params` fits unless told: config keys, comma-separated."""


class IdentificationError(ValueError):
    """A fit the logs cannot support (unidentifiable or unexcited parameters, a force of the wrong size, a
    physically impossible result); one line."""


@dataclass(frozen=True)
class IdentifyOptions:
    """How identify treats the logs (SI)."""

    cutoff_hz: float = 12.0          # zero-phase low-pass before differentiating
    holdout_fraction: float = 0.2    # last part of each log kept for validation
    segment_s: float = 0.5           # output-error segments (multiple shooting)
    refine_s: float = 6.0            # seconds of training log the output-error fit integrates (0: skip it)
    integration_dt: float | None = None   # RK4 step of the output-error simulation; None: half the log interval
    max_nfev: int = 40               # evaluations of the output-error fit before it continues once (twice this in all)

    def __post_init__(self):
        checks = {"--cutoff-hz": self.cutoff_hz > 0, "--holdout": 0 < self.holdout_fraction < 1,
                  "--segment-s": self.segment_s > 0, "--refine-s": self.refine_s >= 0,
                  "--step-s": self.integration_dt is None or self.integration_dt > 0}
        for option, ok in checks.items():
            if not ok or not all(math.isfinite(v) for v in (self.cutoff_hz, self.holdout_fraction, self.segment_s,
                                                            self.refine_s, self.integration_dt or 1.0)):
                raise ValueError(f"{option}: out of range (cutoff, segment and step > 0, holdout in (0, 1), "
                                 "refine >= 0, all finite)")
