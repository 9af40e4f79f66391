"""The base every config section shares (Section) and the field types and checks several sections use.

A section refuses unknown keys and non-finite numbers, and every number stays within MAX_MAGNITUDE.
The config's sections are built on it (config/sections.py), and so are the controllers' own sections
(control/: the built-ins', and a controller's from outside, its `config_section`), the sweep specs
and the region-of-attraction spec; it imports nothing of the package, so every layer may use it.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import UnionType
from typing import Annotated, Any, Union, get_args, get_origin

import annotated_types
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
Pair = tuple[float, float]


def _ordered_range(value: Pair) -> Pair:
    low, high = value
    if not low < high:
        raise ValueError(f"range [{low}, {high}] is empty or inverted (need low < high)")
    return value


def _bounded(low: float, high: float, above: bool, number: type) -> Any:
    return Annotated[number, Field(gt=low) if above else Field(ge=low), Field(le=high)]


def interval_text(low: float, high: float, above: bool = False) -> str:
    """How a key's range reads in its description and in docs/configuration.md: [low, high] or (low, high]."""
    return f"{'(' if above else '['}{low:g}, {high:g}]"


def Ranged(low: float, high: float, description: str, *, above: bool = False, optional: bool = False,
           number: type = float) -> Any:
    """A key's type: a number of the key's unit in [low, high] (``above``: low itself excluded), or null
    too where ``optional``; the range a real rig could have, checked when the config is read and stated
    at the end of the key's description (docs/configuration.md lists them)."""
    kind = _bounded(low, high, above, number)
    kind = kind | None if optional else kind
    return Annotated[kind, Field(description=f"{description} {interval_text(low, high, above)}")]


def number_range(annotation: Any, metadata: Sequence = ()) -> tuple[float | None, float | None, bool] | None:
    """(low, high, above) of a number type as Ranged makes it (bounds in its Annotated metadata, maybe within an
    Optional; a field's own ``metadata`` first), None if it is not a number; a bound it lacks is None."""
    if get_origin(annotation) is Annotated:
        base, *inner = get_args(annotation)
        return number_range(base, [*metadata, *inner])
    if get_origin(annotation) in (Union, UnionType):
        found = [r for a in get_args(annotation) if a is not type(None) and (r := number_range(a, metadata))]
        return found[0] if found else None
    if annotation not in (int, float):
        return None
    low = high = None
    above = False
    for item in metadata:
        for constraint in getattr(item, "metadata", [item]):       # a FieldInfo holds its constraints
            if isinstance(constraint, annotated_types.Ge):
                low = constraint.ge
            elif isinstance(constraint, annotated_types.Gt):
                low, above = constraint.gt, True
            elif isinstance(constraint, annotated_types.Le):
                high = constraint.le
    return low, high, above


def RangedTuple(low: float, high: float, description: str, *, above: bool = False, length: int | None = 2) -> Any:
    """A key's type: ``length`` numbers (None: any number of them), each in [low, high] (``above``: low
    excluded), described as Ranged's."""
    each = _bounded(low, high, above, float)
    kind = tuple[each, ...] if length is None else tuple[(each,) * length]
    return Annotated[kind, Field(description=f"{description}; each in {interval_text(low, high, above)}")]


# Seeds are not physical: any non-negative integer numpy's SeedSequence takes (a range would mean nothing).
Seed = Annotated[int, Field(ge=0, description="seed of numpy's SeedSequence: any non-negative integer")]


# No value of this system means anything beyond this magnitude in any key's unit (a 1e9 m link, a
# 1e9 N m impulse); refusing larger ones keeps every product in the dynamics far from overflow.
MAX_MAGNITUDE = 1e9


def _within_magnitude(value: Any) -> None:
    numbers = value if isinstance(value, (tuple, list)) else (value,)
    if any(isinstance(v, float) and abs(v) > MAX_MAGNITUDE for v in numbers):
        raise ValueError(f"must be within +-{MAX_MAGNITUDE:.0e} (larger values mean nothing for this system)")


def _is_numeric(annotation: Any) -> bool:
    """Whether a field's type is or holds a number (int or float, maybe within a tuple, union or Annotated)."""
    if annotation in (int, float):
        return True
    return any(_is_numeric(arg) for arg in get_args(annotation) if not isinstance(arg, (str, bool)))


def _holds_boolean(value: Any) -> bool:
    return isinstance(value, bool) or (isinstance(value, (list, tuple)) and any(isinstance(v, bool) for v in value))


class Section(BaseModel):
    """Base of every config section: unknown keys refused, every float finite (no nan, no inf) and
    within +-MAX_MAGNITUDE, no boolean taken for a number. New sections inherit all four."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_boolean_numbers(cls, value: Any, info: ValidationInfo) -> Any:
        # pydantic reads true as 1 for a number; YAML's true is never meant as one
        if _holds_boolean(value) and _is_numeric(cls.model_fields[info.field_name].annotation):
            raise ValueError("expected a number, not a boolean")
        return value

    @field_validator("*", mode="after")
    @classmethod
    def _sane_values(cls, value: Any, info: ValidationInfo) -> Any:
        _within_magnitude(value)
        # Every key named *_range_* or *_bounds_* is an interval [low, high].
        if info.field_name.endswith(("_range_mm", "_range_deg", "_bounds_mm")):
            return _ordered_range(value)
        return value


# Input grids (Figures 3, 4 and eq 5) hold a few float64 maps per point: refused beyond this many
# points (the paper's 1 deg x 1 mm grid has 216 360; 0.1 deg x 0.3 mm would be 7.2e6).
MAX_GRID_POINTS = 4_000_000


def _check_step(name: str, step: float, value_range: Pair) -> None:
    # a step wider than its range would leave an empty input grid
    if step > value_range[1] - value_range[0]:
        raise ValueError(f"{name} ({step:g}) is wider than its range [{value_range[0]:g}, {value_range[1]:g}]")


def check_input_grid(theta2_name: str, theta2_step: float, theta2_range: Pair, s5_name: str, s5_step: float,
                     s5_range: Pair) -> None:
    """An input grid over (theta2, s5): each step within its range, and at most MAX_GRID_POINTS points.
    The names are the step keys as the messages give them (s5's last part only in the joint one)."""
    _check_step(theta2_name, theta2_step, theta2_range)
    _check_step(s5_name, s5_step, s5_range)
    points = ((theta2_range[1] - theta2_range[0]) / theta2_step + 1) * ((s5_range[1] - s5_range[0]) / s5_step + 1)
    if points > MAX_GRID_POINTS:
        raise ValueError(f"{theta2_name} and {s5_name.rsplit('.', 1)[-1]} give an input grid of {points:.3g} points; "
                         f"at most {MAX_GRID_POINTS:.0e} are allowed (coarsen the steps)")
