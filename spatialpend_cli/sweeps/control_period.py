"""Control period: the largest period at which each controller and design still recovers the
recovery test (a 3 deg tilt on alpha, one on beta, a 300 mN m 1 ms alpha impulse), with and
without a sample of delay, by bisection on log10(period)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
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
    linear_spectral_radius,
    recovery_cases,
)
from .specs import STABILISED, RunStatus, SweepSpec

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


class ControlPeriodSweepSpec(SweepSpec):
    """Bisection on the control period (log scale), per controller, design and delay."""

    kind: Literal["control_period"] = "control_period"
    controllers: list[ControllerName] = list(FEEDBACK_BUILT_INS)
    designs: list[Literal["continuous", "discrete", "delay_aware"]] = ["continuous", "discrete", "delay_aware"]
    delays_samples: list[Annotated[int, Field(ge=0)]] = [0, 1]
    recovery: list[Disturbance] = DEFAULT_RECOVERY
    period_range_ms: tuple[float, float] = (0.1, 20.0)     # the low end is checked first
    tolerance_decades: Annotated[float, Field(gt=0)] = 0.05
    points_per_round: Annotated[int, Field(ge=1)] = 4
    statuses: list[RunStatus] = [STABILISED]             # what counts as recovered
    duration_s: float = 1.5
    chunk_size: int = 1024
    mixed_batches: bool = True           # every candidate of a round in one batched call


def problems_of(spec: ControlPeriodSweepSpec) -> list[dict[str, Any]]:
    """(controller, design, delay) triples; the delay-aware design only where there is a delay."""
    return [{"controller": c, "design": d, "delay_samples": n} for c, d in designs_of(spec.controllers, spec.designs)
            for n in spec.delays_samples if not (d == "delay_aware" and n == 0)]


def period_of(value: float, dt: float) -> float:
    """The control period of log10(period / ms) = value, rounded to whole RK4 steps dt (>= dt)."""
    return max(1, round(10**value * 1e-3 / dt)) * dt


def control_period_size(spec: ControlPeriodSweepSpec) -> int:
    """The low-end check and at most bisection_rounds rounds of points_per_round candidates, per problem."""
    low, high = (math.log10(v) for v in spec.period_range_ms)
    rounds = bisection_rounds(low, high, spec.tolerance_decades, spec.points_per_round)
    return len(problems_of(spec)) * len(spec.recovery) * (1 + rounds * spec.points_per_round)


def run_control_period(spec: ControlPeriodSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    import pandas as pd

    dt = base.simulation.dt_s
    problems = problems_of(spec)

    def cases_at(problem, value):
        period = period_of(value, dt)
        update = merge_updates(design_update(problem["controller"], problem["design"]),
                               {"simulation": {"control_period_s": period}, "sensors": {"delay_samples": problem["delay_samples"]}})
        return recovery_cases(spec, {**problem, "control_period_ms": period * 1e3}, update, spec.recovery)

    low, high = (math.log10(v) for v in spec.period_range_ms)
    thresholds, evaluations = bisect_checked(runner, "period", problems, cases_at, base, spec, low, high,
                                             spec.tolerance_decades, spec.points_per_round, spec.statuses)
    to_ms = lambda v: period_of(v, dt) * 1e3   # noqa: E731
    limits = pd.DataFrame([{**p, **limit_columns(t, to_ms, "period_ms")} for p, t in zip(problems, thresholds)])
    limits["linear_radius_at_limit"] = [
        linear_spectral_radius(base, r.controller, r.design, r.limit_period_ms * 1e-3, r.delay_samples)
        for r in limits.itertuples()]
    runs = evaluations.assign(recovered=evaluations["status"].isin(spec.statuses))
    recovery_time = (runs.groupby(["controller", "design", "delay_samples", "control_period_ms"], sort=False)
                     .agg(recovered=("recovered", "all"), recovery_time_s=("settling_time_s", "max")).reset_index())
    recovery_time.loc[~recovery_time["recovered"], "recovery_time_s"] = np.nan
    summary = {
        "sweep": "control_period",
        "stabilised_means": stabilised_definition(base, spec),
        "recovery_test": [d.label for d in spec.recovery],
        "limits": limits.to_dict(orient="records"),
        "paper_comparison": [],
    }
    figures = {"rig_control_period_limits": Plot(limits, drawn_by_rig("figure_period_limits",
                                                                     lowest_ms=spec.period_range_ms[0])),
               "rig_recovery_time_vs_period": Plot(recovery_time.sort_values("control_period_ms"),
                                                   drawn_by_rig("figure_recovery_time_vs_period"))}
    return SweepOutput({"control_period_evaluations": evaluations, "control_period_limits": limits}, summary, figures)


def control_period_values(output: SweepOutput, spec: ControlPeriodSweepSpec, cfg: Config):
    import pandas as pd

    limits = pd.DataFrame(output.summary["limits"])
    values = {f"rig.period_ms.{r.controller}.{r.design}.d{r.delay_samples}":
              (None if not r.holds_at_low else float(r.limit_period_ms)) for r in limits.itertuples()}
    notes = [f"recovery test: every one of {', '.join(output.summary['recovery_test'])} ends {' or '.join(spec.statuses)} "
             f"within {spec.duration_s:g} s; bisection on log10(period) over [{spec.period_range_ms[0]:g}, "
             f"{spec.period_range_ms[1]:g}] ms to {spec.tolerance_decades:g} decades, periods rounded to whole steps "
             f"of {cfg.simulation.dt_s:g} s; the delay-aware design only with a delay"]
    for r in limits.itertuples():
        where = (f"fails already at {spec.period_range_ms[0]:g} ms" if not r.holds_at_low else
                 f"{r.limit_period_ms:.3g} ms" + ("" if r.bracketed else " (the bracket's top: never failed)"))
        radius = "" if not np.isfinite(r.linear_radius_at_limit) else (
            f"; sampled linear loop's spectral radius there {r.linear_radius_at_limit:.4f}"
            + (" (above 1: a slow instability that grows past the end of the run)" if r.linear_radius_at_limit > 1 else ""))
        notes.append(f"{r.controller} {r.design}, delay {r.delay_samples}: {where}{radius}")
    return values, notes


def quick_update(spec: ControlPeriodSweepSpec) -> dict[str, Any]:
    return {"tolerance_decades": max(spec.tolerance_decades, 0.2), "points_per_round": min(spec.points_per_round, 3)}


SWEEP = Sweep(
    kind="control_period", spec=ControlPeriodSweepSpec, title="On a rig: the largest control period",
    help="Largest control period each controller and design recovers a tilt and an impulse at, with and without delay.",
    size=control_period_size, run=run_control_period, quick=quick_update, values=control_period_values,
)
