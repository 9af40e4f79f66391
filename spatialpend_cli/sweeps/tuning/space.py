"""The search space of `spatialpend tune`: which numbers of a controller's config it searches, over which range.

A parameter is a real number of one of the controller's config sections, named by its key, ``section.key``,
with ``[i]`` for entry i of a list key (``lqr.input_weight_scales[0]``, ``sosmc.Q1[1]``). The default space
is the controller's registry entry's (control.ControllerSpec.tunables: the built-ins' in control/); a space
file (``tune --space FILE``) replaces it with its own, a mapping of parameter names to ranges:

    lqr.input_weight_scales[0]: {low: 0.3, high: 30, log: true}
    lqr.state_weight_scales[2]: {low: 0.5, high: 2}          # log: false unless given

Every name must be a real-valued key (or list entry) of a tuned controller's sections, every range finite
with low < high (low > 0 on a log scale), and the config must hold at both ends of it (the key's own
range): anything else is a ConfigError naming the parameter, before any trial runs.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ...config import Config, ConfigError, describe_validation_error, merged_config, with_sections
from ...config.safe_yaml import excerpt, read_yaml_file
from ...control import ControllerSpec, Tunable
from ..specs import SpecModel

NAME = re.compile(r"^(?P<section>[A-Za-z_]\w*)\.(?P<key>[A-Za-z_]\w*)(?:\[(?P<index>\d+)\])?$")


class RangeEntry(SpecModel):
    """One parameter of a space file: its range (finite, within the sections' magnitude) and scale."""

    low: float
    high: float
    log: bool = False


def split_name(name: str) -> tuple[str, str, int | None]:
    """(section, key, index or None) of a parameter name; ValueError if it is not ``section.key[i]``."""
    found = NAME.match(str(name))
    if found is None:
        raise ValueError("a parameter is named section.key, or section.key[i] for entry i of a list")
    index = found.group("index")
    return found.group("section"), found.group("key"), None if index is None else int(index)


def value_of(cfg: Config, name: str) -> float:
    """The parameter's value in `cfg` (ValueError if the config has no such real number)."""
    section, key, index = split_name(name)
    model = getattr(cfg, section, None)
    if model is None or key not in type(model).model_fields:
        raise ValueError("no such key")
    value = getattr(model, key)
    if index is not None:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{section}.{key} is not a list")
        if index >= len(value):
            raise ValueError(f"{section}.{key} has {len(value)} entries")
        value = value[index]
    if isinstance(value, bool) or not isinstance(value, float):
        raise ValueError("not a real-valued key")
    return value


def with_values(cfg: Config, values: Mapping[str, float], source: str) -> Config:
    """`cfg` with each parameter set to its value, validated (ConfigError naming `source` if it does not hold)."""
    update: dict[str, dict[str, Any]] = {}
    for name, value in values.items():
        section, key, index = split_name(name)
        keys = update.setdefault(section, {})
        if index is None:
            keys[key] = float(value)
        else:
            entries = list(keys.get(key, getattr(getattr(cfg, section), key)))
            entries[index] = float(value)
            keys[key] = entries
    return with_sections(cfg, update, source)


def with_controller_sections(cfg: Config, controllers: Sequence[ControllerSpec], source: str) -> Config:
    """`cfg` holding every section of the tuned controllers: a config has an outside controller's section
    only when it runs it (its defaults are added here), and a trial sets values in it."""
    missing = {name: {} for c in controllers for name in c.sections if getattr(cfg, name, None) is None}
    return merged_config(cfg, missing, source) if missing else cfg


def check_space(space: Sequence[Tunable], cfg: Config, controller: ControllerSpec, source: str) -> tuple[Tunable, ...]:
    """The space as given, checked against the controller's sections and the config (module docstring)."""
    if not space:
        raise ConfigError(f"{source}: no parameter to tune for {controller.name} (its registry entry declares no "
                          "tunables: give a --space file)")
    for tunable in space:
        name = tunable.name
        try:
            section, _, _ = split_name(name)
            if section not in controller.sections:
                raise ValueError(f"not in {controller.name}'s sections ({', '.join(controller.sections) or 'none'})")
            value_of(cfg, name)
        except ValueError as exc:
            raise ConfigError(f"{source}: {excerpt(name)}: unknown parameter ({exc})") from None
        low, high = tunable.low, tunable.high
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (low, high)):
            raise ConfigError(f"{source}: {name}: low and high must be finite numbers (got {excerpt(low)}, {excerpt(high)})")
        if not low < high:
            raise ConfigError(f"{source}: {name}: the range [{low:g}, {high:g}] is empty or inverted (need low < high)")
        if tunable.log and low <= 0:
            raise ConfigError(f"{source}: {name}: a log-scaled range needs low > 0 (got {low:g})")
        for end in (low, high):
            try:
                with_values(cfg, {name: end}, f"{source}: {name} = {end:g}")
            except ConfigError as exc:
                raise ConfigError(f"{exc} (the range must hold as a config value at both ends)") from None
    names = [t.name for t in space]
    if len(set(names)) < len(names):
        raise ConfigError(f"{source}: a parameter is named twice")
    return tuple(Tunable(t.name, float(t.low), float(t.high), bool(t.log)) for t in space)


def read_space_file(path: Path, controllers: Sequence[ControllerSpec], cfg: Config) -> dict[str, tuple[Tunable, ...]]:
    """Each tuned controller's space from a space file (module docstring): the parameters of its sections; a
    controller the file names no parameter of keeps its registry space. ConfigError (one line) if malformed."""
    shown = f"--space {path}"
    data = read_yaml_file(Path(path), shown, "search space")
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{shown}: expected a mapping of parameter names to {{low, high, log}} ranges "
                          f"(got {excerpt(data) if data is not None else 'an empty file'})")
    spaces: dict[str, list[Tunable]] = {}
    for name, entry in data.items():
        owner = next((c for c in controllers if str(name).split(".", 1)[0] in c.sections), None)
        if owner is None:
            tuned = ", ".join(f"{c.name} ({', '.join(c.sections) or 'no sections'})" for c in controllers)
            raise ConfigError(f"{shown}: {excerpt(name)}: unknown parameter (not in the sections of {tuned})")
        if not isinstance(entry, dict):
            raise ConfigError(f"{shown}: {name}: expected {{low: ..., high: ..., log: true|false}} (got {excerpt(entry)})")
        try:
            checked = RangeEntry.model_validate(entry)
        except ValidationError as exc:
            raise ConfigError(f"{shown}: {name}.{describe_validation_error(exc, missing_hint='')}") from None
        spaces.setdefault(owner.name, []).append(Tunable(str(name), checked.low, checked.high, checked.log))
    return {c.name: check_space(spaces.get(c.name, c.tunables), cfg, c, shown if c.name in spaces else
                                f"{c.name}'s tunables") for c in controllers}


def default_values(space: Sequence[Tunable], cfg: Config) -> dict[str, float]:
    """The configured design's value of every parameter (the study's first trial)."""
    return {t.name: value_of(cfg, t.name) for t in space}


def space_records(space: Sequence[Tunable]) -> dict[str, dict[str, Any]]:
    """The space as a space file writes it (name -> {low, high, log})."""
    return {t.name: {"low": t.low, "high": t.high, "log": t.log} for t in space}
