"""``spatialpend roa``: the region of attraction each controller provably keeps (roa/certify.py, docs/roa.md).

A thin shell: it reads the spec (configs/roa.yaml) and the config, applies the options, calls
roa.run_roa and writes roa.csv, roa_P.csv, roa_map.csv, the two figures and summary.json.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..config import DEFAULT_CONFIG, DEFAULT_ROA_SPEC, ConfigError
from ..cost import MAX_RUN_STEPS, roa_cost
from .shell import (
    FEEDBACK_LAWS,
    ConfigOption,
    ForceOption,
    MaxRunStepsOption,
    OutOption,
    SetOption,
    announce,
    app,
    check_cost,
    fail,
    feedback_law,
    load,
    open_run,
    progress,
)


def _counted(option: str, value: int | None, most: int) -> None:
    if value is not None and not 1 <= value <= most:
        fail(f"{option} must be a whole number from 1 to {most:,} (got {value})")


@app.command()
def roa(
    controller: Annotated[list[str] | None, typer.Option(
        "--controller", help=f"Controller to certify (repeatable; default: the spec's {', '.join(FEEDBACK_LAWS)}).")] = None,
    samples: Annotated[int | None, typer.Option(
        "--samples", help="N: shell samples per controller (default: the spec's, 20000).")] = None,
    check_states: Annotated[int | None, typer.Option(
        "--check-states", help="M: states uniform in the certified set simulated on the engine (default 1000).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed of the samples (default: the spec's).")] = None,
    spec: Annotated[Path, typer.Option("--spec", help="Region-of-attraction spec (default: the shipped roa.yaml).",
                                       show_default=False)] = DEFAULT_ROA_SPEC,
    config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None, force: ForceOption = False,
    max_run_steps: MaxRunStepsOption = MAX_RUN_STEPS,
) -> None:
    """A region of attraction each controller provably keeps: the level set {V <= rho*} of a quadratic
    Lyapunov function of the sampled closed loop, rho* from N shell samples of the nonlinear loop (with the
    probabilistic statement they support), checked by simulating M states of it, and beside it the simulated
    basin map from rest. Writes roa.csv, roa_P.csv, roa_map.csv, roa_overlay.png, roa_share.png."""
    from ..config import shown_path
    from ..roa import certify as library, study as roa_study
    from ..roa.certify import load_roa_spec
    from ..roa.loop import rig_problem

    _counted("--samples", samples, library.MAX_SAMPLES)
    _counted("--check-states", check_states, library.MAX_CHECK_STATES)
    if seed is not None and seed < 0:
        fail(f"--seed must be at least 0 (got {seed})")
    for name in controller or []:
        feedback_law(name)
    updates = {key: value for key, value in (("controllers", list(dict.fromkeys(controller or [])) or None),
                                             ("samples", samples), ("check_states", check_states),
                                             ("seed", seed)) if value is not None}
    try:
        roa_spec = load_roa_spec(spec, updates)
    except ConfigError as exc:
        fail(str(exc))
    cfg = load(config, set_)
    problem = rig_problem(cfg)
    if problem:
        fail(problem)
    typed = {key: f"{option} {value}" for key, option, value in (("samples", "--samples", samples),
                                                                 ("check_states", "--check-states", check_states))
             if value is not None}
    estimate = roa_cost(cfg, roa_spec, typed)
    check_cost(estimate, shown_path(spec), max_run_steps)
    with open_run(cfg, out, force, "roa") as folder:
        announce(estimate)
        try:
            with progress("roa: samples, checked states, map points", roa_study.work_units(roa_spec)) as advance:
                results = roa_study.run_roa(cfg, roa_spec, advance)
        except ValueError as exc:       # a controller that cannot be designed for this plant
            fail(str(exc))
        write_roa(folder, results, roa_spec)
    for line in roa_study.summary_lines(results):
        typer.echo(line)
    typer.echo(f"wrote {folder.path}")


def write_roa(folder, results, spec) -> None:
    """roa.csv, roa_P.csv, roa_map.csv, the figures and summary.json of `results` into `folder`."""
    from ..figures import roa as figures_roa
    from ..roa.study import roa_tables

    tables = roa_tables(results)
    for name, table in tables.items():
        folder.write_csv(f"{name}.csv", table)
    folder.save_figure("roa_overlay.png", figures_roa.figure_roa_overlay(tables["roa_map"], tables["roa"]))
    folder.save_figure("roa_share.png", figures_roa.figure_roa_share(tables["roa"]))
    folder.write_json("summary.json", {"spec": spec.model_dump(mode="json"), "controllers": tables["roa"].to_dict("records")})
