"""Section 4 in the report: one generic stage per :data:`sweeps.SWEEPS` entry, on the report's config.

The stage ``sweep_<kind>`` reads the kind's spec from the sweeps folder (``Sweep.report_spec``
and, for ``--quick``, ``sweeps.quick_sweep_update`` applied), runs it in this process or
``workers`` processes, and hands the report its tables, figures (with their data as CSV), the
headline values and notes of ``Sweep.values``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

from ..config import Config, with_overrides, with_sections
from .engine import StageResult


def find_spec(sweeps_dir: Path, kind: str):
    """The sweep spec of ``kind`` in ``sweeps_dir`` (the first YAML file whose kind matches)."""
    from ..sweeps import load_spec

    for path in sorted(Path(sweeps_dir).glob("*.yaml")):
        spec = load_spec(path)
        if spec.kind == kind:
            return spec
    raise FileNotFoundError(f"{sweeps_dir}: no sweep spec of kind {kind!r}")


def sweep_settings(sweeps_dir: Path, kind: str,
                   calibrated_config: Path | None = None) -> Callable[[Config, bool], dict[str, Any]]:
    """The stage's settings: the kind's spec (thinned for ``--quick``) and, with ``calibrated_config``,
    that config's plant keys (the calibrated-plant stage)."""
    def settings(cfg: Config, quick: bool) -> dict[str, Any]:
        from ..config import read_config_sections
        from ..sweeps import SWEEPS, quick_sweep_update

        spec = find_spec(sweeps_dir, kind)
        data = SWEEPS[kind].report_spec(spec.model_dump(mode="json"))
        if quick:
            data.update(quick_sweep_update(type(spec).model_validate(data)))
        if calibrated_config is None:
            return {"spec": data}
        plant = read_config_sections(Path(calibrated_config)).get("plant", {})
        return {"spec": data, "calibrated_file": Path(calibrated_config).name, "plant": plant}
    return settings


def sweep_stage_cost(cfg: Config, settings: Mapping[str, Any]):
    """The stage's run-steps (cost.Cost): cost.sweep_cost of its spec on the report's config with the spec's
    overrides, as the stage runs it (the calibrated plant's keys change no size)."""
    from ..cost import sweep_cost
    from ..sweeps import parse_spec

    spec = parse_spec(settings["spec"])
    return sweep_cost(spec, _base(cfg, spec))


def _base(cfg: Config, spec) -> Config:
    return with_overrides(cfg, spec.config_overrides, "sweep spec config_overrides")


CALIBRATED_PREFIX = "calibrated."   # headline values of the calibrated-plant stages: calibrated.<key>


def sweep_runner(kind: str) -> Callable[[Config, Mapping[str, Any], int], StageResult]:
    """The stage of a sweep kind; with a ``plant`` in its settings it runs on that plant and prefixes
    its files ``calibrated_`` and its values CALIBRATED_PREFIX."""
    def run(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
        from ..sweeps import SWEEPS, ChunkRunner, parse_spec

        sweep = SWEEPS[kind]
        spec = parse_spec(settings["spec"])
        calibrated = "plant" in settings
        if calibrated:
            cfg = with_sections(cfg, {"plant": settings["plant"]}, f"{settings['calibrated_file']} plant keys")
        base = _base(cfg, spec)
        output = sweep.run(spec, base, ChunkRunner(workers=workers))
        values, notes = sweep.values(output, spec, base)
        tables = {**output.tables, **{stem: plot.data for stem, plot in output.figures.items()}}
        figures = dict(output.figures)
        if "stabilised_means" in output.summary:
            notes.append("stabilised means: " + output.summary["stabilised_means"])
        notes.append(f"runs on the report's config (not the spec's base_config) with the spec's overrides "
                     f"{spec.config_overrides or 'none'}; {spec.seeds_per_value} seed(s) per value")
        if calibrated:
            tables, figures = ({f"calibrated_{stem}": v for stem, v in d.items()} for d in (tables, figures))
            values = {CALIBRATED_PREFIX + key: value for key, value in values.items()}
            notes.insert(0, f"on the calibrated plant: the report's config with the plant keys of "
                            f"{settings['calibrated_file']} ({', '.join(settings['plant'])}); controllers designed on it")
        return StageResult(tables=tables, figures=figures, values=values, notes=notes)
    return run
