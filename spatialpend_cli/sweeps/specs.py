"""Spec fields every sweep shares, and the bisection's bracket.

A sweep spec (``configs/sweeps/*.yaml``) is data: the base config, the controllers, the values
swept, seeds per value, the bisection bracket and tolerance. Each kind's spec class (in its own
module) derives from :class:`SweepSpec` or :class:`BisectingSweepSpec` and adds a ``kind``
literal and its own fields.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from ..config import ControllerName, Section
from ..model import paper
from ..sim.outcome import STABILISED, STATUSES, UNSETTLED

Axis = Literal["alpha", "beta"]
RunStatus = Literal[STATUSES]
PositiveFloat = Annotated[float, Field(gt=0)]
MIN_RELATIVE_TOLERANCE = 1e-9   # of a bisection's bracket: some 30 rounds of halving, far below any noise


class SpecModel(Section):
    """Spec models share the config sections' checks: unknown keys refused, floats finite and sane."""


class BisectionSpec(SpecModel):
    """Bracket [low, high] (low assumed recoverable) and tolerance of a bisection, in the axis' unit."""

    low: float = 0.0
    high: PositiveFloat
    tolerance: PositiveFloat
    points_per_round: Annotated[int, Field(ge=1)] = 4

    @model_validator(mode="after")
    def _bracket_wider_than_tolerance(self) -> "BisectionSpec":
        if not self.low < self.high:
            raise ValueError(f"low ({self.low:g}) must be below high ({self.high:g})")
        if not self.high - self.low > self.tolerance:
            raise ValueError(f"bracket [{self.low}, {self.high}] must be wider than tolerance {self.tolerance}")
        if self.tolerance < MIN_RELATIVE_TOLERANCE * (self.high - self.low):
            raise ValueError(f"tolerance {self.tolerance:g} is below {MIN_RELATIVE_TOLERANCE:g} of the bracket "
                             f"[{self.low:g}, {self.high:g}]: finer than its floating-point values mean")
        return self


class SweepSpec(SpecModel):
    """Fields every sweep has."""

    base_config: str = "../default.yaml"        # relative to the spec file
    config_overrides: list[str] = []             # --set style, applied to the base config before the user's --set
    controllers: list[ControllerName] = list(paper.COMPARED)     # the paper's experiments compare them
    duration_s: PositiveFloat = 1.0
    seeds_per_value: Annotated[int, Field(ge=1)] = 1
    seed: Annotated[int, Field(ge=0)] = 0
    chunk_size: Annotated[int, Field(ge=1)] = 64
    series_step_s: PositiveFloat = 2e-3             # sampling of the recorded time series in the CSVs
    mixed_batches: bool = False                     # one chunk may hold runs of different controllers / rigs


class BisectingSweepSpec(SweepSpec):
    """A sweep that looks for the largest recoverable value under one or more criteria."""

    bisection: BisectionSpec
    # Criterion name -> run statuses that count as recovered. "stabilised" is the paper's reading
    # (back within the settle tolerance by the end of the run); "survived" only asks that the
    # pendulum neither fell nor drove the mechanism out of its workspace during the run.
    criteria: Annotated[dict[str, list[RunStatus]], Field(min_length=1)] = {
        "stabilised": [STABILISED], "survived": [STABILISED, UNSETTLED]}

    @property
    def primary_criterion(self) -> str:
        return next(iter(self.criteria))

