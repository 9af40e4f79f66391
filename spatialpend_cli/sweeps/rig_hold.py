"""Each controller on the bench rig of configs/rig.yaml for 10 s with its noise (does it hold the
pendulum?), and the "On a rig" table: each controller's limits from the rig sweeps beside it."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

from ..config import RIG_CONFIG, Config, ControllerName, merged_config, read_config_sections
from ..control import FEEDBACK_BUILT_INS
from ..figures.plots import Plot
from .base import Sweep, SweepOutput
from .cases import case_grid, controller_update, stabilised_definition
from .chunks import ChunkRunner, run_stage
from .rig_common import drawn_by_rig
from .specs import STABILISED, RunStatus, SweepSpec

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


class RigHoldSweepSpec(SweepSpec):
    """The rig's sections (read from `rig_config`, a shipped config, unless given) over the base config."""

    kind: Literal["rig_hold"] = "rig_hold"
    controllers: list[ControllerName] = list(FEEDBACK_BUILT_INS)
    rig_config: str = RIG_CONFIG.name            # beside the shipped default config
    rig_sections: dict[str, Any] | None = None   # the rig file's own sections (filled in for the report's key)
    duration_s: float = 10.0
    statuses: list[RunStatus] = [STABILISED]
    mixed_batches: bool = True
    series_step_s: float = 5e-3


def rig_base(spec: RigHoldSweepSpec, base: Config) -> Config:
    """The base config with the rig file's sections merged over it (as its `extends` would)."""
    sections = spec.rig_sections if spec.rig_sections is not None else read_config_sections(
        RIG_CONFIG.with_name(spec.rig_config))
    return merged_config(base, sections, f"{spec.rig_config} over the sweep's base config")


def run_rig_hold(spec: RigHoldSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    rig = rig_base(spec, base)
    cases = case_grid(spec, (({"controller": c}, controller_update(c)) for c in spec.controllers))
    table, series = run_stage(runner, "hold", cases, rig, spec, record=True)
    table = table.assign(holds=table["status"].isin(spec.statuses))
    dumped, choices = rig.model_dump(mode="json"), design_choices(spec.controllers)
    summary = {"sweep": "rig_hold", "stabilised_means": stabilised_definition(rig, spec),
               "rig": {s: dumped[s] for s in ("sensors", "actuators", *dict.fromkeys(s for s, _ in choices))},
               "holds": dict(zip(table["controller"], table["holds"].astype(bool))),
               "status": dict(zip(table["controller"], table["status"])), "paper_comparison": []}
    figures = {"rig_hold": Plot(series[["controller", "t_s", "alpha_deg", "beta_deg"]], drawn_by_rig("figure_rig_hold"))}
    return SweepOutput({"rig_hold_runs": table}, summary, figures)


def design_choices(controllers) -> list[tuple[str, str]]:
    """The (section, key) pairs the controllers' rig designs set (their specs' design_choices), in order."""
    from ..control import resolve_controller

    return list(dict.fromkeys(pair for c in controllers for pair in resolve_controller(c).design_choices))


def rig_hold_values(output: SweepOutput, spec: RigHoldSweepSpec, cfg: Config):
    import pandas as pd

    table = pd.DataFrame(output.summary["status"].items(), columns=["controller", "status"])
    values = {f"rig.holds.{r.controller}": r.status for r in table.itertuples()}
    rig = output.summary["rig"]
    designs = "".join(f"{s}.{k} {rig[s][k]}, " for s, k in design_choices(spec.controllers))
    notes = [f"{spec.rig_config} over the report's config, {spec.duration_s:g} s with its noise: {designs}"
             f"delay {rig['sensors']['delay_samples']} sample(s), {rig['sensors']['counts_per_rev']} counts per rev, "
             f"rates: {rig['sensors']['velocity_source']}, actuator lag {rig['actuators']['time_constant_s']:g} s"]
    notes += [f"{r.controller}: {r.status}" for r in table.itertuples()]
    return values, notes


def report_spec(data: dict[str, Any]) -> dict[str, Any]:
    """The report's stage key follows the rig file's contents."""
    return {**data, "rig_sections": read_config_sections(RIG_CONFIG.with_name(data.get("rig_config", RIG_CONFIG.name)))}


def _best(values: Mapping[str, Any], prefix: str, higher: bool = True) -> str:
    """The best value among keys `prefix.*` and where it comes from, as one cell."""
    found = {key[len(prefix) + 1:]: v for key, v in values.items() if key.startswith(prefix + ".") and v is not None}
    if not found:
        return "—" if not any(k.startswith(prefix + ".") for k in values) else "fails everywhere"
    where, value = (max if higher else min)(found.items(), key=lambda item: item[1])
    return f"{value:.4g} ({where.replace('.', ', ').replace('_', ' ')})"


def rig_table(values: Mapping[str, Any]) -> pd.DataFrame:
    """For each designed controller (one with a config section) and each the rig sweeps measured: the
    largest control period (without and with a sample of delay), the largest delay at 1 kHz, the
    coarsest encoder tolerated (each with the design or rate source achieving it), and how it ends
    on configs/rig.yaml."""
    import pandas as pd

    from ..control import CONTROLLERS, controller_label

    rows = []
    measured = {key.split(".")[2] for key in values if key.startswith("rig.") and key.count(".") >= 2}
    for c in (name for name, spec in CONTROLLERS.items() if spec.sections or name in measured):   # the designed ones
        rows.append({
            "controller": controller_label(c),
            "largest control period, ms (design)": _period_cell(values, c, 0),
            "with one sample of delay, ms (design)": _period_cell(values, c, 1),
            "largest delay at 1 kHz, samples (design)": _best(values, f"rig.delay_samples.{c}"),
            "coarsest encoder, counts/rev (rates)": _best(values, f"rig.coarsest_counts.{c}", higher=False),
            "on configs/rig.yaml for 10 s": values.get(f"rig.holds.{c}", "—"),
        })
    return pd.DataFrame(rows)


def _period_cell(values: Mapping[str, Any], controller: str, delay: int) -> str:
    prefix = f"rig.period_ms.{controller}"
    picked = {k.removesuffix(f".d{delay}"): v for k, v in values.items() if k.startswith(prefix) and k.endswith(f".d{delay}")}
    return _best(picked, prefix)


SWEEP = Sweep(
    kind="rig_hold", spec=RigHoldSweepSpec, title="On a rig: ten seconds on configs/rig.yaml, and each controller's limits",
    help="Each controller on configs/rig.yaml (1 kHz, delay, encoders, lag, friction) for 10 s with its noise.",
    size=lambda spec: len(spec.controllers), run=run_rig_hold, report_spec=report_spec, values=rig_hold_values,
    section_table=rig_table,
)
