"""Section 4 in the report: one generic stage per :data:`sweeps.SWEEPS` entry, on the report's config.

The stage ``sweep_<kind>`` reads the kind's spec from the sweeps folder (``Sweep.report_spec``
and, for ``--quick``, ``sweeps.quick_sweep_update`` applied), runs it in this process or
``workers`` processes, and hands the report its tables, figures (with their data as CSV), the
headline values and notes of ``Sweep.values``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

from ..config import Config, with_overrides
from .engine import StageResult


def find_spec(sweeps_dir: Path, kind: str):
    """The sweep spec of ``kind`` in ``sweeps_dir`` (the first YAML file whose kind matches)."""
    from ..sweeps import load_spec

    for path in sorted(Path(sweeps_dir).glob("*.yaml")):
        spec = load_spec(path)
        if spec.kind == kind:
            return spec
    raise FileNotFoundError(f"{sweeps_dir}: no sweep spec of kind {kind!r}")


def sweep_settings(sweeps_dir: Path, kind: str) -> Callable[[Config, bool], dict[str, Any]]:
    def settings(cfg: Config, quick: bool) -> dict[str, Any]:
        from ..sweeps import SWEEPS, quick_sweep_update

        spec = find_spec(sweeps_dir, kind)
        data = SWEEPS[kind].report_spec(spec.model_dump(mode="json"))
        if quick:
            data.update(quick_sweep_update(type(spec).model_validate(data)))
        return {"spec": data}
    return settings


def sweep_runner(kind: str) -> Callable[[Config, Mapping[str, Any], int], StageResult]:
    def run(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
        from ..sweeps import SWEEPS, ChunkRunner, parse_spec

        sweep = SWEEPS[kind]
        spec = parse_spec(settings["spec"])
        base = with_overrides(cfg, spec.config_overrides, "sweep spec config_overrides")
        output = sweep.run(spec, base, ChunkRunner(workers=workers))
        values, notes = sweep.values(output, spec, base)
        tables = {**output.tables, **{stem: plot.data for stem, plot in output.figures.items()}}
        if "stabilised_means" in output.summary:
            notes.append("stabilised means: " + output.summary["stabilised_means"])
        notes.append(f"runs on the report's config (not the spec's base_config) with the spec's overrides "
                     f"{spec.config_overrides or 'none'}; {spec.seeds_per_value} seed(s) per value")
        return StageResult(tables=tables, figures=dict(output.figures), values=values, notes=notes)
    return run
