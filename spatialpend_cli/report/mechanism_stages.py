"""Section 2 (the mechanism): the GA synthesis, the workspace (Figure 3) and the joint space (Figure 4).

The ``*_tables(cfg)`` functions call the numerical core (model/kinematics.py, model/synthesis.py) and
return pandas tables plus a JSON-ready summary in the units a reader expects (mm, deg). Each
``*_study(cfg)`` is what both the command (``spatialpend synth | workspace | jointspace``) and the
report's stage run on them; the stage hands the report its tables, figures, values and notes, the
command also writes ``summary`` and ``details``.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np
import pandas as pd

from ..config import Config
from ..figures.plots import Plot, drawn_by
from ..model import paper
from ..model.kinematics import (
    JOINT_CLASS_NAMES,
    LinkLengths,
    WorkspaceMap,
    joint_space_classes,
    loop_closure,
    pivot_position,
    reachable_fraction,
    workspace_density,
    workspace_map,
)
from ..model.synthesis import fitness_terms, run_ga
from .engine import StageResult

PAPER_LENGTHS_MM = paper.LENGTHS_MM  # section 2.2


def _links_mm(links: LinkLengths) -> list[float]:
    return [round(1e3 * float(v), 6) for v in (links.L1, links.L2, links.L3, links.L4)]


def mechanism_map(cfg: Config) -> WorkspaceMap:
    """The workspace map of the configured mechanism over its full input grid."""
    w = cfg.workspace
    return workspace_map(cfg.input_grid(), cfg.link_lengths(), cfg.branch(),
                         lci_tol=w.near_singular_lci, loop_sin_tol=w.near_singular_loop_sin)


def equilibrium_pivot_mm(cfg: Config) -> tuple[float, float] | None:
    """O_j at the equilibrium inputs (theta2, s5) of x_e, in mm; None if the loop does not close there."""
    theta2, s5 = cfg.equilibrium_q()[:2]
    links = cfg.link_lengths()
    lc = loop_closure(theta2, s5, links, cfg.branch())
    if not lc.valid:
        return None
    x, y = pivot_position(theta2, lc.theta3, links)
    return 1e3 * float(x), 1e3 * float(y)


class WorkspaceTables(NamedTuple):
    points: pd.DataFrame  # theta2_deg, s5_mm, x_mm, y_mm, lci, branch, valid
    density: pd.DataFrame  # x_mm, y_mm (bin centres), count, mean_lci
    summary: dict[str, Any]


def workspace_tables(cfg: Config) -> WorkspaceTables:
    """Figure 3: pivot points of the whole input grid, their binned density and LCI."""
    wmap = mechanism_map(cfg)
    points = pd.DataFrame({
        "theta2_deg": np.degrees(wmap.theta2).ravel(),
        "s5_mm": 1e3 * wmap.s5.ravel(),
        # 1e-4 mm and 1e-8 in the LCI are far below the grid's resolution and keep the CSV small
        "x_mm": np.round(1e3 * wmap.x.ravel(), 4),
        "y_mm": np.round(1e3 * wmap.y.ravel(), 4),
        "lci": np.round(wmap.lci.ravel(), 8),
        "branch": cfg.mechanism.branch,
        "valid": wmap.valid.ravel(),
    })
    density = workspace_density(wmap, cfg.workspace.density_bin_mm / 1e3)
    x_centres = 0.5e3 * (density.x_edges[:-1] + density.x_edges[1:])
    y_centres = 0.5e3 * (density.y_edges[:-1] + density.y_edges[1:])
    xx, yy = np.meshgrid(x_centres, y_centres, indexing="ij")
    binned = pd.DataFrame({"x_mm": xx.ravel(), "y_mm": yy.ravel(),
                           "count": density.counts.ravel().astype(int), "mean_lci": density.mean_lci.ravel()})
    valid = wmap.valid
    with np.errstate(invalid="ignore"):
        summary = {
            "link_lengths_mm": _links_mm(cfg.link_lengths()),
            "branch": cfg.mechanism.branch,
            "grid": {"theta2_points": wmap.theta2.shape[0], "s5_points": wmap.theta2.shape[1]},
            "reachable_points": int(valid.sum()),
            "x_range_mm": [float(1e3 * wmap.x[valid].min()), float(1e3 * wmap.x[valid].max())] if valid.any() else None,
            "y_range_mm": [float(1e3 * wmap.y[valid].min()), float(1e3 * wmap.y[valid].max())] if valid.any() else None,
            "lci_mean": float(wmap.lci[valid].mean()) if valid.any() else None,
            "lci_min": float(wmap.lci[valid].min()) if valid.any() else None,
            "lci_max": float(wmap.lci[valid].max()) if valid.any() else None,
            "occupied_bins": int((density.counts > 0).sum()),
            "occupied_area_mm2": float((density.counts > 0).sum() * cfg.workspace.density_bin_mm ** 2),
            "density_bin_mm": cfg.workspace.density_bin_mm,
            "equilibrium_pivot_mm": equilibrium_pivot_mm(cfg),
        }
    return WorkspaceTables(points, binned, summary)


class JointspaceTables(NamedTuple):
    joint: pd.DataFrame  # theta2_deg, s5_mm, class, lci, sin34
    summary: dict[str, Any]


def jointspace_tables(cfg: Config) -> JointspaceTables:
    """Figure 4: every input marked reachable / unreachable / near-singular, and whether the space is complete."""
    wmap = mechanism_map(cfg)
    classes = joint_space_classes(wmap)
    names = np.array([JOINT_CLASS_NAMES[k] for k in sorted(JOINT_CLASS_NAMES)])
    joint = pd.DataFrame({
        "theta2_deg": np.degrees(wmap.theta2).ravel(),
        "s5_mm": 1e3 * wmap.s5.ravel(),
        "class": names[classes.ravel()],
        "lci": np.round(wmap.lci.ravel(), 8),
        "sin34": np.round(wmap.sin34.ravel(), 8),
    })
    fraction = reachable_fraction(wmap)
    complete = bool(wmap.valid.all())
    lengths = _links_mm(cfg.link_lengths())
    is_paper = np.allclose(lengths, PAPER_LENGTHS_MM)
    # theta2 columns with at least one unreachable s5: the crank would be blocked there
    blocked_theta2 = np.degrees(wmap.theta2[:, 0][~wmap.valid.all(axis=1)])
    if complete:
        statement = "the joint space is complete: every theta2 reaches every s5 of the grid"
    else:
        statement = (f"the joint space has gaps: {100 * (1 - fraction):.2f} % of the inputs are unreachable, "
                     f"at {blocked_theta2.size} of {wmap.theta2.shape[0]} theta2 values")
    if is_paper:
        statement += "; the paper claims complete for (300, 100, 350, 200) mm: " + ("we agree" if complete else "we disagree")
    with np.errstate(invalid="ignore"):
        summary = {
            "link_lengths_mm": lengths,
            "branch": cfg.mechanism.branch,
            "theta2_range_deg": list(cfg.mechanism.theta2_range_deg),
            "s5_range_mm": list(cfg.mechanism.s5_range_mm),
            "reachable_fraction": fraction,
            "near_singular_fraction": float(wmap.near_singular.mean()),
            "unreachable_fraction": 1.0 - fraction,
            "complete": complete,
            "paper_claim": "complete" if is_paper else None,
            "agrees_with_paper": complete if is_paper else None,
            "statement": statement,
            "min_abs_sin_theta3_minus_theta4": float(np.nanmin(np.abs(wmap.sin34))) if wmap.valid.any() else None,
            "min_lci": float(np.nanmin(wmap.lci)) if wmap.valid.any() else None,
            "near_singular_rule": (f"LCI < {cfg.workspace.near_singular_lci} or "
                                   f"|sin(theta3 - theta4)| < {cfg.workspace.near_singular_loop_sin}"),
        }
    return JointspaceTables(joint, summary)


class SynthTables(NamedTuple):
    history: pd.DataFrame  # generation, best_fitness, mean_fitness, best_L1_mm .. best_L4_mm
    summary: dict[str, Any]


def _terms_dict(terms) -> dict[str, float]:
    return {"fitness": float(terms.fitness), "T": float(terms.T), "eta": float(terms.eta),
            "reachable_fraction": float(terms.reachable_fraction)}


def synth_tables(cfg: Config, progress: Callable[[int], None] | None = None) -> SynthTables:
    """Run the GA of section 2.2 and set its best design beside the paper's lengths under the same fitness."""
    spec, settings = cfg.fitness_spec(), cfg.ga_settings()
    result = run_ga(spec, settings, progress)
    lengths_mm = 1e3 * result.history_best_lengths
    history = pd.DataFrame({"generation": np.arange(result.history_best.size),
                            "best_fitness": result.history_best, "mean_fitness": result.history_mean,
                            **{f"best_L{k + 1}_mm": lengths_mm[:, k] for k in range(4)}})
    paper = np.array(PAPER_LENGTHS_MM) / 1e3
    paper_terms = fitness_terms(paper, spec)
    best_mm = [round(float(v), 3) for v in 1e3 * result.best_lengths]
    in_bounds = all(lo <= v <= hi for v, (lo, hi) in zip(paper, settings.bounds))
    s = cfg.synthesis
    ratio = result.best_fitness / float(paper_terms.fitness) if float(paper_terms.fitness) > 0 else math.inf
    summary = {
        "best_lengths_mm": dict(zip(("L1", "L2", "L3", "L4"), best_mm)),
        "best": _terms_dict(result.best_terms),
        "best_isotropy_offset_mm": round(abs(best_mm[2] / 2 - best_mm[1]), 3),
        "paper_lengths_mm": dict(zip(("L1", "L2", "L3", "L4"), PAPER_LENGTHS_MM)),
        "paper": _terms_dict(paper_terms),
        "paper_inside_bounds": in_bounds,
        "best_over_paper_fitness": ratio,
        "comparison": (f"GA best f = {result.best_fitness:.6g} vs paper's lengths f = {float(paper_terms.fitness):.6g} "
                       f"under the same fitness ({ratio:.3g}x)"),
        "fitness": {"grid_points": int(spec.grid.theta2.size * spec.grid.s5.size),
                    "region_x_range_mm": list(s.region_x_range_mm), "region_y_range_mm": list(s.region_y_range_mm),
                    "weight_W": s.weight_W, "isotropy_unit_mm": s.isotropy_unit_mm, "branch": cfg.mechanism.branch},
        "generations": settings.generations,
        "population": settings.population,
        "distinct_designs_evaluated": result.evaluations,
        "seed": settings.seed,
    }
    return SynthTables(history, summary)


def _mm_text(values: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ") mm"


def synth_study(cfg: Config, progress: Callable[[int], None] | None = None) -> StageResult:
    """Section 2.2: GA link synthesis with eq 5, beside the paper's lengths under the same fitness."""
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
