"""Section 2 studies as tables: workspace (Figure 3), joint space (Figure 4) and GA synthesis.

Each function takes the resolved config, calls the numerical core (kinematics, synthesis) and
returns pandas tables plus a JSON-ready summary in the units a reader expects (mm, deg). The CLI
commands `workspace`, `jointspace`, `synth` and the report stages write these out unchanged.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import numpy as np
import pandas as pd

from ..config import Config
from . import paper
from .kinematics import (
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
from .synthesis import fitness_terms, run_ga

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
