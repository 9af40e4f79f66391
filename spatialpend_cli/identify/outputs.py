"""What identify hands the command line: the run folder's parameters.csv, identified.yaml and summary.json, as
plain data from an Identification.

The fit itself is fit.py's; the truth of a simulated log (a `simulate` run folder's config.yaml) is read here,
for parameters.csv's `true` column.
"""
from __future__ import annotations

from pathlib import Path

from ..model import dynamics, regressor
from .fit import CLUSTER_SAMPLES, Identification
from .keys import config_key

def simulation_truth(logs) -> dict[str, float] | None:
    """{name: SI value} of the simulated plant when every log sits in a run folder of `simulate` (its config.yaml
    knows the plant, plant_mismatch included) and they agree; else None."""
    from ..config import ConfigError, load_config
    from ..sim import simulated_plant

    truths = []
    for log in logs:
        path = Path(log).parent / "config.yaml"
        if not path.is_file():
            return None
        try:
            truths.append(regressor.physical_values(simulated_plant(load_config(path))))
        except (ConfigError, OSError, ValueError):
            return None
    return truths[0] if all(t == truths[0] for t in truths) else None


def parameter_rows(result: Identification, truth: dict | None) -> list[dict]:
    """parameters.csv: name, config key, start, regressor fit, fitted, standard error (key units), true if known."""
    rows = []
    for i, name in enumerate(result.names):
        key, factor = config_key(name)
        row = {"parameter": name, "config_key": key, "start": result.start[i] * factor,
               "regressor_fit": result.regressor_fit[i] * factor, "fitted": result.fitted[i] * factor,
               "standard_error": result.standard_error[i] * factor}
        if truth is not None:
            row["true"] = truth[name] * factor
        rows.append(row)
    return rows


def identified_config_text(base: Path, target: Path, result: Identification) -> str:
    """identified.yaml: extends the base config and sets only the fitted plant keys."""
    from ..config import extends_reference

    plant, friction = [], []
    for name, value in result.fitted_values().items():
        key, factor = config_key(name)
        (friction if key.startswith("plant.friction.") else plant).append(f"  {key.rsplit('.', 1)[1]}: {value * factor!r}")
    held = ", ".join(f"{v:.2%}" for v in result.heldout_rms_of_range)
    lines = ["# Plant parameters fitted to logged runs by `spatialpend identify` (docs/identify.md).",
             *(f"# UNTRUSTWORTHY: {flag}." for flag in result.flags),
             f"# Fitted: {', '.join(result.names)}; held-out RMS error / range (theta2, s5, alpha, beta): {held}.",
             f"extends: {extends_reference(base, target)}", "plant:", *plant]
    if friction:
        lines += ["  friction:", *(f"  {line}" for line in friction)]
    return "\n".join(lines) + "\n"


def summary(result: Identification, params: dynamics.PlantParams, logs: list[str]) -> dict:
    """summary.json: the fits' residuals, conditioning, held-out scores and the base parameters of the model."""
    base = regressor.base_parameters(params)
    return {"logs": logs, "parameters": list(result.names), "trustworthy": not result.flags, "flags": result.flags,
            "refined_by_output_error": result.refined, "output_error_message": result.message,
            "output_error_converged": result.converged, "output_error_evaluations": result.evaluations,
            "standard_errors": f"cluster-robust, blocks of {CLUSTER_SAMPLES} log samples as clusters" if result.refined
            else "of the regressor fit (independent samples assumed)",
            "regressor_fit_used_as_start": result.regressor_start_used,
            "regressor_condition_number": result.condition_number,
            "regressor_rms_residual_SI": dict(zip(dynamics.OUTPUT_NAMES, result.regressor_rms)),
            "output_error_rms_residual_SI": (None if result.output_error_rms is None
                                             else dict(zip(dynamics.OUTPUT_NAMES, result.output_error_rms))),
            "heldout_rms_of_range": dict(zip(dynamics.OUTPUT_NAMES, result.heldout_rms_of_range)),
            "base_parameters": base.combinations(),
            "only_in_combination": list(base.dependent)}
