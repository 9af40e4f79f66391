"""Config sections a batch's runs may differ in beyond the disturbance: pushes and the plant mismatch.

config.Config includes them (``disturbance.pushes``, ``plant_mismatch``); they live here to keep
config.py short.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .config_base import NonNegativeFloat, Section


class PushConfig(Section):
    """One push: a torque pulse on the pendulum joints starting at start_s (signed torques)."""

    start_s: NonNegativeFloat
    alpha_mNm: float
    beta_mNm: float


MISMATCH_PARAMETERS = ("pendulum_mass", "pendulum_com_distance", "Ipx", "Ipy", "Ipz", "m2", "m3", "m4", "m5",
                       "I2z", "I3z", "I4z", "L2", "L3", "L4")   # dynamics.PARAMETER_NAMES a run's plant may scale


class PlantMismatchConfig(Section):
    """The plant a run integrates: factors in (0, 10] on the model's parameters (`plant`, `mechanism`),
    keyed by name (MISMATCH_PARAMETERS). Controllers are designed on the model. Empty: no mismatch."""

    factors: dict[Literal[MISMATCH_PARAMETERS], Annotated[float, Field(gt=0, le=10)]]
