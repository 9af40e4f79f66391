"""Figure 8: initial tilt on alpha / beta, the largest recoverable one and a 2-D basin map."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import Field

from ..config import Config
from ..figures.plots import Plot, drawn_by
from ..model import paper
from ..model.paper import CONTROL_WHY, Headline
from .base import Sweep, SweepOutput
from .bisection import bisect_stage, bisection_size
from .cases import (
    Case,
    case_grid,
    controller_update,
    first_replicate_case,
    initial_angle_update,
    merge_updates,
    stabilised_definition,
)
from .chunks import ChunkRunner, run_stage
from .specs import STABILISED, Axis, BisectingSweepSpec, SpecModel
from .summaries import bracket_notes, comparison, every_other, other_criteria_notes, primary, yes_no

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


class RoaGridSpec(SpecModel):
    """The (alpha0, beta0) grid of the region-of-attraction map."""

    alpha0_range_deg: tuple[float, float] = (-20.0, 20.0)
    beta0_range_deg: tuple[float, float] = (-20.0, 20.0)
    points_per_axis: Annotated[int, Field(ge=2)] = 17


class InitialAngleSweepSpec(BisectingSweepSpec):
    """Figure 8: initial tilt on alpha / beta, the largest recoverable one and a 2-D basin map."""

    kind: Literal["initial_angle"] = "initial_angle"
    axes: list[Axis] = ["alpha", "beta"]
    angles_deg: list[Annotated[float, Field(ge=0)]]   # magnitudes; each axis' sign is its direction
    # The paper reports alpha upwards and beta downwards (8 deg, -8 deg): the bisection's direction.
    directions: dict[Axis, Literal[1, -1]] = {"alpha": 1, "beta": -1}   # bisection on |angle| in deg
    roa: RoaGridSpec = RoaGridSpec()


def initial_angle_size(spec: InitialAngleSweepSpec) -> int:
    n_problems = len(spec.controllers) * len(spec.axes) * len(spec.criteria)
    return (len(spec.controllers) * len(spec.axes) * len(spec.angles_deg) * spec.seeds_per_value
            + bisection_size(spec.bisection, n_problems)
            + len(spec.controllers) * spec.roa.points_per_axis ** 2 * spec.seeds_per_value)


def tilt(axis: str, angle_deg: float) -> dict:
    return initial_angle_update(angle_deg if axis == "alpha" else 0.0, angle_deg if axis == "beta" else 0.0)


def lowest_lci_by_outcome(table: pd.DataFrame, series: pd.DataFrame) -> dict[str, dict[str, float]]:
    """The smallest pivot LCI each recorded run passed through, summarised for runs that ended
    (fell / left the workspace) and runs that survived: does a failure go through one of the
    joint space's singular curves (NOTES item 7)?"""
    from ..sim import DIVERGED, FELL, LEFT_WORKSPACE

    lowest = series.groupby("case")["lci"].min()
    ended = table.set_index("case")["status"].isin([FELL, LEFT_WORKSPACE, DIVERGED]).reindex(lowest.index)
    summary = {}
    for outcome, runs in (("ended", lowest[ended]), ("survived", lowest[~ended])):
        if len(runs):
            summary[outcome] = {"runs": int(len(runs)), "lowest_lci_min": float(runs.min()),
                                "lowest_lci_max": float(runs.max())}
    return summary


def run_initial_angle(spec: InitialAngleSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Figure 8, the largest recoverable initial tilt per controller and axis, and the basin map."""
    import pandas as pd

    signed = {a: [spec.directions.get(a, 1) * v for v in spec.angles_deg] for a in spec.axes}
    responses = case_grid(spec, (
        ({"controller": c, "axis": a, "angle0_deg": float(v)}, merge_updates(controller_update(c), tilt(a, v)))
        for c in spec.controllers for a in spec.axes for v in signed[a]))
    table, series = run_stage(runner, "responses", responses, base, spec, record=True)

    problems = [{"controller": c, "axis": a, "criterion": k} for c in spec.controllers for a in spec.axes
                for k in spec.criteria]

    def tilt_case(problem: Mapping[str, Any], magnitude: float) -> Case:
        angle = spec.directions.get(problem["axis"], 1) * float(magnitude)
        return first_replicate_case(spec, {**problem, "angle0_deg": angle},
                                    merge_updates(controller_update(problem["controller"]), tilt(problem["axis"], angle)))

    thresholds, evaluations = bisect_stage(runner, "bisection", problems, tilt_case, base, spec)
    limits = pd.DataFrame([{
        **p,
        "limit_deg": spec.directions.get(p["axis"], 1) * t.limit,
        "first_failure_deg": spec.directions.get(p["axis"], 1) * t.first_failure,
        "bracketed": t.bracketed,
    } for p, t in zip(problems, thresholds)])

    grid = spec.roa
    alpha0 = np.linspace(*grid.alpha0_range_deg, grid.points_per_axis)
    beta0 = np.linspace(*grid.beta0_range_deg, grid.points_per_axis)
    roa_cases = case_grid(spec, (
        ({"controller": c, "alpha0_deg": float(a), "beta0_deg": float(b)},
         merge_updates(controller_update(c), initial_angle_update(a, b)))
        for c in spec.controllers for a in alpha0 for b in beta0))
    roa, _ = run_stage(runner, "roa", roa_cases, base, spec)
    roa = roa.assign(recovered=roa["status"] == STABILISED)

    rows = [comparison(f"largest {r.criterion} initial {r.axis}, {r.controller} (deg)", r.limit_deg,
                       paper.INITIAL_ANGLE_LIMIT_deg.get((r.controller, r.axis)), "deg")
            for r in limits.itertuples()]
    summary = {
        "sweep": "initial_angle",
        "stabilised_means": stabilised_definition(base, spec),
        "limits": limits.to_dict(orient="records"),
        "roa_recovered_fraction": roa.groupby("controller")["recovered"].mean().to_dict(),
        "lowest_lci_by_outcome": lowest_lci_by_outcome(table, series),
        "paper_comparison": rows,
    }
    roa_plotted = roa[["controller", "alpha0_deg", "beta0_deg", "replicate", "status", "recovered",
                       "max_abs_alpha_deg", "max_abs_beta_deg", "settling_time_s"]]
    figs = {
        "fig08_initial_angle": Plot(series, drawn_by("figure_initial_angle_responses"),
                                    "The paper's Figure 8: alpha and beta released from initial tilts, SOSMC and LQG."),
        "roa_map": Plot(roa_plotted, drawn_by("figure_region_of_attraction"),
                        "Beyond the paper's Figure 8: which combined initial tilts (alpha0, beta0) each controller "
                        "recovers, coloured by settling time (grey: not recovered)."),
    }
    return SweepOutput({"initial_angle_cases": table, "initial_angle_bisection": evaluations,
                        "initial_angle_limits": limits, "roa": roa}, summary, figs)



def initial_angle_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    all_limits = output.tables["initial_angle_limits"]
    limits = primary(all_limits, spec)
    values = {f"initial_limit_{r['axis']}_deg.{r['controller']}": r["limit_deg"] for r in limits.to_dict("records")}
    both = {c: [abs(values.get(f"initial_limit_{a}_deg.{c}") or 0.0) for a in ("alpha", "beta")] for c in paper.COMPARED}
    if all(f"initial_limit_{a}_deg.{c}" in values for a in ("alpha", "beta") for c in paper.COMPARED):
        lqg, sosmc = both[paper.LQG], both[paper.SOSMC]
        larger = all(l > s for l, s in zip(lqg, sosmc))
        values["claim.lqg_tolerates_larger_initial_angle"] = (
            f"{yes_no(larger)} (|alpha0|, |beta0| limits: LQG {lqg[0]:.3g}, {lqg[1]:.3g} deg; "
            f"SOSMC {sosmc[0]:.3g}, {sosmc[1]:.3g} deg)")
    fractions = output.summary.get("roa_recovered_fraction", {})
    notes = [f"{r['controller']}, {r['axis']}: largest recovered initial tilt {r['limit_deg']:.3g} deg "
             f"(first failure {r['first_failure_deg']:.3g} deg)" for r in limits.to_dict("records")]
    notes += [f"region of attraction map: {c} recovers {100 * f:.0f} % of the (alpha0, beta0) grid" for c, f in fractions.items()]
    lowest = output.summary.get("lowest_lci_by_outcome", {})
    if {"ended", "survived"} <= lowest.keys():
        ended, survived = lowest["ended"], lowest["survived"]
        separated = ended["lowest_lci_max"] < survived["lowest_lci_min"]
        notes.append(
            f"smallest pivot LCI along the Figure 8 runs: {ended['lowest_lci_min']:.3g}..{ended['lowest_lci_max']:.3g} "
            f"for the {ended['runs']} that fell or left the workspace, {survived['lowest_lci_min']:.3g}.."
            f"{survived['lowest_lci_max']:.3g} for the {survived['runs']} that stayed up"
            + (": every failure went through a near-singular pose, i.e. the recovery drove the linkage onto a "
               "singular curve of its joint space (NOTES item 7), which the linear designs do not see" if separated else ""))
    notes += other_criteria_notes(all_limits, spec, "limit_deg", "deg", ("controller", "axis"))
    return values, notes + bracket_notes(all_limits, "limit_deg", "deg")



def quick_update(spec: InitialAngleSweepSpec) -> dict[str, Any]:
    return {"angles_deg": every_other(spec.angles_deg),
            "roa": {**spec.roa.model_dump(), "points_per_axis": min(spec.roa.points_per_axis, 9)}}


HEADLINES = (
    *(Headline(f"initial_limit_{a}_deg.{c}",
               f"largest {'initial alpha' if a == 'alpha' else 'negative initial beta'} recovered, {c.upper()}",
               value, "deg", "4", "sweep_initial_angle", CONTROL_WHY)
      for (c, a), value in paper.INITIAL_ANGLE_LIMIT_deg.items()),
    Headline("claim.lqg_tolerates_larger_initial_angle", "LQG recovers from larger initial angles than SOSMC", "yes", "",
             "4", "sweep_initial_angle", CONTROL_WHY),
)

SWEEP = Sweep(
    kind="initial_angle", spec=InitialAngleSweepSpec,
    title="Figure 8: initial angles, their limits and the region of attraction",
    help="Figure 8: initial tilts, the largest recoverable one (bisection) and the (alpha0, beta0) basin map.",
    size=initial_angle_size, run=run_initial_angle, quick=quick_update, values=initial_angle_values,
    headlines=HEADLINES, on_calibrated_plant=True,
)
