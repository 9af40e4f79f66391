"""Figure 10: pendulum length factors, the largest recoverable alpha impulse and its max angle."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np

from ..config import Config
from ..figures.plots import Plot, drawn_by
from ..model import paper
from ..model.paper import CONTROL_WHY, IMPULSE_WHY, LENGTH_LABELS, Headline
from .base import Sweep, SweepOutput
from .bisection import bisect_impulses, bisection_size
from .cases import (
    Case,
    case_grid,
    controller_update,
    first_replicate_case,
    impulse_update,
    merge_updates,
    stabilised_definition,
)
from .chunks import ChunkRunner, run_stage
from .specs import Axis, BisectingSweepSpec, ControllerName, PositiveFloat
from .summaries import bracket_notes, comparison, other_criteria_notes, primary, yes_no


class LengthSweepSpec(BisectingSweepSpec):
    """Figure 10: pendulum length factors, the largest recoverable alpha impulse and its max angle."""

    kind: Literal["length"] = "length"
    controllers: list[ControllerName] = [paper.LQG]      # Figure 10 is the LQG's
    length_factors: list[PositiveFloat] = [0.5, 1.0, 2.0, 3.0]
    scaling: Literal["uniform_rod", "constant"] | None = None   # None: the base config's plant.length_scaling
    axis: Axis = "alpha"                              # bisection in mN m


def length_update(base: Config, factor: float, scaling: str) -> dict:
    """Plant keys for a pendulum ``factor`` times the base length (dynamics.with_pendulum_length)."""
    from ..model.dynamics import with_pendulum_length

    params = base.plant_params()
    scaled = with_pendulum_length(params, params.pendulum_length * factor, scaling=scaling)
    ix, iy, iz = scaled.pendulum_inertia
    return {"plant": {
        "pendulum_length_mm": scaled.pendulum_length * 1e3,
        "pendulum_com_distance_mm": scaled.pendulum_com_distance * 1e3,
        "pendulum_mass_kg": scaled.pendulum_mass,
        "pendulum_Ix_kgm2": ix, "pendulum_Iy_kgm2": iy, "pendulum_Iz_kgm2": iz,
        "length_scaling": scaling,
    }}


def length_size(spec: LengthSweepSpec) -> int:
    n_lengths = len(spec.controllers) * len(spec.length_factors)
    return bisection_size(spec.bisection, n_lengths * len(spec.criteria)) + n_lengths * spec.seeds_per_value


def run_length(spec: LengthSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Figure 10: the largest recoverable impulse and its max angle for each pendulum length."""
    scaling = spec.scaling or base.plant.length_scaling
    plants = {f: length_update(base, f, scaling) for f in spec.length_factors}
    problems = [{"controller": c, "length_factor": float(f), "axis": spec.axis,
                 "length_mm": plants[f]["plant"]["pendulum_length_mm"], "criterion": k}
                for c in spec.controllers for f in spec.length_factors for k in spec.criteria]

    def update(problem: Mapping[str, Any], magnitude: float) -> dict:
        return merge_updates(plants[problem["length_factor"]], controller_update(problem["controller"]),
                             impulse_update(problem["axis"], magnitude))

    def length_case(problem: Mapping[str, Any], magnitude: float) -> Case:
        return first_replicate_case(spec, {**problem, "magnitude_mNm": float(magnitude)}, update(problem, magnitude))

    thresholds, evaluations, limits = bisect_impulses(runner, problems, length_case, base, spec)
    at_limit = case_grid(spec, (({**p, "magnitude_mNm": t.limit}, update(p, t.limit))
                                for p, t in zip(problems, thresholds) if p["criterion"] == spec.primary_criterion))
    table, series = run_stage(runner, "at_limit", at_limit, base, spec, record=True)

    rows = []
    for r in limits.itertuples():
        rows.append(comparison(f"largest {r.criterion} {r.axis} impulse at {r.length_factor:g} L, {r.controller} (mN m)",
                               r.limit_mNm, paper.LENGTH_LIMIT_mNm.get(r.length_factor), "mN m"))
        rows.append(comparison(f"max {r.axis} at that impulse, {r.length_factor:g} L, {r.criterion} (deg)",
                               r.max_deviation_at_limit_deg, paper.LENGTH_MAX_ANGLE_deg.get(r.length_factor), "deg"))
    summary = {
        "sweep": "length",
        "length_scaling": f"{scaling}: " + ("pendulum mass ~ L, centre of mass ~ L, inertias ~ L^3 (Ipz ~ L)"
                                            if scaling == "uniform_rod" else "mass and inertias kept, length changed"),
        "stabilised_means": stabilised_definition(base, spec),
        "limits": limits.to_dict(orient="records"),
        "paper_comparison": rows,
    }
    plotted = limits.assign(paper_limit_mNm=limits.length_factor.map(paper.LENGTH_LIMIT_mNm),
                            paper_max_angle_deg=limits.length_factor.map(paper.LENGTH_MAX_ANGLE_deg))
    limit_columns = ["controller", "length_factor", "limit_mNm", "paper_limit_mNm", "max_deviation_at_limit_deg",
                     "paper_max_angle_deg"]
    primary = plotted[plotted.criterion == spec.primary_criterion]
    series = series.merge(primary[limit_columns], on=["controller", "length_factor"], how="left")
    figs = {"fig10_length": Plot(series, drawn_by("figure_length_study"),
                                 "The paper's Figure 10: left, alpha at the largest recovered impulse for each "
                                 "pendulum length; right, that impulse against length, ours beside the paper's.")}
    return SweepOutput({"length_bisection": evaluations, "length_limits": plotted, "length_at_limit": table},
                       summary, figs)



def length_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    all_limits = output.tables["length_limits"]
    limits = primary(all_limits, spec)
    values: dict[str, Any] = {}
    for r in limits.to_dict("records"):
        label = LENGTH_LABELS.get(r["length_factor"], f"{r['length_factor']:g}L")
        values[f"length_impulse_limit_mNm.{label}"] = r["limit_mNm"]
        values[f"length_max_angle_deg.{label}"] = r["max_deviation_at_limit_deg"]
    ordered = limits.sort_values("length_factor")
    angles = ordered["max_deviation_at_limit_deg"].to_numpy()
    values["claim.shorter_pendulum_larger_angle"] = (
        f"{yes_no(bool(np.all(np.diff(angles) < 0)))} (max angle at the limit: "
        + ", ".join(f"{LENGTH_LABELS.get(f, f'{f:g}L')} {a:.3g} deg" for f, a in zip(ordered.length_factor, angles)) + ")")
    notes = [output.summary["length_scaling"]]
    notes += other_criteria_notes(all_limits, spec, "limit_mNm", "mN m", ("controller", "length_factor"))
    return values, notes + bracket_notes(all_limits, "limit_mNm", "mN m")



HEADLINES = (
    *(Headline(f"length_impulse_limit_mNm.{LENGTH_LABELS[f]}", f"length study (LQG): largest alpha impulse, {LENGTH_LABELS[f]}",
               value, "mN m (1 ms)", "4", "sweep_length", IMPULSE_WHY)
      for f, value in paper.LENGTH_LIMIT_mNm.items()),
    *(Headline(f"length_max_angle_deg.{LENGTH_LABELS[f]}", f"length study (LQG): max angle at that impulse, {LENGTH_LABELS[f]}",
               value, "deg", "4", "sweep_length", IMPULSE_WHY)
      for f, value in paper.LENGTH_MAX_ANGLE_deg.items()),
    Headline("claim.shorter_pendulum_larger_angle", "shorter pendulums recover from larger deflections", "yes", "", "4",
             "sweep_length", CONTROL_WHY),
)

SWEEP = Sweep(
    kind="length", spec=LengthSweepSpec, title="Figure 10: pendulum length",
    help="Figure 10: pendulum lengths L/2 .. 3L (LQG), the largest recoverable alpha impulse and its max angle.",
    size=length_size, run=run_length, values=length_values, headlines=HEADLINES,
)
