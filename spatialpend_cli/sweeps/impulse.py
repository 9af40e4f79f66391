"""Figures 6 and 7: impulsive torque on alpha / beta, the responses and the largest recoverable one."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import Field

from ..config import Config
from ..figures.plots import Plot, drawn_by
from ..model import paper
from ..model.paper import CONTROL_WHY, IMPULSE_WHY, Headline
from .base import Sweep, SweepOutput
from .bisection import bisect_impulses, bisection_size, with_axis_deviation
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
from .specs import STABILISED, Axis, BisectingSweepSpec
from .summaries import bracket_notes, comparison, every_other, limit_of, other_criteria_notes, primary, yes_no

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd

# (magnitude, axis) pairs at which the paper quotes a deviation: the impulse sweep always runs them.
PAPER_IMPULSE_CHECKS = tuple(sorted({(m, a) for (_, a, m) in paper.IMPULSE_DEVIATION_deg}))


class ImpulseSweepSpec(BisectingSweepSpec):
    """Figures 6 and 7: impulsive torque on alpha / beta, responses and the largest recoverable one."""

    kind: Literal["impulse"] = "impulse"
    axes: list[Axis] = ["alpha", "beta"]
    magnitudes_mNm: list[Annotated[float, Field(ge=0)]]   # bisection in mN m


def impulse_size(spec: ImpulseSweepSpec) -> int:
    n_problems = len(spec.controllers) * len(spec.axes) * len(spec.criteria)
    return (len(spec.controllers) * len(spec.axes) * len(spec.magnitudes_mNm) * spec.seeds_per_value
            + bisection_size(spec.bisection, n_problems))


def run_impulse(spec: ImpulseSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Figures 6 and 7 and the largest recoverable impulse per controller and axis."""
    responses = case_grid(spec, (
        ({"controller": c, "axis": a, "magnitude_mNm": m},
         merge_updates(controller_update(c), impulse_update(a, m)))
        for c in spec.controllers for a in spec.axes for m in spec.magnitudes_mNm))
    table, series = run_stage(runner, "responses", responses, base, spec, record=True)
    table = with_axis_deviation(table)

    problems = [{"controller": c, "axis": a, "criterion": k} for c in spec.controllers for a in spec.axes
                for k in spec.criteria]

    def impulse_case(problem: Mapping[str, Any], magnitude: float) -> Case:
        return first_replicate_case(spec, {**problem, "magnitude_mNm": float(magnitude)},
                                    merge_updates(controller_update(problem["controller"]),
                                                  impulse_update(problem["axis"], magnitude)))

    thresholds, evaluations, limits = bisect_impulses(runner, problems, impulse_case, base, spec)
    duration = base.disturbance.impulse_duration_s

    rows = [comparison(f"largest {r.criterion} impulse, {r.controller}, {r.axis} (mN m)", r.limit_mNm,
                       paper.IMPULSE_LIMIT_mNm.get((r.controller, r.axis)), "mN m") for r in limits.itertuples()]
    for (controller, axis, magnitude), paper_deg in paper.IMPULSE_DEVIATION_deg.items():
        deviation = deviation_at(table, controller, axis, magnitude)
        if deviation is not None:
            rows.append(comparison(f"max {axis} at {magnitude} mN m, {controller} (deg)", deviation, paper_deg, "deg"))
    summary = {
        "sweep": "impulse",
        "impulse": f"torque on the pendulum joint for {duration * 1e3:g} ms from t = "
                   f"{base.disturbance.impulse_start_s:g} s; angular impulse = torque x duration (NOTES item 5)",
        "stabilised_means": stabilised_definition(base, spec),
        "limits": limits.to_dict(orient="records"),
        "paper_comparison": rows,
    }
    figs = {}
    for axis, number in (("alpha", 6), ("beta", 7)):
        if axis in spec.axes:
            draw = drawn_by("figure_impulse_responses", axis=axis, figure_number=number)
            caption = (f"The paper's Figure {number}: {axis} after an impulsive torque on the {axis} joint, one "
                       "column per controller; the top row holds the impulses of the paper's range, the bottom "
                       "row the larger ones we swept.")
            figs[f"fig{number:02d}_impulse_{axis}"] = Plot(series[series.axis == axis], draw, caption)
    return SweepOutput({"impulse_cases": table, "impulse_bisection": evaluations, "impulse_limits": limits},
                       summary, figs)


def deviation_at(cases: pd.DataFrame, controller: str, axis: str, magnitude_mNm: float) -> float | None:
    """Max deviation (deg) of replicate 0 of one swept impulse response; None if it was not swept."""
    hit = cases[(cases.controller == controller) & (cases.axis == axis) & (cases.replicate == 0)
                & np.isclose(cases.magnitude_mNm, magnitude_mNm)]
    return float(hit.max_deviation_deg.iloc[0]) if len(hit) else None



def impulse_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    """Headline values of the impulse sweep: limits, the paper's deviation checks, settling, set-up."""
    all_limits, cases = output.tables["impulse_limits"], output.tables["impulse_cases"]
    limits = primary(all_limits, spec)
    values: dict[str, Any] = {}
    for controller in spec.controllers:
        values[f"impulse_limit_alpha_mNm.{controller}"] = limit_of(limits, "limit_mNm", controller=controller, axis="alpha")
        for magnitude, axis in PAPER_IMPULSE_CHECKS:
            values[f"max_{axis}_deg_at_{magnitude:g}mNm.{controller}"] = deviation_at(cases, controller, axis, magnitude)
    # settling is compared where both controllers recover and the impulse moves the pendulum out of
    # the settle band (otherwise the settling time is 0 for both)
    recovered = cases[(cases.status == STABILISED) & (cases.replicate == 0) & (cases.settling_time_s > 0)]
    settle = recovered.groupby(["axis", "magnitude_mNm", "controller"])["settling_time_s"].first().unstack("controller")
    notes = []
    both = settle.reindex(columns=list(paper.COMPARED)).dropna()
    if len(both):
        sosmc, lqg = both[paper.SOSMC], both[paper.LQG]
        faster = float((sosmc < lqg).mean())
        values["claim.sosmc_settles_faster"] = (
            f"{yes_no(faster > 0.5)} (SOSMC faster in {100 * faster:.0f} % of the {len(both)} swept impulse(s) "
            "both recover from; "
            f"median settling SOSMC {sosmc.median():.3g} s, LQG {lqg.median():.3g} s)")
    else:
        values["claim.sosmc_settles_faster"] = "undecided (no swept impulse took both controllers out of the settle band and back)"
    lim = {c: limit_of(limits, "limit_mNm", controller=c, axis="alpha") for c in paper.COMPARED}
    if None not in lim.values():
        lqg, sosmc = lim[paper.LQG], lim[paper.SOSMC]
        values["claim.lqg_tolerates_larger_impulse"] = (
            f"{yes_no(lqg > sosmc)} (alpha: LQG {lqg:.4g}, SOSMC {sosmc:.4g} mN m)")
    values["setup.run_duration_s"] = spec.duration_s
    values["setup.impulse_start_s"] = cfg.disturbance.impulse_start_s
    values["setup.impulse_duration_s"] = cfg.disturbance.impulse_duration_s
    for r in limits.to_dict("records"):
        notes.append(f"{r['controller']}, {r['axis']}: largest recovered impulse {r['limit_mNm']:.4g} mN m "
                     f"= {r['limit_angular_impulse_Nms']:.3g} N m s (first failure {r['first_failure_mNm']:.4g} mN m), "
                     f"max deviation there {r['max_deviation_at_limit_deg']:.3g} deg")
    notes += other_criteria_notes(all_limits, spec, "limit_mNm", "mN m", ("controller", "axis"))
    return values, notes + bracket_notes(all_limits, "limit_mNm", "mN m")



def quick_update(spec: ImpulseSweepSpec) -> dict[str, Any]:
    return {"magnitudes_mNm": every_other(spec.magnitudes_mNm, [m for m, _ in PAPER_IMPULSE_CHECKS])}


def report_spec(data: dict[str, Any]) -> dict[str, Any]:
    """The paper quotes deviations at these magnitudes: the report always simulates them."""
    return {**data, "magnitudes_mNm": sorted({*data["magnitudes_mNm"], *(m for m, _ in PAPER_IMPULSE_CHECKS)})}


STAGE = "sweep_impulse"
HEADLINES = (
    *(Headline(f"impulse_limit_alpha_mNm.{c}", f"largest alpha impulse recovered, {c.upper()}",
               paper.IMPULSE_LIMIT_mNm[(c, "alpha")], "mN m (1 ms)", "4", STAGE, IMPULSE_WHY)
      for c in paper.COMPARED),
    *(Headline(f"max_{a}_deg_at_{m:g}mNm.{c}", f"max |{a}| at a {m:g} mN m {a} impulse, {c.upper()}", value,
               "deg", "4", STAGE, IMPULSE_WHY)
      for (c, a, m), value in paper.IMPULSE_DEVIATION_deg.items()),
    Headline("claim.sosmc_settles_faster", "SOSMC settles faster than LQG after an impulse", "yes", "", "4", STAGE, CONTROL_WHY),
    Headline("claim.lqg_tolerates_larger_impulse", "LQG tolerates a larger impulse than SOSMC", "yes", "", "4", STAGE, CONTROL_WHY),
    Headline("setup.run_duration_s", "simulation length of the impulse runs", paper.IMPULSE_RUN_DURATION_s, "s", "4", STAGE),
    Headline("setup.impulse_start_s", "impulse start", paper.IMPULSE_START_s, "s", "4", STAGE),
    Headline("setup.impulse_duration_s", "impulse duration", paper.IMPULSE_DURATION_s, "s", "4", STAGE),
)

SWEEP = Sweep(
    kind="impulse", spec=ImpulseSweepSpec,
    title="Figures 6 and 7: impulse responses and the largest recoverable impulse",
    help="Figures 6 and 7: impulse on alpha / beta, responses and the largest recoverable impulse (bisection).",
    size=impulse_size, run=run_impulse, quick=quick_update, report_spec=report_spec, values=impulse_values,
    headlines=HEADLINES, on_calibrated_plant=True,
)
