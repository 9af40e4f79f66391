"""Beyond the paper in the report: the region of attraction each controller provably keeps (roa/certify.py,
roa/study.py), its certified slice on the simulated basin map and the slice's share of the basin.

The stage runs the shipped configs/roa.yaml (thinned for ``--quick``) on the report's config; its
files are prefixed ``certified_`` (the initial-angle sweep writes a ``roa`` table of its own).
"""

from __future__ import annotations

from typing import Any, Mapping

from ..config import Config
from ..figures.plots import Plot
from .engine import StageResult

QUICK = {"samples": 2000, "check_states": 100, "duration_s": 0.5, "basin": {"points_per_axis": 7}}


def roa_settings(cfg: Config, quick: bool) -> dict[str, Any]:
    """The stage's settings: the shipped spec, with QUICK's smaller N, M and map for ``--quick``."""
    from ..config import DEFAULT_ROA_SPEC
    from ..roa.certify import load_roa_spec

    spec = load_roa_spec(DEFAULT_ROA_SPEC, {})
    data = spec.model_dump(mode="json")
    if quick:
        data |= {**QUICK, "basin": {**data["basin"], **QUICK["basin"]}}
    return {"spec": data}


def roa_stage_cost(cfg: Config, settings: Mapping[str, Any]):
    """The stage's run-steps (cost.Cost): cost.roa_cost of its spec, none where roa_loop cannot follow the rig."""
    from ..cost import Cost, roa_cost
    from ..roa.certify import RoaSpec
    from ..roa.loop import rig_problem

    return Cost(0.0) if rig_problem(cfg) else roa_cost(cfg, RoaSpec.model_validate(settings["spec"]))


def _drawn_by(name: str, **tables):
    """figures_roa.<name>(data, **tables), importing matplotlib only when drawn."""
    def draw(data):
        from ..figures import roa as figures_roa

        return getattr(figures_roa, name)(data, **tables)
    return draw


def stage_roa(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Candidate, rho*, check and basin map of every controller of the spec, on the report's config."""
    from ..roa.certify import RoaSpec
    from ..roa.loop import rig_problem
    from ..roa.study import roa_tables, run_roa, summary_lines

    spec = RoaSpec.model_validate(settings["spec"])
    problem = rig_problem(cfg)
    if problem:
        return StageResult(notes=[f"not computed: {problem}"])
    results = run_roa(cfg, spec)
    tables = roa_tables(results)
    regions = tables["roa"]
    values = {f"roa.rho_star.{r.controller}": r.rho for r in results}
    values |= {f"roa.slice_share_of_basin.{r.controller}": r.basin_share() for r in results}
    notes = summary_lines(results) + [
        f"N = {spec.samples} shell samples per controller (half search, half confirm), M = {spec.check_states} "
        f"states simulated for {spec.duration_s:g} s each, a {spec.basin.points_per_axis} x "
        f"{spec.basin.points_per_axis} map from rest; the statement: with {100 * spec.confidence:g} % confidence the "
        f"states of {{V <= rho*}} where V does not fall take less than epsilon = ln(1 / delta) / n of its volume, n the "
        f"samples after the last shrink (docs/roa.md)"]
    figures = {
        "certified_roa_overlay": Plot(tables["roa_map"], _drawn_by("figure_roa_overlay", regions=regions),
                                      "Each controller's certified slice {V <= rho*} at zero rates (black) on the "
                                      "simulated basin map from rest over the same loop; zoomed where it is smaller "
                                      "than a cell of the map."),
        "certified_roa_share": Plot(regions, _drawn_by("figure_roa_share"),
                                    "The certified slice's area as a share of the basin map's stabilised area."),
    }
    return StageResult(tables={f"certified_{name}": table for name, table in tables.items()}, figures=figures,
                       values=values, notes=notes)
