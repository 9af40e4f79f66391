"""Section 2 (the mechanism): the GA synthesis, the workspace (Figure 3) and the joint space (Figure 4).

Each ``*_study(cfg)`` is what both the command (``spatialpend synth | workspace | jointspace``)
and the report's stage run; the stage hands the report its tables, figures, values and notes, the
command also writes ``summary`` and ``details``.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

from ..config import Config
from ..figures.plots import Plot, drawn_by
from .engine import StageResult


def _mm_text(values: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ") mm"


def synth_study(cfg: Config, progress: Callable[[int], None] | None = None) -> StageResult:
    """Section 2.2: GA link synthesis with eq 5, beside the paper's lengths under the same fitness."""
    from ..model.mechanism import synth_tables

    tables = synth_tables(cfg, progress)
    s = tables.summary
    best = s["best_lengths_mm"]
    return StageResult(
        tables={"ga_convergence": tables.history},
        figures={"ga_convergence": Plot(tables.history, drawn_by("figure_ga_convergence",
                                                                 paper_fitness=s["paper"]["fitness"]),
                                        "Section 2.2: the best and mean fitness of eq 5 per generation of the "
                                        "GA, and the paper's lengths under the same fitness (dotted).")},
        values={f"{name}_mm": value for name, value in best.items()},
        notes=[f"GA best L = {_mm_text(best.values())}; {s['comparison']}",
               f"{s['population']} individuals x {s['generations']} generations, seed {s['seed']}, "
               f"fitness grid of {s['fitness']['grid_points']} inputs (configs: synthesis section)"],
        summary=s,
    )


def workspace_study(cfg: Config) -> StageResult:
    """Figure 3: density and LCI of the pivot points over the input grid."""
    from ..model.mechanism import workspace_tables

    tables = workspace_tables(cfg)
    s = tables.summary
    lengths = _mm_text(s["link_lengths_mm"])
    return StageResult(
        tables={"fig03_workspace": tables.density},
        figures={"fig03_workspace": Plot(tables.density, drawn_by(
            "figure_workspace", title_suffix=f" (L = {lengths})", pivot_mm=s["equilibrium_pivot_mm"]),
            "The paper's Figure 3: where the pendulum's pivot can go, as the density of reachable points (left) "
            "and their dexterity, the mean local conditioning index (right).")},
        notes=[f"L = {lengths}, {s['branch']} branch: {s['reachable_points']} reachable pivot points over "
               f"{s['grid']['theta2_points']} x {s['grid']['s5_points']} inputs, {s['occupied_area_mm2']:.0f} mm^2 "
               f"covered in {s['density_bin_mm']:g} mm bins; LCI from {s['lci_min']:.3g} to {s['lci_max']:.3g} "
               f"(mean {s['lci_mean']:.3g})" if s["reachable_points"] else
               f"L = {lengths}, {s['branch']} branch: no reachable pivot point (the loop closes nowhere on the "
               f"{s['grid']['theta2_points']} x {s['grid']['s5_points']} inputs)"],
        summary=s,
        details={"points": tables.points},
    )


def jointspace_study(cfg: Config) -> StageResult:
    """Figure 4: reachable / unreachable / near-singular inputs; is the joint space complete?"""
    from ..model.mechanism import jointspace_tables

    tables = jointspace_tables(cfg)
    s = tables.summary
    return StageResult(
        tables={"fig04_jointspace": tables.joint},
        figures={"fig04_jointspace": Plot(tables.joint, drawn_by(
            "figure_jointspace", title_suffix=f" (L = {_mm_text(s['link_lengths_mm'])})"),
            "The paper's Figure 4: which inputs (theta2, s5) the mechanism reaches, with the near-singular ones "
            "marked (NOTES item 7).")},
        values={"joint_space_reachable_fraction": s["reachable_fraction"]},
        notes=[s["statement"], f"near-singular ({s['near_singular_rule']}): {100 * s['near_singular_fraction']:.2f} % "
               f"of the inputs (NOTES item 7)"],
        summary=s,
    )


def stage_synth(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    return synth_study(cfg)


def stage_workspace(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    return workspace_study(cfg)


def stage_jointspace(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    return jointspace_study(cfg)
