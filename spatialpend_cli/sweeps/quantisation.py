"""Encoder quantisation: success rate and RMS angle error against the encoders' counts per
revolution (theta2, alpha, beta) at 1 kHz, per controller and velocity source."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import Field

from ..config import Config, ControllerName
from ..control import FEEDBACK_BUILT_INS
from ..figures.plots import Plot
from ..sim.outcome import ENDING_STATUSES
from .base import Sweep, SweepOutput
from .cases import case_grid, merge_updates, stabilised_definition
from .chunks import ChunkRunner, run_stage
from .rig_common import Disturbance, design_update, designs_of, drawn_by_rig
from .specs import STABILISED, RunStatus, SweepSpec

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd

ESTIMATED = "estimated"    # the rates of a law that does not read sensors.velocity_source (it estimates its own)
LABELS = {"true": "true_rates"}   # a CSV cell "true" would read back as a boolean


class QuantisationSweepSpec(SweepSpec):
    """A grid over counts per revolution, per controller and velocity source."""

    kind: Literal["quantisation"] = "quantisation"
    controllers: list[ControllerName] = list(FEEDBACK_BUILT_INS)
    counts_per_rev: list[Annotated[int, Field(ge=2)]] = [256, 512, 1024, 2048, 4096, 8192, 16384, 32768, 65536]
    velocity_sources: list[Literal["true", "finite_difference", "filtered"]] = ["true", "finite_difference", "filtered"]
    design: Literal["continuous", "discrete"] = "discrete"      # LQR's and the Kalman filter's
    recovery: list[Disturbance] = [Disturbance(alpha0_deg=3.0), Disturbance(beta0_deg=3.0)]
    seeds_per_value: int = 2
    statuses: list[RunStatus] = [STABILISED]
    error_from_s: Annotated[float, Field(ge=0)] = 0.5   # RMS angle error over [error_from_s, end]
    duration_s: float = 1.5
    chunk_size: int = 1024
    mixed_batches: bool = True           # every candidate of a round in one batched call


def reads_velocity_source(controller: str) -> bool:
    """Its spec's flag (control/registry.py): False for a law that estimates its rates itself."""
    from ..control import resolve_controller

    return resolve_controller(controller).reads_velocity_source


def sources_of(spec: QuantisationSweepSpec, controller: str) -> list[str]:
    return list(spec.velocity_sources) if reads_velocity_source(controller) else [ESTIMATED]


def rate_sources_note(controllers) -> str:
    """Which of `controllers` estimate their rates and which read sensors.velocity_source, by label."""
    from ..control import controller_label

    def phrase(labels: list[str], one: str, several: str) -> str:
        text = labels[0] if len(labels) == 1 else ", ".join(labels[:-1]) + " and " + labels[-1]
        return f"{text} {one if len(labels) == 1 else several}"

    reading = [controller_label(c) for c in controllers if reads_velocity_source(c)]
    estimating = [controller_label(c) for c in controllers if not reads_velocity_source(c)]
    parts = ([phrase(estimating, "estimates its rates", "estimate their rates")] if estimating else []) + (
        [phrase(reading, "reads sensors.velocity_source", "read sensors.velocity_source")] if reading else [])
    return ", ".join(parts)


def quantisation_size(spec: QuantisationSweepSpec) -> int:
    return (sum(len(sources_of(spec, c)) for c in spec.controllers) * len(spec.counts_per_rev)
            * len(spec.recovery) * spec.seeds_per_value)


def rms_angle_error(series: pd.DataFrame, from_s: float) -> pd.Series:
    """Per case: RMS of the pendulum's tilt sqrt(alpha^2 + beta^2) (deg) over t >= from_s."""
    late = series[series["t_s"] >= from_s - 1e-12]
    squared = late.assign(tilt2=late["alpha_deg"] ** 2 + late["beta_deg"] ** 2)
    return np.sqrt(squared.groupby("case")["tilt2"].mean())


def coarsest_tolerated(rates: pd.Series) -> float | None:
    """Fewest counts such that it and every finer encoder reach success rate 1 (None if even the finest fails)."""
    coarsest = None
    for counts, rate in rates.sort_index(ascending=False).items():
        if rate < 1:
            break
        coarsest = int(counts)
    return coarsest


def run_quantisation(spec: QuantisationSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    design = spec.design
    grid = []
    for c in spec.controllers:
        for source in sources_of(spec, c):
            for counts in spec.counts_per_rev:
                for d in spec.recovery:
                    (_, own_design), = designs_of([c], [design])     # the spec's design, or its one design
                    update = merge_updates(design_update(c, own_design),
                                           {"simulation": {"control_period_s": base.simulation.control_period_s},
                                            "sensors": {"counts_per_rev": int(counts),
                                                        **({} if source == ESTIMATED else {"velocity_source": source})},
                                            "disturbance": d.model_dump()})
                    grid.append(({"controller": c, "velocity_source": LABELS.get(source, source), "counts_per_rev": int(counts),
                                  "disturbance": d.label}, update))
    table, series = run_stage(runner, "encoders", case_grid(spec, grid), base, spec, record=True)
    error = rms_angle_error(series, spec.error_from_s)
    table = table.assign(recovered=table["status"].isin(spec.statuses),
                         rms_angle_error_deg=table["case"].map(error))
    # the error of a run that did not survive is not a steady-state error
    table.loc[table["status"].isin(ENDING_STATUSES), "rms_angle_error_deg"] = np.nan
    keys = ["controller", "velocity_source", "counts_per_rev"]
    rates = (table.groupby(keys, sort=False)
             .agg(success_rate=("recovered", "mean"), runs=("recovered", "size"),
                  rms_angle_error_deg=("rms_angle_error_deg", "mean")).reset_index())
    rates["quantum_deg"] = 360.0 / rates["counts_per_rev"]
    coarsest = {f"{c}.{s}": coarsest_tolerated(g.set_index("counts_per_rev")["success_rate"])
                for (c, s), g in rates.groupby(["controller", "velocity_source"], sort=False)}
    summary = {"sweep": "quantisation", "stabilised_means": stabilised_definition(base, spec),
               "control_period_s": base.simulation.control_period_s, "design": design,
               "recovery_test": [d.label for d in spec.recovery], "coarsest_tolerated_counts": coarsest,
               "paper_comparison": []}
    figures = {"rig_quantisation": Plot(rates, drawn_by_rig("figure_quantisation", from_s=spec.error_from_s))}
    return SweepOutput({"quantisation_cases": table, "quantisation_rates": rates}, summary, figures)


def quantisation_values(output: SweepOutput, spec: QuantisationSweepSpec, cfg: Config):
    coarsest = output.summary["coarsest_tolerated_counts"]
    values = {f"rig.coarsest_counts.{key}": (None if v is None else float(v)) for key, v in coarsest.items()}
    notes = [f"at {output.summary['control_period_s'] * 1e3:g} ms with the {output.summary['design']} LQR / Kalman designs; "
             f"{', '.join(output.summary['recovery_test'])}, {spec.seeds_per_value} seed(s) each; the encoders "
             f"quantise theta2, alpha and beta (s5 as configured); {rate_sources_note(spec.controllers)} "
             "(the paper's reproduction uses the true rates)",
             f"RMS angle error: sqrt(mean(alpha^2 + beta^2)) over t >= {spec.error_from_s:g} s of the runs that "
             "did not fall; coarsest tolerated: it and every finer encoder recover every run"]
    notes += [f"{key.replace('.', ', ')}: " + ("fails even at the finest encoder" if v is None else f"{v} counts per rev")
              for key, v in coarsest.items()]
    return values, notes


def quick_update(spec: QuantisationSweepSpec) -> dict[str, Any]:
    return {"counts_per_rev": spec.counts_per_rev[::2] if len(spec.counts_per_rev) > 2 else spec.counts_per_rev,
            "seeds_per_value": 1}


SWEEP = Sweep(
    kind="quantisation", spec=QuantisationSweepSpec, title="On a rig: encoder resolution",
    help="Success rate and RMS angle error versus encoder counts per revolution, per controller and velocity source.",
    size=quantisation_size, run=run_quantisation, quick=quick_update, values=quantisation_values,
)
