"""The config, mechanism and model commands: config show/path, synth, workspace, jointspace, linearize,
calibrate, simulate and controllers (each a thin shell around one library function).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Callable

import typer

from ..config import CALIBRATE_TARGET, DEFAULT_CONFIG, SHIPPED_CONFIGS_DIR
from ..cost import MAX_RUN_STEPS
from .shell import (
    BUILT_IN_CONTROLLERS,
    ConfigOption,
    ForceOption,
    MaxRunStepsOption,
    OutOption,
    SetOption,
    announce,
    app,
    check_cost,
    config_app,
    fail,
    load,
    main,
    open_run,
    progress,
    warn,
)

if TYPE_CHECKING:
    from ..config import Config

@config_app.command("show")
def config_show(config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None) -> None:
    """Print the resolved config (file + --set overrides) as YAML."""
    from ..config import dump_config

    typer.echo(dump_config(load(config, set_)), nl=False)


@config_app.command("path")
def config_path() -> None:
    """Print the folder of the shipped configs (default.yaml, paper_calibrated.yaml, sweeps/): copy from it to edit."""
    typer.echo(str(SHIPPED_CONFIGS_DIR))


# ---------------------------------------------------------------------------------------------
# Section 2: workspace (Figure 3), joint space (Figure 4), GA synthesis (eq 5)


def _mm(values) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ") mm"


def _workspace_lines(s: dict) -> list[str]:
    if not s["reachable_points"]:
        return [f"workspace of L = {_mm(s['link_lengths_mm'])}: no reachable pivot point (the loop closes nowhere "
                "on the input grid)"]
    return [f"workspace of L = {_mm(s['link_lengths_mm'])}: {s['reachable_points']} reachable pivot points, "
            f"{s['occupied_area_mm2']:.0f} mm^2 covered, mean LCI {s['lci_mean']:.3g}"]


def _jointspace_lines(s: dict) -> list[str]:
    return [f"reachable fraction {s['reachable_fraction']:.4f}, near-singular {s['near_singular_fraction']:.4f}: "
            f"{s['statement']}"]


def _synth_lines(s: dict) -> list[str]:
    return [f"best L = {_mm(s['best_lengths_mm'].values())}, f = {s['best']['fitness']:.6g} "
            f"(T = {s['best']['T']:.0f}, eta = {s['best']['eta']:.1f}, reachable {s['best']['reachable_fraction']:.4f})",
            f"paper's L = {_mm(s['paper_lengths_mm'].values())}, f = {s['paper']['fitness']:.6g} "
            f"(T = {s['paper']['T']:.0f}, eta = {s['paper']['eta']:.1f}); best / paper = {s['best_over_paper_fitness']:.3g}"]


def _run_study(command: str, cfg: Config, out: str | None, force: bool, lines: Callable[[dict], list[str]]) -> None:
    """A section 2 study (report.mechanism_stages.<command>_study, as the report's stage runs it) into
    its run folder: its tables and figures as the report writes them, its details and summary.json."""
    from ..cost import CostError, check_synthesis, synthesis_estimate_line
    from ..report import mechanism_stages
    from ..report.engine import write_stage_result

    if command == "synth":
        try:
            check_synthesis(cfg, "synth")
        except CostError as exc:
            fail(str(exc))
    with open_run(cfg, out, force, command) as folder:
        if command == "synth" and (line := synthesis_estimate_line(cfg)):
            typer.echo(line, err=True)
        study = getattr(mechanism_stages, f"{command}_study")
        try:
            if command == "synth":   # the GA is the one slow study: a bar over its generations
                with progress("GA generations", cfg.synthesis.generations) as advance:
                    result = study(cfg, advance)
            else:
                result = study(cfg)
        except ValueError as exc:    # e.g. density bins too fine for the workspace
            fail(str(exc))
        write_stage_result(folder, result)
        for name, table in result.details.items():
            folder.write_csv(f"{name}.csv", table)
        folder.write_json("summary.json", result.summary)
    for line in [*lines(result.summary), f"wrote {folder.path}"]:
        typer.echo(line)


SECTION_2_COMMANDS = {
    "workspace": ("Figure 3: pivot points O_j over the input grid (points.csv), their density and LCI "
                  "(fig03_workspace.csv, PNG, summary.json).", _workspace_lines),
    "jointspace": ("Figure 4: the (theta2, s5) plane marked reachable / unreachable / near-singular "
                   "(fig04_jointspace CSV, PNG, summary.json).", _jointspace_lines),
    "synth": ("Section 2.2: GA link synthesis with the fitness of eq 5 (ga_convergence CSV and PNG, summary.json).",
              _synth_lines),
}


def _register_study(command_name: str, help_text: str, lines: Callable[[dict], list[str]]) -> None:
    def command(config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None,
                force: ForceOption = False) -> None:
        _run_study(command_name, load(config, set_), out, force, lines)

    command.__name__ = command_name
    app.command(command_name, help=help_text)(command)


for _name, (_help, _lines) in SECTION_2_COMMANDS.items():
    _register_study(_name, _help, _lines)


# ---------------------------------------------------------------------------------------------
# Section 3.2: linearisation at x_e against the paper's A, B; calibrated parameter set

def _echo_comparison(rows) -> None:
    typer.echo(f"{'entry':<26} {'ours':>11} {'paper':>9} {'rel. diff':>10}")
    for row in rows:
        typer.echo(f"{row['entry']:<26} {row['ours']:>11.4g} {row['paper']:>9.4g} {row['relative_difference']:>+10.1%}")


@app.command()
def linearize(config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None,
              force: ForceOption = False) -> None:
    """Section 3.2: A, B, C, D at x_e from the derived dynamics, beside the paper's A, B (CSV, summary.json)."""
    import pandas as pd

    from ..sim.advisories import equilibrium_warnings
    from ..model import linearize as lz
    from ..model.dynamics import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES

    cfg = load(config, set_)
    with open_run(cfg, out, force, "linearize") as folder:
        try:
            model = lz.linear_model(cfg.plant_params(), cfg.equilibrium_q())
        except ValueError as exc:            # the linkage cannot close at x_e
            fail(f"{cfg.linkage_at_equilibrium()}: {exc}")
        warn(equilibrium_warnings(cfg))
        for name, matrix, rows, cols in (("A", model.A, STATE_NAMES, STATE_NAMES), ("B", model.B, STATE_NAMES, INPUT_NAMES),
                                         ("C", model.C, OUTPUT_NAMES, STATE_NAMES), ("D", model.D, OUTPUT_NAMES, INPUT_NAMES)):
            folder.write_csv(f"{name}.csv", pd.DataFrame(lz.matrix_records(matrix, rows, cols)))
        rows = lz.comparison_rows(model.A, model.B)
        folder.write_csv("comparison.csv", pd.DataFrame(rows))
        summary = lz.linearization_summary(model, cfg.equilibrium_q())
        folder.write_json("summary.json", summary)
    typer.echo("eigenvalues of A: " + ", ".join(f"{re:+.4g}" + (f"{im:+.4g}j" if im else "")
                                               for re, im in summary["eigenvalues"]))
    typer.echo(f"controllability rank {summary['controllability_rank']}/8, "
               f"observability rank {summary['observability_rank']}/8")
    typer.echo(f"signs agree with the paper: {summary['signs_agree_with_paper']}, zeros agree: "
               f"{summary['zeros_agree_with_paper']}; gravity stiffness m g l {summary['gravity_stiffness_Nm_per_rad']:.4g} "
               f"N m/rad (paper's matrices imply {summary['paper_gravity_stiffness_Nm_per_rad']:.4g}, NOTES item 1)")
    _echo_comparison(rows)
    typer.echo(f"wrote {folder.path}")


def _holds(path: Path, text: str) -> bool:
    """Whether the regular file ``path`` holds exactly ``text`` (reading no more than that)."""
    data = text.encode()
    with path.open("rb") as stream:
        return stream.read(len(data) + 1) == data


@app.command()
def calibrate(
    config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run folder of the same name, and a "
                                                        "--write-config file with other contents.")] = False,
    fit: Annotated[list[str] | None, typer.Option(
        "--fit", help="Parameter to fit (repeatable; default pendulum_mass, pendulum_com_distance, pivot_mass; "
                      "also Ipx, Ipy, Ipz, m2..m5, I2z..I4z).")] = None,
    write_config: Annotated[Path, typer.Option(
        "--write-config", help="Where to write the calibrated config, relative to the current folder (never into "
                               "the installed package): it extends the --config file (--set overrides enter the "
                               "fit but are not written).")]
        = CALIBRATE_TARGET,
) -> None:
    """Fit effective parameters so our A, B at x_e reproduce the paper's (NOTES item 1); write the calibrated config."""
    import pandas as pd

    from ..config import PLANT_FIT_KEYS, calibrated_config_text, inside_installed_package, plant_values_in_key_units
    from ..config.safe_yaml import excerpt
    from ..model import linearize as lz
    from ..output import atomic_write_text

    target = Path(write_config)
    if inside_installed_package(target):     # with or without --force: an installed copy is never written
        fail(f"--write-config {write_config}: inside the installed spatialpend package; write the "
             f"calibrated config elsewhere (the default is {CALIBRATE_TARGET} under the current folder)")
    if target.is_dir():
        fail(f"--write-config {excerpt(str(write_config))}: is a folder; give the file to write, e.g. {CALIBRATE_TARGET}")
    if target.exists() and not target.is_file() or any(p.exists() and not p.is_dir() for p in target.parents):
        fail(f"--write-config {excerpt(str(write_config))}: not a regular file in a folder; give the file to write")
    cfg = load(config, set_)
    names = tuple(dict.fromkeys(fit)) if fit else lz.DEFAULT_FIT
    if unknown := [n for n in names if n not in PLANT_FIT_KEYS]:
        fail(f"--fit {unknown[0]}: not a fittable parameter; choose from {', '.join(PLANT_FIT_KEYS)}")
    with open_run(cfg, out, force, "calibrate") as folder:
        try:
            result = lz.calibrate(cfg.plant_params(), names, cfg.equilibrium_q())
        except ValueError as exc:
            fail(str(exc))
        text = calibrated_config_text(config, write_config, result.fitted, result.rms_relative)
        if target.exists() and not _holds(target, text) and not force:
            # Never replace a config someone edited (or made from another fit) without being asked.
            fail(f"{target}: exists with other contents; pass --force to replace it or --write-config elsewhere")
        starts, fits = plant_values_in_key_units(result.initial), plant_values_in_key_units(result.fitted)
        fitted = pd.DataFrame([{"parameter": n, "config_key": f"plant.{key}", "table_1": starts[key], "fitted": fits[key]}
                               for n, key in ((n, PLANT_FIT_KEYS[n][0]) for n in names)])
        atomic_write_text(target, text)
        calibrated_cfg = load(write_config, None)          # the written file loads and validates
        folder.write_text("paper_calibrated.yaml", text)
        folder.write_csv("fitted.csv", fitted)
        folder.write_csv("residuals.csv", pd.DataFrame(result.rows))
        folder.write_json("summary.json", {"fitted_SI": result.fitted, "table_1_SI": result.initial,
                                           "rms_relative_residual": result.rms_relative, "success": result.success,
                                           "message": result.message, "calibrated_config": str(write_config),
                                           "calibrated_config_hash": calibrated_cfg.content_hash()})
    for row in fitted.itertuples():
        typer.echo(f"{row.config_key:<34} Table 1 {row.table_1:<12.6g} fitted {row.fitted:.6g}")
    typer.echo(f"rms relative residual {result.rms_relative:.3%} over {len(result.rows)} entries "
               f"({'converged' if result.success else 'NOT converged: ' + result.message})")
    _echo_comparison(result.rows)
    typer.echo(f"wrote {write_config} and {folder.path}")


# ---------------------------------------------------------------------------------------------
# Section 4: experiment sweeps (Figures 6-10), `spatialpend sweep ...`

def _simulate_options(**options) -> dict[str, list[str]]:
    """`simulate`'s convenience options given, as typed (``--dt 1e-12``, named in refusals) -> their config
    assignments."""
    keys = {"controller": "simulation.controller", "impulse": "disturbance.impulse_mNm",
            "axis": "disturbance.impulse_axis", "alpha0": "disturbance.alpha0_deg", "beta0": "disturbance.beta0_deg",
            "duration": "simulation.duration_s", "dt": "simulation.dt_s", "noise_tau": "disturbance.noise_tau2_Nm",
            "noise_force": "disturbance.noise_f5_N", "seed": "disturbance.seed"}
    given = {name: (f"--{name.replace('_', '-')} {value}", [f"{keys[name]}={value}"])
             for name, value in options.items() if value is not None}
    if "dt" in given:         # --dt: the law is evaluated every step of the new size
        given["dt"][1].append(f"simulation.control_period_s={options['dt']}")
    return dict(given.values())


SIMULATION_FIGURES = {"angles.png": "figure_simulation_angles", "actuators.png": "figure_simulation_actuators"}


def _simulation_figure(draw: str, columns: dict, title: str) -> bytes:
    """The PNG of figures_simulation.<draw> (named, so the parent that sends the job loads no matplotlib)."""
    from ..figures import simulation as figures_simulation
    from ..output import figure_png

    return figure_png(getattr(figures_simulation, draw)(columns, title))


@app.command()
def simulate(
    config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None, force: ForceOption = False,
    controller: Annotated[str | None, typer.Option(help=f"{' | '.join(BUILT_IN_CONTROLLERS)}, or package.module:Class, "
                                                        "path/to/file.py:Class, an entry point (spatialpend controllers; "
                                                        "simulation.controller).")] = None,
    impulse: Annotated[float | None, typer.Option(help="Impulsive torque on a pendulum joint, mN m.")] = None,
    axis: Annotated[str | None, typer.Option(help="Impulse axis: alpha | beta.")] = None,
    alpha0: Annotated[float | None, typer.Option(help="Initial alpha, deg.")] = None,
    beta0: Annotated[float | None, typer.Option(help="Initial beta, deg.")] = None,
    duration: Annotated[float | None, typer.Option(help="Simulated time, s.")] = None,
    dt: Annotated[float | None, typer.Option(help="RK4 step and control period, s (LQR/LQG need <= 5e-4).")] = None,
    noise_tau: Annotated[float | None, typer.Option(help="Actuator noise band on tau2, +- N m.")] = None,
    noise_force: Annotated[float | None, typer.Option(help="Actuator noise band on f5, +- N.")] = None,
    seed: Annotated[int | None, typer.Option(help="Noise seed.")] = None,
    max_run_steps: MaxRunStepsOption = MAX_RUN_STEPS,
) -> None:
    """Section 4: one closed-loop run on the nonlinear plant (timeseries.csv, angles.png, actuators.png, summary.json)."""
    from .. import sim
    from ..model.dynamics import STATE_NAMES
    from ..sim.advisories import run_warnings
    from ..config import shown_path
    from ..control import resolve_controller
    from ..cost import simulate_cost
    from ..output import columns_csv
    from .output_workers import OutputWorker

    # The figures are drawn on the other cores, side by side, by a worker that imports matplotlib
    # while the run computes (importing it and drawing cost a single run more than its simulation).
    with OutputWorker(["matplotlib.pyplot", "spatialpend_cli.figures.simulation"],
                      copies=len(SIMULATION_FIGURES)) as figure_worker:
        options = _simulate_options(controller=controller, impulse=impulse, axis=axis, alpha0=alpha0, beta0=beta0,
                                    duration=duration, dt=dt, noise_tau=noise_tau, noise_force=noise_force, seed=seed)
        cfg = load(config, set_, options)
        try:
            sim.settings_from_config(cfg)
        except ValueError as exc:            # a duration or control period off the grid of dt
            fail(f"{', '.join(options) or shown_path(config)}: {exc}")
        estimate = simulate_cost(cfg)
        check_cost(estimate, shown_path(config), max_run_steps)
        with open_run(cfg, out, force, "simulate") as folder:
            announce(estimate)
            try:
                warn(run_warnings(cfg))
                result = sim.simulate_configs([cfg])
            except ValueError as exc:
                fail(str(exc))
            columns = sim.time_series_columns(result, 0, sim.simulated_plant(cfg), cfg.actuators.time_constant_s)
            name = cfg.simulation.controller
            title = f"{resolve_controller(name).name.upper()}: {result.status[0]}"
            for draw in SIMULATION_FIGURES.values():
                figure_worker.submit(_simulation_figure, draw, columns, title)
            folder.write_text("timeseries.csv", columns_csv(columns))
            for file_name in SIMULATION_FIGURES:
                folder.write_bytes(file_name, figure_worker.result())
            (row,) = result.summary_rows()
            folder.write_json("summary.json", {"controller": name, **row,
                                               "stabilised_definition": result.stabilised_definition,
                                               "K_r": result.design.get("K_r"), "design": result.design})
    typer.echo(f"{name}: {row['status']} (ended at {row['end_time_s']:g} s); max |alpha| {row['max_abs_alpha_deg']:.3f} deg, "
               f"max |beta| {row['max_abs_beta_deg']:.3f} deg, settling time {row['settling_time_s']:.3f} s, "
               f"RMS tau2 {row['rms_tau2_Nm']:.4g} N m, RMS f5 {row['rms_f5_N']:.4g} N")
    if "K_r" in result.design:
        typer.echo("K_r (ours, u = -K_r (x - x_e), x = " + ", ".join(STATE_NAMES) + "):")
        for gains in result.design["K_r"]:
            typer.echo("  " + " ".join(f"{g:+10.4g}" for g in gains))
    typer.echo(f"wrote {folder.path}")


@app.command("controllers")
def controllers_list() -> None:
    """List the controllers --controller accepts: built-in, from an installed package (entry points of
    spatialpend.controllers) and resolved so far; where each comes from and whether it runs compiled.
    Any other class is named as package.module:Class or path/to/file.py:Class (docs/own-controller.md)."""
    from ..control import CONTROLLERS, ControllerError, controller_label, registry, resolve_controller

    problems = []
    for name in registry.entry_points():
        try:
            resolve_controller(name)
        except ControllerError as exc:
            problems.append(str(exc))
    typer.echo(f"{'name':<16} {'label':<16} {'engine':<9} from")
    for spec in CONTROLLERS.values():
        engine = "compiled" if spec.compiled else "numpy"
        typer.echo(f"{spec.name:<16} {controller_label(spec.name):<16} {engine:<9} {spec.source}")
    for problem in problems:
        typer.echo(f"cannot load {problem}")

