"""Experiment sweeps (the paper's section 4): the registry :data:`SWEEPS` of sweep kinds.

A sweep is spec -> cases -> chunks -> tables -> figures. The contract of a kind is
:class:`sweeps.base.Sweep`; each kind lives in its own module (``impulse``, ``initial_angle``,
``noise``, ``long_hold``, ``length``, ``benchmark``) and is registered by one line below. The engine they share:
``specs`` (fields every spec has), ``cases`` (runs as config updates, seeds), ``chunks`` (the chunk
store and the joblib / Dask executor, resume), ``bisection`` and ``summaries``.

The registry's order is the report's order of the sweep sections and of their headline rows.
The library never prints; progress goes through a ``progress(n_cases_done)`` callback.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..config import (
    DEFAULT_SWEEPS_DIR,
    Config,
    ConfigError,
    describe_validation_error,
    load_config,
    referenced_path,
    shown_path,
    with_overrides,
)
from ..config.safe_yaml import excerpt, read_yaml_file
from ..figures.plots import Plot
from ..output import RunFolder
from . import (
    benchmark,
    control_period,
    delay,
    impulse,
    initial_angle,
    length,
    long_hold,
    noise,
    quantisation,
    rig_hold,
    validate,
)
from .base import Sweep, SweepOutput
from .chunks import BatchFunction, ChunkRunner, check_scheduler
from .specs import SweepSpec
from .summaries import two_round_bisection

SWEEPS: dict[str, Sweep] = {sweep.kind: sweep for sweep in (
    impulse.SWEEP,
    initial_angle.SWEEP,
    noise.SWEEP,
    long_hold.SWEEP,
    length.SWEEP,
    control_period.SWEEP,
    delay.SWEEP,
    quantisation.SWEEP,
    rig_hold.SWEEP,
    validate.SWEEP,
    benchmark.SWEEP,
)}
"""Sweep kind -> its :class:`Sweep` (the CLI's sweep commands and the report's stages follow this order)."""


def parse_spec(data: dict[str, Any]) -> SweepSpec:
    """A spec from its data (``kind`` picks the class); pydantic's ValidationError if invalid."""
    return SWEEPS[data["kind"]].spec.model_validate(data)


def load_spec(path: Path | str, expected_kind: str | None = None) -> SweepSpec:
    """Read and validate a sweep spec YAML. Raises ConfigError with a one-line message."""
    path = Path(path)
    data = read_yaml_file(path, str(path), "sweep spec") or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping of spec keys, got {type(data).__name__}")
    if expected_kind is not None:
        data.setdefault("kind", expected_kind)
        if data["kind"] != expected_kind:
            raise ConfigError(f"{path}: kind: is {excerpt(data['kind'])}, this command runs {expected_kind!r} sweeps")
    if data.get("kind") not in SWEEPS:
        raise ConfigError(f"{path}: kind: one of {', '.join(SWEEPS)} (got {excerpt(data.get('kind'))})")
    try:
        return parse_spec(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {describe_validation_error(exc, missing_hint='')}") from None


def base_config_path(spec_path: Path | str, spec: SweepSpec) -> Path:
    """The spec's base config, relative to the spec file or else to the shipped specs (config.referenced_path)."""
    return referenced_path(spec_path, spec.base_config, DEFAULT_SWEEPS_DIR, "base_config")


def load_base_config(spec_path: Path | str, spec: SweepSpec, config: Path | None = None,
                     overrides: Sequence[str] = ()) -> Config:
    """The sweep's base config: ``config`` or the spec's, the spec's overrides, then the user's.

    Each step is validated on its own, so an error names what caused it: the base config, the
    spec's ``config_overrides`` or the user's ``--set``.
    """
    path = Path(config or base_config_path(spec_path, spec))
    source = f"{shown_path(spec_path)}: config_overrides"
    cfg = with_overrides(load_config(path), spec.config_overrides, source, origin=source)
    return with_overrides(cfg, overrides, f"{shown_path(path)} (with --set overrides)") if overrides else cfg



def sweep_size(spec: SweepSpec) -> int:
    """Runs the sweep will simulate at most (the progress bar's total)."""
    return SWEEPS[spec.kind].size(spec)


def quick_sweep_update(spec: SweepSpec) -> dict[str, Any]:
    """Fewer values and seeds, two bisection rounds under the first criterion only (and what the
    kind's own ``quick`` thins) for ``--quick`` and ``report --quick``."""
    update: dict[str, Any] = {"seeds_per_value": min(spec.seeds_per_value, 1)}
    if hasattr(spec, "bisection"):
        update["bisection"] = two_round_bisection(spec.bisection)
        update["criteria"] = {spec.primary_criterion: spec.criteria[spec.primary_criterion]}
    return {**update, **SWEEPS[spec.kind].quick(spec)}


def run_sweep(spec: SweepSpec, base: Config, folder: RunFolder, workers: int = 1, scheduler: str | None = None,
              progress: Callable[[int], None] | None = None,
              batch_function: BatchFunction | None = None) -> SweepOutput:
    """Run a sweep into ``folder``: chunk files as they finish, then tables, figures and summary.json."""
    runner = ChunkRunner(folder, workers, scheduler, progress, batch_function)
    output = SWEEPS[spec.kind].run(spec, base, runner)
    write_output(folder, spec, output)
    return output


def write_output(folder: RunFolder, spec: SweepSpec, output: SweepOutput) -> None:
    """Tables and each figure's data as CSV, the figures drawn as PNG, spec.yaml and summary.json."""
    for name, table in output.tables.items():
        folder.write_csv(f"{name}.csv", table)
    for name, plot in output.figures.items():
        folder.write_csv(f"{name}.csv", plot.data)
        folder.save_figure(f"{name}.png", plot.figure())
    folder.write_text("spec.yaml", spec_yaml(spec))
    folder.write_json("summary.json", {**output.summary, "files": sorted(
        [f"{n}.csv" for n in output.tables] + [f"{n}.csv" for n in output.figures]
        + [f"{n}.png" for n in output.figures])})


def spec_yaml(spec: SweepSpec) -> str:
    import yaml

    return "# resolved sweep spec of this run\n" + yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)



__all__ = ["SWEEPS", "Sweep", "SweepOutput", "Plot", "ChunkRunner", "check_scheduler", "load_spec", "parse_spec",
           "load_base_config", "sweep_size", "quick_sweep_update", "run_sweep", "write_output"]
