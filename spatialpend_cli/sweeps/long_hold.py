"""Figure 9: a long hold with repeated impulses; does the pivot stay in the dexterous region?"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import Field, model_validator

from ..config import Config
from ..figures.plots import Plot, drawn_by
from ..model import paper
from ..model.paper import CONTROL_WHY, Headline
from .base import Sweep, SweepOutput
from .cases import case_grid, controller_update, impulse_update, merge_updates, noise_update, stabilised_definition
from .chunks import ChunkRunner, run_stage
from .specs import Axis, PositiveFloat, SweepSpec
from .summaries import yes_no

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


class LongHoldSweepSpec(SweepSpec):
    """Figure 9: a long hold with repeated impulses; does the pivot stay in the dexterous region?"""

    kind: Literal["long_hold"] = "long_hold"
    duration_s: PositiveFloat = 45.0
    impulse_starts_s: list[Annotated[float, Field(ge=0)]] = [15.0, 30.0]
    impulse_mNm: Annotated[float, Field(ge=0)] = 50.0
    axis: Axis = "alpha"
    noise_band: Annotated[float, Field(ge=0)] = 0.0  # +- N m / N on the actuators throughout
    dexterous_min_lci: Annotated[float, Field(gt=0, lt=1)] = 0.2   # "dexterous": pivot Jacobian LCI above this
    series_step_s: PositiveFloat = 1e-2

    @model_validator(mode="after")
    def _impulses_inside_run(self) -> "LongHoldSweepSpec":
        if not self.impulse_starts_s:
            raise ValueError("impulse_starts_s needs at least one start time")
        late = [t for t in self.impulse_starts_s if t >= self.duration_s]
        if late:
            raise ValueError(f"impulse_starts_s {late} are not before duration_s {self.duration_s}")
        return self


def long_hold_size(spec: LongHoldSweepSpec) -> int:
    return len(spec.controllers) * spec.seeds_per_value


def dexterity_table(series: pd.DataFrame, base: Config, min_lci: float) -> pd.DataFrame:
    """Per run: pivot drift from its start, smallest LCI and s5 range; inside the dexterous region?"""
    import pandas as pd

    s5_low, s5_high = base.mechanism.s5_range_mm
    rows = []
    for (controller, replicate), run in series.groupby(["controller", "replicate"], sort=False):
        drift = np.hypot(run.pivot_x_mm - run.pivot_x_mm.iloc[0], run.pivot_y_mm - run.pivot_y_mm.iloc[0])
        lci = run.lci.to_numpy()
        inside = bool(np.all(np.isfinite(lci)) and lci.min() >= min_lci
                      and run.s5_mm.min() >= s5_low and run.s5_mm.max() <= s5_high)
        rows.append({"controller": controller, "replicate": replicate,
                     "max_pivot_drift_mm": float(drift.max()), "min_lci": float(np.nanmin(lci)),
                     "s5_min_mm": float(run.s5_mm.min()), "s5_max_mm": float(run.s5_mm.max()),
                     "inside_dexterous_region": inside})
    return pd.DataFrame(rows)


def run_long_hold(spec: LongHoldSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Figure 9: a long run with repeated impulses; angles, pivot drift, dexterity of the pose."""
    first, *repeats = sorted(spec.impulse_starts_s)
    disturbance = merge_updates(impulse_update(spec.axis, spec.impulse_mNm), noise_update(spec.noise_band),
                                {"disturbance": {"impulse_start_s": first, "impulse_repeat_starts_s": repeats}})
    cases = case_grid(spec, (({"controller": c}, merge_updates(controller_update(c), disturbance))
                             for c in spec.controllers))
    table, series = run_stage(runner, "hold", cases, base, spec, record=True)
    dexterity = dexterity_table(series, base, spec.dexterous_min_lci)
    table = table.merge(dexterity, on=["controller", "replicate"])
    summary = {
        "sweep": "long_hold",
        "disturbance": f"{spec.impulse_mNm:g} mN m on {spec.axis} for {base.disturbance.impulse_duration_s * 1e3:g} ms "
                       f"at {', '.join(f'{t:g}' for t in spec.impulse_starts_s)} s; actuator noise +- {spec.noise_band:g}",
        "dexterous_region": f"pivot Jacobian LCI >= {spec.dexterous_min_lci:g} and s5 within "
                            f"{list(base.mechanism.s5_range_mm)} mm along the whole run",
        "stabilised_means": stabilised_definition(base, spec),
        "runs": table.to_dict(orient="records"),
        "paper_comparison": [{"quantity": "qualitative: LQG holds the pendulum for the whole long run",
                              "ours": {r.controller: r.status for r in table.itertuples()}, "paper": "LQG holds",
                              "ratio": None, "unit": ""}],
    }
    plotted = series[["controller", "replicate", "t_s", "alpha_deg", "beta_deg", "pivot_x_mm", "pivot_y_mm",
                      "s5_mm", "theta2_deg", "lci"]]
    figs = {"fig09_long_hold": Plot(plotted, drawn_by("figure_long_hold", impulse_starts_s=spec.impulse_starts_s),
                                    "The paper's Figure 9: alpha, beta and the pivot's drift over the long hold, "
                                    "SOSMC and LQG, with an impulse at each dotted line.")}
    return SweepOutput({"long_hold_runs": table}, summary, figs)



def long_hold_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    runs = output.tables["long_hold_runs"]
    status = {r["controller"]: r["status"] for r in runs[runs.replicate == 0].to_dict("records")}
    values: dict[str, Any] = {"setup.long_hold_duration_s": spec.duration_s}
    if paper.LQG in status:
        values["claim.lqg_holds_longer"] = (
            f"{yes_no(status[paper.LQG] == 'stabilised')} (" + ", ".join(f"{c}: {s}" for c, s in status.items()) + ")")
    notes = [output.summary["disturbance"], "dexterous region: " + output.summary["dexterous_region"]]
    notes += [f"{r['controller']}: {r['status']}, pivot drift up to {r['max_pivot_drift_mm']:.3g} mm, min LCI {r['min_lci']:.3g}, "
              f"{'inside' if r['inside_dexterous_region'] else 'outside'} the dexterous region" for r in runs.to_dict("records")]
    return values, notes



def quick_update(spec: LongHoldSweepSpec) -> dict[str, Any]:
    """A shorter hold, the impulses at the same fractions of it."""
    scale = min(1.0, 9.0 / spec.duration_s)
    return {"duration_s": spec.duration_s * scale, "impulse_starts_s": [t * scale for t in spec.impulse_starts_s]}


HEADLINES = (
    Headline("claim.lqg_holds_longer", "LQG holds the pendulum over the long run (impulses at 15 s, 30 s)", "yes", "", "4",
             "sweep_long_hold", CONTROL_WHY),
    Headline("setup.long_hold_duration_s", "long hold: run length", paper.LONG_HOLD_DURATION_s, "s", "4", "sweep_long_hold"),
)

SWEEP = Sweep(
    kind="long_hold", spec=LongHoldSweepSpec, title="Figure 9: the long hold with repeated impulses",
    help="Figure 9: a 45 s hold with impulses at 15 s and 30 s; angles, pivot drift, dexterous region.",
    size=long_hold_size, run=run_long_hold, quick=quick_update, values=long_hold_values, headlines=HEADLINES,
)
