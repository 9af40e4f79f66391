"""From logs: identify the plant from a simulated rig experiment on a perturbed plant (docs/identify.md)."""

from __future__ import annotations

from typing import Any, Mapping

import pandas as pd

from ..config import SHIPPED_CONFIGS_DIR, Config, read_config_mapping
from ..figures.plots import Plot
from .engine import StageResult

EXPERIMENT = SHIPPED_CONFIGS_DIR / "rig_identification.yaml"
BASE = SHIPPED_CONFIGS_DIR / "rig.yaml"


def identify_settings(cfg: Config, quick: bool) -> dict[str, Any]:
    """The experiment (its config's content, so an edit reruns the stage), its length and the fit's budget."""
    return {"experiment": read_config_mapping(EXPERIMENT), "base": read_config_mapping(BASE),
            "duration_s": 12.0 if quick else 60.0, "refine_s": 1.5 if quick else 6.0}


def _experiment(settings: Mapping[str, Any]) -> Config:
    from ..config import load_config

    return load_config(EXPERIMENT, [f"simulation.duration_s={settings['duration_s']}"])


def from_logs_cost(cfg: Config, settings: Mapping[str, Any]):
    """The stage's run-steps (cost.Cost): the experiment's run, then identify's on its recorded log."""
    from .. import sim
    from ..cost import identify_cost, simulate_cost
    from ..identify import DEFAULT_PARAMETERS, fit as idf, keys

    experiment = _experiment(settings)
    s = sim.settings_from_config(experiment)
    fit = identify_cost([s.n_steps // s.record_stride + 1], s.record_stride * s.dt,
                        len(keys.parameter_names(DEFAULT_PARAMETERS)), idf.IdentifyOptions(refine_s=settings["refine_s"]))
    return simulate_cost(experiment) + fit


def stage_from_logs(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Simulate the experiment, identify the plant from its log, compare the fit with the truth."""
    from .. import sim
    from ..config import load_config
    from ..identify import DEFAULT_PARAMETERS, fit as idf, keys, outputs
    from ..identify.log import check_log

    experiment = _experiment(settings)
    result = sim.simulate_configs([experiment])
    truth_plant = sim.simulated_plant(experiment)
    log = check_log("experiment", sim.time_series_columns(result, 0, truth_plant, experiment.actuators.time_constant_s))
    names = keys.parameter_names(DEFAULT_PARAMETERS)
    fit = idf.identify([log], load_config(BASE).plant_params(), names, idf.IdentifyOptions(refine_s=settings["refine_s"]))
    table = pd.DataFrame(outputs.parameter_rows(fit, idf.regressor.physical_values(truth_plant)))
    table["error"] = table["fitted"] / table["true"] - 1
    held = dict(zip(("theta2", "s5", "alpha", "beta"), fit.heldout_rms_of_range))
    return StageResult(
        tables={"identified_parameters": table},
        figures={"identify_heldout": Plot(pd.DataFrame(), lambda _: _heldout(fit.heldout),
                                          "Held-out part of the simulated rig log: measured coordinates and those "
                                          "predicted by the identified plant (each segment from its fitted start).")},
        values={f"identify_error_{row.parameter}": float(row.error) for row in table.itertuples()}
        | {f"identify_heldout_{k}": v for k, v in held.items()},
        notes=[f"experiment: configs/rig_identification.yaml for {settings['duration_s']:g} s ({result.status[0]}); "
               f"identified from rig.yaml's values, output-error fit on {settings['refine_s']:g} s of the log",
               "largest errors: " + ", ".join(f"{r.parameter} {r.error:+.1%}" for r in
                                              table.reindex(table.error.abs().sort_values(ascending=False).index)
                                              .head(3).itertuples()),
               "held-out RMS error / range: " + ", ".join(f"{k} {v:.2%}" for k, v in held.items()),
               *(f"untrustworthy: {flag}" for flag in fit.flags)],
    )


def _heldout(heldout):
    from ..figures.identify import figure_heldout

    return figure_heldout(heldout)
