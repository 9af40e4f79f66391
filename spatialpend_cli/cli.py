"""The ``spatialpend`` command line: parse, load the config, call the library, write results.

Nothing here computes anything; each command is a thin shell around one library function. Bad
input of any kind ends with one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import os
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Callable, Iterator, NoReturn

os.environ.setdefault("MPLBACKEND", "Agg")

import typer
import typer.core
from typer.core import TyperGroup

from .config import (CALIBRATE_TARGET, DEFAULT_CONFIG, DEFAULT_SWEEPS_DIR, SHIPPED_CONFIGS_DIR, Config, ConfigError,
                     dump_config, load_config)
from .control import CONTROLLERS
from .results import RunFolder, RunFolderError

# typer's rich help labels flags "<bool>" although they take no value (--force true is refused).
_shown_type = typer.core.TyperOption.display_type_rich
typer.core.TyperOption.display_type_rich = lambda self, ctx: None if self.is_flag else _shown_type(self, ctx)

app = typer.Typer(
    help="Reproduce, check and extend 'Design and control of spatial inverted pendulum with two "
    "degrees of freedom': kinematics, GA synthesis, dynamics, SOSMC and LQG control, sweeps, report. "
    "Results go under results/ in the current folder (output.results_dir); the default configs ship "
    "with the package (spatialpend config path), and a config of yours can start with 'extends: default.yaml'.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
    add_completion=False,
)


@app.callback()
def _one_line_warnings() -> None:
    """The library's warnings (such as the compiled engine's notices) as one line each on stderr."""
    warnings.showwarning = lambda message, category, *args, **kwargs: typer.echo(
        f"{'note' if category.__name__ == 'EngineNotice' else 'warning'}: {message}", err=True)


config_app = typer.Typer(help="Inspect configurations.", no_args_is_help=True)
app.add_typer(config_app, name="config")

ConfigOption = Annotated[
    Path,
    typer.Option("--config", "-c", help="YAML config file (units in the key names); default: the shipped default.yaml.",
                 show_default=False),
]
SetOption = Annotated[list[str] | None, typer.Option(
    "--set", "-s", help="Override one key, e.g. --set mechanism.L2_mm=120 (repeatable).")]
OUT_HELP = ("Run folder name under output.results_dir (default results/ in the current folder; a/b nests; no "
            "absolute path, no '..': set output.results_dir to write elsewhere)")
OutOption = Annotated[str | None, typer.Option("--out", "-o", help=f"{OUT_HELP}; default name: command + time.")]
ForceOption = Annotated[bool, typer.Option("--force", help="Replace an existing run folder of the same name.")]


def fail(message: str) -> NoReturn:
    """End the command with one line on stderr and exit code 2."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code=2)


def load(config: Path, overrides: list[str] | None) -> Config:
    """The validated config, or a one-line error."""
    try:
        return load_config(config, overrides or [])
    except ConfigError as exc:
        fail(str(exc))


def warn(messages: list[str]) -> None:
    """Settings that are valid but cannot give a meaningful run: one line each on stderr; the run goes on."""
    for message in messages:
        typer.echo(f"warning: {message}", err=True)


@contextmanager
def open_run(cfg: Config, out: str | None, force: bool, command: str, resume: bool = False,
             resumable: bool = False) -> Iterator[RunFolder]:
    """Lock the run folder for the command's life and write the resolved config first.

    The folder appears (complete) when the block ends without error; a failed command leaves
    nothing (results.py). The lock is taken first, so a second writer fails before any work.
    """
    try:
        folder = RunFolder.create(cfg.output.results_dir, out, command=command, force=force, resume=resume,
                                  resumable=resumable)
    except RunFolderError as exc:
        fail(str(exc))
    with folder:
        folder.write_config(cfg)
        yield folder


@contextmanager
def progress(description: str, total: int) -> Iterator[Callable[[int], None]]:
    """A progress bar (done / total, ETA); yields ``advance(n)`` for the library's callback."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, transient=False) as bar:
        task = bar.add_task(description, total=total)
        yield lambda n=1: bar.advance(task, n)


@config_app.command("show")
def config_show(config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None) -> None:
    """Print the resolved config (file + --set overrides) as YAML."""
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
    from .report import mechanism_stages
    from .report.engine import write_stage_result

    with open_run(cfg, out, force, command) as folder:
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

    from . import linearize as lz
    from .advisories import equilibrium_warnings
    from .dynamics import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES

    cfg = load(config, set_)
    with open_run(cfg, out, force, "linearize") as folder:
        try:
            model = lz.linear_model(cfg.plant_params(), cfg.equilibrium_q())
        except ValueError as exc:
            fail(str(exc))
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

    from . import linearize as lz
    from .config import PLANT_FIT_KEYS, calibrated_config_text, plant_values_in_key_units
    from .results import atomic_write_text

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
        target = Path(write_config)
        if target.exists() and target.read_text() != text and not force:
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

def _simulate_overrides(**options) -> list[str]:
    """`simulate`'s convenience options as --set overrides (only those given)."""
    keys = {"controller": "simulation.controller", "impulse": "disturbance.impulse_mNm",
            "axis": "disturbance.impulse_axis", "alpha0": "disturbance.alpha0_deg", "beta0": "disturbance.beta0_deg",
            "duration": "simulation.duration_s", "dt": "simulation.dt_s", "noise_tau": "disturbance.noise_tau2_Nm",
            "noise_force": "disturbance.noise_f5_N", "seed": "disturbance.seed"}
    overrides = [f"{keys[name]}={value}" for name, value in options.items() if value is not None]
    if options.get("dt") is not None:         # --dt: the law is evaluated every step of the new size
        overrides.append(f"simulation.control_period_s={options['dt']}")
    return overrides


@app.command()
def simulate(
    config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None, force: ForceOption = False,
    controller: Annotated[str | None, typer.Option(help=f"{' | '.join(CONTROLLERS)} (simulation.controller).")] = None,
    impulse: Annotated[float | None, typer.Option(help="Impulsive torque on a pendulum joint, mN m.")] = None,
    axis: Annotated[str | None, typer.Option(help="Impulse axis: alpha | beta.")] = None,
    alpha0: Annotated[float | None, typer.Option(help="Initial alpha, deg.")] = None,
    beta0: Annotated[float | None, typer.Option(help="Initial beta, deg.")] = None,
    duration: Annotated[float | None, typer.Option(help="Simulated time, s.")] = None,
    dt: Annotated[float | None, typer.Option(help="RK4 step and control period, s (LQR/LQG need <= 5e-4).")] = None,
    noise_tau: Annotated[float | None, typer.Option(help="Actuator noise band on tau2, +- N m.")] = None,
    noise_force: Annotated[float | None, typer.Option(help="Actuator noise band on f5, +- N.")] = None,
    seed: Annotated[int | None, typer.Option(help="Noise seed.")] = None,
) -> None:
    """Section 4: one closed-loop run on the nonlinear plant (timeseries.csv, angles.png, actuators.png, summary.json)."""
    import pandas as pd

    from . import figures
    from . import simulate as sim
    from .advisories import run_warnings

    overrides = _simulate_overrides(controller=controller, impulse=impulse, axis=axis, alpha0=alpha0, beta0=beta0,
                                    duration=duration, dt=dt, noise_tau=noise_tau, noise_force=noise_force, seed=seed)
    cfg = load(config, (set_ or []) + overrides)
    with open_run(cfg, out, force, "simulate") as folder:
        try:
            warn(run_warnings(cfg))
            result = sim.simulate_configs([cfg])
        except ValueError as exc:
            fail(str(exc))
        series = pd.DataFrame(sim.time_series_columns(result, 0, sim.simulated_plant(cfg)))
        folder.write_csv("timeseries.csv", series)
        name = cfg.simulation.controller
        title = f"{name.upper()}: {result.status[0]}"
        folder.save_figure("angles.png", figures.figure_simulation_angles(series, title))
        folder.save_figure("actuators.png", figures.figure_simulation_actuators(series, title))
        (row,) = result.summary_rows()
        folder.write_json("summary.json", {"controller": name, **row, "stabilised_definition": result.stabilised_definition,
                                           "K_r": result.design.get("K_r"), "design": result.design})
    typer.echo(f"{name}: {row['status']} (ended at {row['end_time_s']:g} s); max |alpha| {row['max_abs_alpha_deg']:.3f} deg, "
               f"max |beta| {row['max_abs_beta_deg']:.3f} deg, settling time {row['settling_time_s']:.3f} s, "
               f"RMS tau2 {row['rms_tau2_Nm']:.4g} N m, RMS f5 {row['rms_f5_N']:.4g} N")
    if "K_r" in result.design:
        typer.echo("K_r (ours, u = -K_r (x - x_e), x = " + ", ".join(sim.dynamics.STATE_NAMES) + "):")
        for gains in result.design["K_r"]:
            typer.echo("  " + " ".join(f"{g:+10.4g}" for g in gains))
    typer.echo(f"wrote {folder.path}")


class SweepCommands(TyperGroup):
    """``spatialpend sweep <command>``: one command per sweeps.SWEEPS entry, looked up when asked for."""

    def list_commands(self, ctx) -> list[str]:
        self._add_registered()
        return super().list_commands(ctx)

    def get_command(self, ctx, name: str):
        self._add_registered()
        return super().get_command(ctx, name)

    def _add_registered(self) -> None:
        from .sweeps import SWEEPS

        for sweep in SWEEPS.values():
            if sweep.command not in self.commands:
                self.add_command(_sweep_command(sweep), sweep.command)


sweep_app = typer.Typer(cls=SweepCommands, help="Experiment sweeps of section 4 (Figures 6-10 and more); specs in "
                        "configs/sweeps/<kind>.yaml.", no_args_is_help=True)
app.add_typer(sweep_app, name="sweep")

SpecOption = Annotated[Path | None, typer.Option("--spec", help="Sweep spec YAML (default: the shipped configs/sweeps/<kind>.yaml).")]
BaseConfigOption = Annotated[Path | None, typer.Option("--config", "-c", help="Base config (default: the spec's base_config).")]
ResumeOption = Annotated[bool, typer.Option("--resume", help="Continue the run folder of the same --out, skipping finished chunks.")]
WorkersOption = Annotated[int, typer.Option("--workers", "-j", help="Parallel processes, one batched chunk each.")]
SchedulerOption = Annotated[str | None, typer.Option("--scheduler", help="Dask scheduler address: run the chunks on that cluster.")]
QuickOption = Annotated[bool, typer.Option("--quick", help="Fewer values, seeds and bisection rounds (as report --quick).")]


def _sweep(kind: str, spec_path: Path | None, config: Path | None, set_: list[str] | None, out: str | None,
           force: bool, resume: bool, workers: int, scheduler: str | None, quick: bool,
           adjust: Callable | None = None):
    """Load spec and config, run the sweep into its folder with a progress bar, print ours beside the paper's.

    ``adjust(spec) -> spec`` applies command options to the spec (ConfigError for bad ones).
    Returns the sweep's output.
    """
    from . import sweeps
    from .advisories import run_warnings

    if workers < 1:
        fail(f"--workers must be at least 1 (got {workers})")
    if force and resume:
        fail("--force and --resume exclude each other")
    spec_path = spec_path or DEFAULT_SWEEPS_DIR / f"{kind}.yaml"
    try:
        spec = sweeps.load_spec(spec_path, expected_kind=kind)
        spec = adjust(spec) if adjust is not None else spec
    except ConfigError as exc:
        fail(str(exc))
    if quick:
        spec = type(spec).model_validate({**spec.model_dump(), **sweeps.quick_sweep_update(spec)})
    try:
        cfg = sweeps.load_base_config(spec_path, spec, config, set_ or [])
        if scheduler is not None:
            sweeps.check_scheduler(scheduler)
    except ConfigError as exc:
        fail(str(exc))
    try:
        with open_run(cfg, out, force, f"sweep-{kind.replace('_', '-')}", resume=resume, resumable=True) as folder:
            warn(run_warnings(cfg))
            try:
                with progress(f"sweep {kind}", sweeps.sweep_size(spec)) as advance:
                    output = sweeps.run_sweep(spec, cfg, folder, workers=workers, scheduler=scheduler, progress=advance)
            except (ConfigError, ValueError) as exc:   # ValueError: a controller cannot be designed for this plant
                fail(str(exc))
    except KeyboardInterrupt:   # the run folder keeps the finished chunks aside (results.py)
        typer.echo("interrupted: finished chunks are kept; continue with the same --out and --resume", err=True)
        raise typer.Exit(code=130) from None
    for row in output.summary["paper_comparison"]:
        paper = "" if row["paper"] is None else f"   paper {row['paper']}"
        ratio = "" if row["ratio"] is None else f"   ratio {row['ratio']:.3g}"
        ours = f"{row['ours']:.4g}" if isinstance(row["ours"], float) else row["ours"]
        typer.echo(f"{row['quantity']}: ours {ours}{paper}{ratio}")
    typer.echo(f"wrote {folder.path}")
    return output


def _sweep_command(sweep):
    """The click command of one sweep kind (they differ only in the kind they pass on)."""
    def command(spec: SpecOption = None, config: BaseConfigOption = None, set_: SetOption = None,
                out: OutOption = None, force: ForceOption = False, resume: ResumeOption = False,
                workers: WorkersOption = 1, scheduler: SchedulerOption = None, quick: QuickOption = False) -> None:
        _sweep(sweep.kind, spec, config, set_, out, force, resume, workers, scheduler, quick)

    single = typer.Typer(add_completion=False, pretty_exceptions_show_locals=False)
    single.command(sweep.command, help=sweep.help)(command)
    return typer.main.get_command(single)


@app.command()
def benchmark(
    controllers: Annotated[str | None, typer.Option("--controllers", help="Comma-separated, e.g. lqr,lqg,sosmc (default: the spec's).")] = None,
    categories: Annotated[str | None, typer.Option("--categories", help="Comma-separated scorecard categories (default: the spec's).")] = None,
    monte_carlo: Annotated[int | None, typer.Option("--monte-carlo", help="Run the Monte Carlo study with N draws per spread instead of the scorecard.")] = None,
    spread: Annotated[str | None, typer.Option("--spread", help="Monte Carlo spreads, comma-separated, each in [0, 0.9] (factor uniform in 1 +- spread).")] = None,
    spec: SpecOption = None, config: BaseConfigOption = None, set_: SetOption = None, out: OutOption = None,
    force: ForceOption = False, resume: ResumeOption = False, workers: WorkersOption = 1,
    scheduler: SchedulerOption = None, quick: QuickOption = False,
) -> None:
    """Robustness scorecard: every controller on its nominal model against plant mismatch, noise and
    random pushes (configs/sweeps/benchmark.yaml); with --monte-carlo, jointly drawn plant parameters."""
    from .sweeps.benchmark import with_options

    options = {"controllers": controllers, "categories": categories, "monte_carlo_runs": monte_carlo, "spreads": spread}
    output = _sweep("benchmark", spec, config, set_, out, force, resume, workers, scheduler, quick,
                    adjust=lambda s: with_options(s, **options))
    for line in output.summary.get("score_lines", []):
        typer.echo(line)


# ---------------------------------------------------------------------------------------------
# Cross-check with an independent physics engine (MuJoCo)


@app.command()
def validate(
    config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None, force: ForceOption = False,
    duration: Annotated[float, typer.Option(help="Simulated time of every case, s.")] = 1.0,
    cases: Annotated[int, typer.Option(help="Random initial states (each run open loop and forced).")] = 20,
    controller: Annotated[str, typer.Option(help="Closed-loop controller: lqr | lqg | sosmc.")] = "lqr",
    seed: Annotated[int, typer.Option(help="Seed of the random states and inputs.")] = 0,
) -> None:
    """Our plant against MuJoCo's, built from the config: open loop, forced, closed loop, A and B at x_e
    (validation.csv, linearisation.csv, PNGs, model.xml, summary.json). Exit 1 if a check fails."""
    import math

    from . import mujoco_model

    if not mujoco_model.mujoco_available():
        fail(f"validate needs MuJoCo, an optional extra: {mujoco_model.INSTALL_HINT}")
    from . import figures
    from .advisories import run_warnings
    from .control import CONTROLLERS
    from .simulate import whole_steps
    from .validate import (MAX_RUN_STEPS, OPEN_LOOP_HORIZON_S, ValidationSettings, closed_loop_cases, run_validation,
                           check_modelled, validation_size)

    if not (math.isfinite(duration) and duration > 0):
        fail(f"--duration must be a positive number of seconds (got {duration})")
    if cases < 1:
        fail(f"--cases must be at least 1 (got {cases})")
    if controller not in CONTROLLERS or controller == "none":
        fail(f"--controller {controller}: choose one of {', '.join(c for c in CONTROLLERS if c != 'none')}")
    cfg = load(config, set_)
    try:
        mujoco_model.equilibrium_assembly(cfg)
        check_modelled(cfg)
        run_steps = (2 * cases + 1) * whole_steps(duration, cfg.simulation.dt_s, "--duration")
    except ValueError as exc:           # the loop cannot close at x_e, or a duration off the step grid
        fail(str(exc))
    if run_steps > MAX_RUN_STEPS:       # every step of every open-loop run is kept, twice
        fail(f"--cases {cases} and --duration {duration:g} ask for {run_steps:.3g} run-steps (2 x cases + 1 runs); "
             f"at most {MAX_RUN_STEPS:.0e}: fewer cases or a shorter duration")
    settings = ValidationSettings(duration_s=duration, cases=cases, controllers=(controller,), seed=seed)
    with open_run(cfg, out, force, "validate") as folder:
        try:
            warn(list(dict.fromkeys(m for case in closed_loop_cases(cfg, settings, controller).values()
                                    for m in run_warnings(case))))     # about the closed loops' runs
            if duration > OPEN_LOOP_HORIZON_S:
                warn([f"--duration {duration:g}: the open-loop runs fall and amplify round-off about 8x per 0.5 s "
                      f"(README); beyond about {OPEN_LOOP_HORIZON_S:g} s their differences measure that, not the models"])
            with progress("validate: runs on both plants", validation_size(settings)) as advance:
                result = run_validation(cfg, settings, advance)
        except ValueError as exc:       # e.g. a controller that cannot be designed for this plant
            fail(str(exc))
        folder.write_text("model.xml", result.mjcf)
        folder.write_csv("validation.csv", result.table)
        folder.write_csv("linearisation.csv", result.linearisation)
        title = f"ours (solid) and MuJoCo (dashed), RK4 at dt = {cfg.simulation.dt_s:g} s"
        folder.save_figure("validation_overlay.png", figures.figure_validation_overlay(result.overlay, title))
        folder.save_figure("validation_differences.png", figures.figure_validation_differences(
            result.overlay, f"ours - MuJoCo over time, RK4 at dt = {cfg.simulation.dt_s:g} s"))
        folder.write_json("summary.json", result.summary)
    for check in result.checks:
        typer.echo(check["line"])
    passed = sum(c["passed"] for c in result.checks)
    typer.echo(f"{passed}/{len(result.checks)} checks passed; wrote {folder.path}")
    if passed < len(result.checks):
        raise typer.Exit(code=1)


# ---------------------------------------------------------------------------------------------
# The reproduction report (every figure, the paper-versus-ours table, the animation)


@app.command()
def report(
    config: ConfigOption = DEFAULT_CONFIG,
    set_: SetOption = None,
    out: Annotated[str, typer.Option("--out", "-o", help=f"Report {OUT_HELP[4:]}; an existing report "
                                                         "there is continued.")] = "report",
    force: Annotated[bool, typer.Option("--force", help="Replace the folder --out names (even one made by "
                                                        "another command) instead of continuing it.")] = False,
    quick: Annotated[bool, typer.Option("--quick", help="Coarse grids, few seeds, short sweeps (about 15 s).")] = False,
    sweeps: Annotated[Path | None, typer.Option("--sweeps", help="Folder of sweep specs (default: the shipped configs/sweeps).")] = None,
    workers: Annotated[int | None, typer.Option("--workers", "-j", help="Stages run side by side on this many "
                                                "processes (default: one per CPU).")] = None,
    rerun: Annotated[bool, typer.Option("--rerun", help="Run every stage again instead of reusing unchanged ones.")] = False,
) -> None:
    """Figures 3-10, the paper-versus-ours table, an animation: report.html / report.md.

    Each stage (synthesis, workspace, joint space, linearisation, LQG design, the example
    recovery, each sweep) is reused when its config, settings and code are unchanged.
    """
    from . import report as reporting

    if workers is None:
        workers = len(os.sched_getaffinity(0))
    if workers < 1:
        fail(f"--workers must be at least 1 (got {workers})")
    cfg = load(config, set_)
    if quick:
        cfg = load(config, [*(set_ or []), *reporting.quick_overrides(cfg)])
    stages = reporting.report_stages(sweeps or DEFAULT_SWEEPS_DIR)

    def finished(index: int, total: int, record) -> None:
        detail = f": {record.error}" if record.error else ""
        typer.echo(f"[{index:>2}/{total}] {record.name:<30} {record.status:<7} {record.seconds:7.1f} s{detail}")

    with open_run(cfg, out, force, "report", resume=True, resumable=True) as folder:
        outcome = reporting.run_report(cfg, folder, quick=quick, stages=stages, force=rerun, workers=workers,
                                       on_done=finished)
    counts = {status: sum(r.status == status for r in outcome.records) for status in ("ran", "reused", "failed")}
    typer.echo(f"report in {outcome.wall_time:.1f} s ({counts['ran']} ran, {counts['reused']} reused, "
               f"{counts['failed']} failed): {folder.file('report.html')}")
    if counts["failed"]:
        raise typer.Exit(code=1)
