"""Computation delay: the largest delay (whole control periods at 1 kHz) each controller and design
tolerates in the recovery test, by bisection on the number of samples."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import Field

from ..config import Config, ControllerName
from ..control import FEEDBACK_BUILT_INS
from ..figures.plots import Plot
from .base import Sweep, SweepOutput
from .bisection import bisection_rounds
from .cases import merge_updates, stabilised_definition
from .chunks import ChunkRunner
from .rig_common import (
    DEFAULT_RECOVERY,
    Disturbance,
    bisect_checked,
    design_update,
    designs_of,
    drawn_by_rig,
    limit_columns,
    recovery_cases,
)
from .specs import STABILISED, RunStatus, SweepSpec

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


class DelaySweepSpec(SweepSpec):
    """Bisection on the delay in samples at one control period."""

    kind: Literal["delay"] = "delay"
    controllers: list[ControllerName] = list(FEEDBACK_BUILT_INS)
    designs: list[Literal["continuous", "discrete", "delay_aware"]] = ["continuous", "discrete", "delay_aware"]
    max_delay_samples: Annotated[int, Field(ge=1)] = 40
    points_per_round: Annotated[int, Field(ge=1)] = 4
    recovery: list[Disturbance] = DEFAULT_RECOVERY
    statuses: list[RunStatus] = [STABILISED]
    duration_s: float = 1.5
    chunk_size: int = 1024
    mixed_batches: bool = True           # every candidate of a round in one batched call


def delay_size(spec: DelaySweepSpec) -> int:
    rounds = bisection_rounds(0.0, float(spec.max_delay_samples), 1.0, spec.points_per_round)
    return len(designs_of(spec.controllers, spec.designs)) * len(spec.recovery) * (1 + rounds * spec.points_per_round)


def run_delay(spec: DelaySweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    import pandas as pd

    problems = [{"controller": c, "design": d} for c, d in designs_of(spec.controllers, spec.designs)]
    period_ms = base.simulation.control_period_s * 1e3

    def cases_at(problem, value):
        delay = int(round(value))
        update = merge_updates(design_update(problem["controller"], problem["design"]),
                               {"simulation": {"control_period_s": base.simulation.control_period_s},
                                "sensors": {"delay_samples": delay}})
        return recovery_cases(spec, {**problem, "delay_samples": delay, "delay_ms": delay * period_ms}, update,
                              spec.recovery)

    # tolerance 1 sample: candidates are rounded to whole samples
    thresholds, evaluations = bisect_checked(runner, "delay", problems, cases_at, base, spec, 0.0,
                                             float(spec.max_delay_samples), 1.0, spec.points_per_round, spec.statuses)
    limits = pd.DataFrame([{**p, **limit_columns(t, lambda v: float(round(v)), "samples")}
                           for p, t in zip(problems, thresholds)])
    limits["limit_ms"] = limits["limit_samples"] * period_ms
    runs = evaluations.assign(recovered=evaluations["status"].isin(spec.statuses))
    outcomes = (runs.groupby(["controller", "design", "delay_samples"], sort=False)
                .agg(recovered=("recovered", "all"), max_abs_alpha_deg=("max_abs_alpha_deg", "max"),
                     max_abs_beta_deg=("max_abs_beta_deg", "max")).reset_index())
    summary = {"sweep": "delay", "stabilised_means": stabilised_definition(base, spec),
               "control_period_s": base.simulation.control_period_s, "recovery_test": [d.label for d in spec.recovery],
               "limits": limits.to_dict(orient="records"), "paper_comparison": []}
    figures = {"rig_delay_limits": Plot(limits, drawn_by_rig("figure_delay_limits", period_ms=period_ms))}
    return SweepOutput({"delay_evaluations": evaluations, "delay_outcomes": outcomes, "delay_limits": limits},
                       summary, figures)


def delay_values(output: SweepOutput, spec: DelaySweepSpec, cfg: Config):
    import pandas as pd

    limits = pd.DataFrame(output.summary["limits"])
    values = {f"rig.delay_samples.{r.controller}.{r.design}": (float(r.limit_samples) if r.holds_at_low else None)
              for r in limits.itertuples()}
    notes = [f"at a control period of {output.summary['control_period_s'] * 1e3:g} ms; recovery test as for the control period "
             f"({', '.join(output.summary['recovery_test'])}); bisection over 0-{spec.max_delay_samples} samples"]
    for r in limits.itertuples():
        if not r.holds_at_low:
            notes.append(f"{r.controller} {r.design}: fails without delay at this period")
        else:
            top = "" if r.bracketed else " (the bracket's top: never failed)"
            notes.append(f"{r.controller} {r.design}: {r.limit_samples:g} samples ({r.limit_ms:g} ms){top}")
    return values, notes


def quick_update(spec: DelaySweepSpec) -> dict[str, Any]:
    return {"max_delay_samples": min(spec.max_delay_samples, 12), "points_per_round": min(spec.points_per_round, 3)}


SWEEP = Sweep(
    kind="delay", spec=DelaySweepSpec, title="On a rig: the largest computation delay",
    help="Largest computation delay (samples, ms) at 1 kHz each controller and design tolerates.",
    size=delay_size, run=run_delay, quick=quick_update, values=delay_values,
)
