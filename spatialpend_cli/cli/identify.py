"""``spatialpend identify`` and ``spatialpend excitation``: system identification from logs (docs/identify.md).

Thin shells around identify.identify and excitation.excitation_signal, registered on the app of
cli/shell.py; cli/model.py imports this module so that they exist.
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..config import DEFAULT_CONFIG
from ..cost import MAX_RUN_STEPS, identify_cost
from ..identify import DEFAULT_PARAMETERS, IdentifyOptions
from .shell import (
    ConfigOption,
    ForceOption,
    MaxRunStepsOption,
    OutOption,
    SetOption,
    announce,
    app,
    check_cost,
    fail,
    load,
    open_run,
)

_DEFAULTS = IdentifyOptions()



@app.command()
def identify(
    logs: Annotated[list[Path], typer.Argument(help="Logged runs (CSV, docs/identify.md), e.g. a simulate run's "
                                                    "timeseries.csv; several are fitted together.",
                                               show_default=False)],
    config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None, force: ForceOption = False,
    params: Annotated[str, typer.Option("--params", help="Comma-separated plant keys to fit (plant.*, "
                                                         "plant.friction.*); the others keep the --config values.")]
        = DEFAULT_PARAMETERS,
    cutoff_hz: Annotated[float, typer.Option(help="Zero-phase low-pass before differentiating, Hz.")] = _DEFAULTS.cutoff_hz,
    holdout: Annotated[float, typer.Option(help="Fraction at the end of each log kept for validation.")]
        = _DEFAULTS.holdout_fraction,
    segment_s: Annotated[float, typer.Option(help="Output-error segment length (multiple shooting), s.")]
        = _DEFAULTS.segment_s,
    refine_s: Annotated[float, typer.Option(help="Seconds of log the output-error fit integrates (0: regressor "
                                                  "fit only).")] = _DEFAULTS.refine_s,
    step_s: Annotated[float | None, typer.Option(help="RK4 step of the output-error simulation, s (default: half "
                                                      "the log interval).")] = None,
    max_run_steps: MaxRunStepsOption = MAX_RUN_STEPS,
) -> None:
    """Fit the plant's parameters to logged runs; write identified.yaml, parameters.csv, summary.json, heldout.png
    (exit 1, and the first line says why, where the fit is not to be trusted)."""
    import pandas as pd

    from ..figures.identify import figure_heldout
    from ..identify import fit as idf, keys, outputs
    from ..identify.log import LogError, read_log

    cfg = load(config, set_)
    try:
        names = keys.parameter_names(params)
        options = idf.IdentifyOptions(cutoff_hz=cutoff_hz, holdout_fraction=holdout, segment_s=segment_s,
                                      refine_s=refine_s, integration_dt=step_s)
        records = [read_log(path) for path in logs]
    except (LogError, ValueError) as exc:
        fail(str(exc))
    typed = f"--refine-s {refine_s:g}, --segment-s {segment_s:g}" + (f", --step-s {step_s:g}" if step_s else "")
    try:
        estimate = identify_cost([r.t.size for r in records], records[0].dt, len(names), options,
                                 f"{typed} on {sum(r.t.size for r in records)} log samples")
        idf.check_logs(records, cfg.plant_params(), options)     # a force of the wrong size: before any work
    except ValueError as exc:           # segments too short for the logs' interval, a force in mN
        fail(str(exc))
    check_cost(estimate, "identify", max_run_steps)
    truth = outputs.simulation_truth(logs)
    with open_run(cfg, out, force, "identify") as folder:
        announce(estimate)
        try:
            result = idf.identify(records, cfg.plant_params(), names, options)
        except ValueError as exc:
            fail(str(exc))
        table = pd.DataFrame(outputs.parameter_rows(result, truth))
        folder.write_csv("parameters.csv", table)
        folder.write_text("identified.yaml", outputs.identified_config_text(config, folder.path / "identified.yaml",
                                                                        result))
        folder.write_json("summary.json", outputs.summary(result, cfg.plant_params(), [str(p) for p in logs]))
        folder.save_figure("heldout.png", figure_heldout(result.heldout))
    if result.flags:           # the fit is written for a look, but is not to be used as it is
        typer.echo(f"UNTRUSTWORTHY  {'; '.join(result.flags)} (docs/identify.md, \"What a fit needs\")")
    for row in table.itertuples():
        true = "" if pd.isna(getattr(row, "true", float("nan"))) else f"  true {row.true:.6g}"
        typer.echo(f"{row.config_key:<38} start {row.start:<11.6g} fitted {row.fitted:<11.6g} "
                   f"+- {row.standard_error:.2g}{true}")
    typer.echo("held-out RMS error / range: " + ", ".join(
        f"{n} {v:.2%}" for n, v in zip(("theta2", "s5", "alpha", "beta"), result.heldout_rms_of_range)))
    typer.echo(f"regressor condition number {result.condition_number:.3g}; {result.message}")
    typer.echo(f"wrote {folder.path}")
    if result.flags:
        raise typer.Exit(code=1)


@app.command()
def excitation(config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None,
               force: ForceOption = False) -> None:
    """Write disturbance.excitation's signal as excitation.csv (t_s, tau2_Nm, f5_N per control period) for a rig to play."""
    import numpy as np
    import pandas as pd

    from ..sim.excitation import COLUMNS, excitation_signal

    cfg = load(config, set_)
    section = cfg.disturbance.excitation
    if not section.active:
        fail("disturbance.excitation is off: set kind (prbs | chirp | multisine) and an amplitude (tau2_Nm, f5_N)")
    period = cfg.simulation.control_period_s
    n = int(round(cfg.simulation.duration_s / period))
    try:
        signal = excitation_signal(section, period, n)
    except ValueError as exc:
        fail(str(exc))
    with open_run(cfg, out, force, "excitation") as folder:
        folder.write_csv("excitation.csv", pd.DataFrame(dict(zip(COLUMNS, (np.arange(n) * period, *signal.T)))))
    peak = np.max(np.abs(signal), axis=0)
    typer.echo(f"{section.kind}: {n} periods of {period:g} s; peak tau2 {peak[0]:.4g} N m, peak f5 {peak[1]:.4g} N")
    typer.echo(f"wrote {folder.path}")
