"""Actuator noise: success rate per band (several seeds each) and the largest band tolerated."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import Field

from ..config import Config
from ..figures.plots import Plot, drawn_by
from ..model import paper
from ..model.paper import CONTROL_WHY, Headline
from .base import Sweep, SweepOutput
from .cases import case_grid, controller_update, merge_updates, noise_update, stabilised_definition
from .chunks import ChunkRunner, run_stage
from .specs import STABILISED, SweepSpec
from .summaries import comparison, every_other, yes_no

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd

_NOISE_WHY = "NOTES 9: distribution and sample rate of the noise are not given; " + CONTROL_WHY


class NoiseSweepSpec(SweepSpec):
    """Actuator noise: +- band N m on tau2 and +- band N on f5 (the paper uses one number for both)."""

    kind: Literal["noise"] = "noise"
    bands: list[Annotated[float, Field(ge=0)]]
    seeds_per_value: Annotated[int, Field(ge=1)] = 4
    required_success_rate: Annotated[float, Field(gt=0, le=1)] = 1.0


def noise_size(spec: NoiseSweepSpec) -> int:
    return len(spec.controllers) * len(spec.bands) * spec.seeds_per_value


def largest_tolerated(rates: pd.Series, required: float) -> float:
    """Largest band such that it and every smaller band reach the required success rate (0 if none)."""
    tolerated = 0.0
    for band, rate in rates.sort_index().items():
        if rate < required:
            break
        tolerated = float(band)
    return tolerated


def run_noise(spec: NoiseSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Success rate per actuator-noise band and the largest band each controller tolerates."""
    cases = case_grid(spec, (
        ({"controller": c, "band": float(b)}, merge_updates(controller_update(c), noise_update(b)))
        for c in spec.controllers for b in spec.bands))
    table, _ = run_stage(runner, "bands", cases, base, spec)
    table = table.assign(recovered=table["status"] == STABILISED)
    rates = (table.groupby(["controller", "band"], sort=False)["recovered"]
             .agg(success_rate="mean", runs="size").reset_index())
    tolerated = {c: largest_tolerated(g.set_index("band")["success_rate"], spec.required_success_rate)
                 for c, g in rates.groupby("controller", sort=False)}
    d = base.disturbance
    summary = {
        "sweep": "noise",
        "noise": f"{d.noise_distribution} in +- band on tau2 (N m) and on f5 (N), resampled every control "
                 f"period ({base.simulation.control_period_s:g} s); {spec.seeds_per_value} seeds per band "
                 "(NOTES item 9)",
        "stabilised_means": stabilised_definition(base, spec),
        "required_success_rate": spec.required_success_rate,
        "largest_band_tolerated": tolerated,
        "paper_comparison": [comparison(f"largest noise band tolerated, {c} (N m and N)", v,
                                        paper.NOISE_BAND.get(c), "N m / N") for c, v in tolerated.items()],
    }
    plotted = rates.assign(required_success_rate=spec.required_success_rate)
    figs = {"noise_success_rate": Plot(plotted, drawn_by("figure_noise_success_rate",
                                                         required_rate=spec.required_success_rate),
                                       "Section 4's noise bands: the share of runs stabilised against the band of "
                                       "uniform actuator noise on tau2 and f5, SOSMC and LQG; a band is tolerated "
                                       "where the rate reaches the dashed line.")}
    return SweepOutput({"noise_cases": table, "noise_success": rates}, summary, figs)



def noise_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    tolerated = output.summary["largest_band_tolerated"]
    values: dict[str, Any] = {}
    for controller, band in tolerated.items():
        values[f"noise_limit_tau2_Nm.{controller}"] = band
        values[f"noise_limit_f5_N.{controller}"] = band
    if set(paper.COMPARED) <= set(tolerated):
        lqg, sosmc = tolerated[paper.LQG], tolerated[paper.SOSMC]
        values["claim.lqg_tolerates_more_noise"] = f"{yes_no(lqg > sosmc)} (LQG +-{lqg:g}, SOSMC +-{sosmc:g})"
    top = max(spec.bands)
    notes = [output.summary["noise"],
             f"one band for both actuators (+- band N m on tau2 and +- band N on f5), as the paper's numbers pair them; "
             f"tolerated = every band up to it has success rate >= {spec.required_success_rate:g}"]
    notes += [f"{c}: tolerated the largest band swept (+-{top:g}); the true limit is higher" for c, b in tolerated.items() if b >= top]
    return values, notes



def quick_update(spec: NoiseSweepSpec) -> dict[str, Any]:
    return {"seeds_per_value": min(spec.seeds_per_value, 2), "bands": every_other(spec.bands)}


HEADLINES = (
    *(Headline(f"noise_limit_{key}.{c}", f"actuator noise band tolerated on {actuator}, {c.upper()}", band, unit,
               "4", "sweep_noise", _NOISE_WHY)
      for c, band in paper.NOISE_BAND.items()
      for key, actuator, unit in (("tau2_Nm", "tau2", "+- N m"), ("f5_N", "f5", "+- N"))),
    Headline("claim.lqg_tolerates_more_noise", "LQG tolerates more actuator noise than SOSMC", "yes", "", "4",
             "sweep_noise", CONTROL_WHY),
)

SWEEP = Sweep(
    kind="noise", spec=NoiseSweepSpec, title="Actuator noise bands",
    help="Actuator noise bands, several seeds each: success rate per band and the largest band tolerated.",
    size=noise_size, run=run_noise, quick=quick_update, values=noise_values, headlines=HEADLINES,
    on_calibrated_plant=True, records=False,
)
