"""``spatialpend sweep ...``, ``benchmark``, ``validate`` and ``report``: the experiment commands.

Each is a thin shell around one library function (sweeps, validate, report), registered on the
app of cli/shell.py; cli/model.py imports this module so that they exist.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Callable

import typer
from typer.core import TyperGroup

from ..config import DEFAULT_CONFIG, DEFAULT_SWEEPS_DIR, ConfigError
from ..cost import MAX_RUN_STEPS, validation_cost
from .shell import (
    FEEDBACK_LAWS,
    INTERRUPTED,
    OUT_HELP,
    ConfigOption,
    ForceOption,
    MaxRunStepsOption,
    OutOption,
    SetOption,
    announce,
    app,
    check_cost,
    check_workers,
    fail,
    feedback_law,
    load,
    open_run,
    progress,
    warn,
)


class SweepCommands(TyperGroup):
    """``spatialpend sweep <command>``: one command per sweeps.SWEEPS entry, looked up when asked for."""

    def list_commands(self, ctx) -> list[str]:
        self._add_registered()
        return super().list_commands(ctx)

    def get_command(self, ctx, name: str):
        self._add_registered()
        return super().get_command(ctx, name)

    def _add_registered(self) -> None:
        from ..sweeps import SWEEPS

        for sweep in SWEEPS.values():
            if sweep.command not in self.commands:
                self.add_command(_sweep_command(sweep), sweep.command)


sweep_app = typer.Typer(cls=SweepCommands, help="Experiment sweeps of section 4 (Figures 6-10 and more); specs in "
                        "configs/sweeps/KIND.yaml.", no_args_is_help=True)
app.add_typer(sweep_app, name="sweep")

SpecOption = Annotated[Path | None, typer.Option("--spec", help="Sweep spec YAML (default: the shipped configs/sweeps/KIND.yaml, KIND the sweep's name with _ for -).")]
BaseConfigOption = Annotated[Path | None, typer.Option("--config", "-c", help="Base config (default: the spec's base_config).")]
ResumeOption = Annotated[bool, typer.Option("--resume", help="Continue the run folder of the same --out, skipping finished chunks.")]
WorkersOption = Annotated[int, typer.Option("--workers", "-j", help="Parallel processes, one batched chunk each.")]
SchedulerOption = Annotated[str | None, typer.Option("--scheduler", help="Dask scheduler address: run the chunks on that cluster.")]
QuickOption = Annotated[bool, typer.Option("--quick", help="Fewer values, seeds and bisection rounds (as report --quick).")]


def _sweep(kind: str, spec_path: Path | None, config: Path | None, set_: list[str] | None, out: str | None,
           force: bool, resume: bool, workers: int, scheduler: str | None, quick: bool, max_run_steps: float,
           adjust: Callable | None = None, options: dict[str, str] | None = None):
    """Load spec and config, run the sweep into its folder with a progress bar, print ours beside the paper's.

    ``adjust(spec) -> spec`` applies command options to the spec (ConfigError for bad ones); ``options``
    maps the spec keys they set to the options as typed (a refusal of the cost names them). Returns the
    sweep's output.
    """
    from .. import sweeps
    from ..sim.advisories import run_warnings
    from ..config import shown_path
    from ..cost import sweep_cost
    from ..sim.compiled_engine import usable_cpus

    check_workers(workers)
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
    estimate = sweep_cost(spec, cfg, workers, options)
    check_cost(estimate, shown_path(spec_path), max_run_steps)
    try:
        with open_run(cfg, out, force, f"sweep-{kind.replace('_', '-')}", resume=resume, resumable=True,
                      same_config=True) as folder:
            announce(estimate, min(workers, usable_cpus()))
            warn(run_warnings(cfg))
            try:
                with progress(f"sweep {kind}", sweeps.sweep_size(spec)) as advance:
                    output = sweeps.run_sweep(spec, cfg, folder, workers=workers, scheduler=scheduler, progress=advance)
            except (ConfigError, ValueError) as exc:   # ValueError: a controller cannot be designed for this plant
                fail(str(exc))
    except KeyboardInterrupt:   # the run folder keeps the finished chunks aside (output/__init__.py)
        typer.echo("interrupted: finished chunks are kept; continue with the same --out and --resume", err=True)
        raise typer.Exit(code=INTERRUPTED) from None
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
                workers: WorkersOption = 1, scheduler: SchedulerOption = None, quick: QuickOption = False,
                max_run_steps: MaxRunStepsOption = MAX_RUN_STEPS) -> None:
        _sweep(sweep.kind, spec, config, set_, out, force, resume, workers, scheduler, quick, max_run_steps)

    single = typer.Typer(add_completion=False, pretty_exceptions_show_locals=False)
    single.command(sweep.command, help=sweep.help)(command)
    return typer.main.get_command(single)


@app.command()
def benchmark(
    controllers: Annotated[str | None, typer.Option("--controllers", help=f"Comma-separated, e.g. {','.join(FEEDBACK_LAWS)} (default: the spec's).")] = None,
    categories: Annotated[str | None, typer.Option("--categories", help="Comma-separated scorecard categories (default: the spec's).")] = None,
    monte_carlo: Annotated[int | None, typer.Option("--monte-carlo", help="Run the Monte Carlo study with N draws per spread instead of the scorecard.")] = None,
    spread: Annotated[str | None, typer.Option("--spread", help="Monte Carlo spreads, comma-separated, each in [0, 0.9] (factor uniform in 1 +- spread).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed of the noise, the pushes and the Monte Carlo draws (default: the spec's; `tune` scores on held-out seeds).")] = None,
    spec: SpecOption = None, config: BaseConfigOption = None, set_: SetOption = None, out: OutOption = None,
    force: ForceOption = False, resume: ResumeOption = False, workers: WorkersOption = 1,
    scheduler: SchedulerOption = None, quick: QuickOption = False, max_run_steps: MaxRunStepsOption = MAX_RUN_STEPS,
) -> None:
    """Robustness scorecard: every controller on its nominal model against plant mismatch, noise and
    random pushes (configs/sweeps/benchmark.yaml); with --monte-carlo, jointly drawn plant parameters."""
    from ..sweeps.benchmark import options_typed, with_options

    options = {"controllers": controllers, "categories": categories, "monte_carlo_runs": monte_carlo, "spreads": spread,
               "seed": seed}
    output = _sweep("benchmark", spec, config, set_, out, force, resume, workers, scheduler, quick, max_run_steps,
                    adjust=lambda s: with_options(s, **options), options=options_typed(**options))
    for line in output.summary.get("score_lines", []):
        typer.echo(line)


# ---------------------------------------------------------------------------------------------
# Cross-check with an independent physics engine (MuJoCo)


@app.command()
def validate(
    config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None, force: ForceOption = False,
    duration: Annotated[float, typer.Option(help="Simulated time of every case, s.")] = 1.0,
    cases: Annotated[int, typer.Option(help="Random initial states (each run open loop and forced).")] = 20,
    controller: Annotated[str, typer.Option(help=f"Closed-loop controller: {' | '.join(FEEDBACK_LAWS)}, or one from "
                                                 "outside (spatialpend controllers).")] = FEEDBACK_LAWS[0],
    seed: Annotated[int, typer.Option(help="Seed of the random states and inputs.")] = 0,
) -> None:
    """Our plant against MuJoCo's, built from the config: open loop, forced, closed loop, A and B at x_e
    (validation.csv, linearisation.csv, PNGs, model.xml, summary.json). Exit 1 if a check fails."""
    import math

    from ..validate import mjcf as mujoco_model

    if not mujoco_model.mujoco_available():
        fail(f"validate needs MuJoCo, an optional extra: {mujoco_model.INSTALL_HINT}")
    from ..sim.advisories import run_warnings
    from ..figures import paper as figures
    from ..sim.outcome import whole_steps
    from ..validate.check import (
        MAX_RUN_STEPS,
        OPEN_LOOP_HORIZON_S,
        ValidationSettings,
        check_modelled,
        closed_loop_cases,
        run_validation,
        validation_size,
    )

    if not (math.isfinite(duration) and duration > 0):
        fail(f"--duration must be a positive number of seconds (got {duration})")
    if cases < 1:
        fail(f"--cases must be at least 1 (got {cases})")
    if seed < 0:
        fail(f"--seed must be a non-negative integer (got {seed})")
    feedback_law(controller)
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
        announce(validation_cost(cfg, settings), 2)     # ours in this process, MuJoCo's in a thread
        try:
            warn(list(dict.fromkeys(m for case in closed_loop_cases(cfg, settings, controller).values()
                                    for m in run_warnings(case))))     # about the closed loops' runs
            if duration > OPEN_LOOP_HORIZON_S:
                warn([f"--duration {duration:g}: the open-loop runs fall and amplify round-off about 8x per 0.5 s "
                      f"(docs/validate.md); beyond about {OPEN_LOOP_HORIZON_S:g} s their differences measure that, not the models"])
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
    compared = [c for c in result.checks if not c["skipped"]]
    passed = sum(c["passed"] for c in compared)
    skipped = len(result.checks) - len(compared)
    typer.echo(f"{passed}/{len(compared)} checks passed" + (f" ({skipped} skipped: the sampled loop is unstable)" if skipped
                                                            else "") + f"; wrote {folder.path}")
    if passed < len(compared):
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
    quick: Annotated[bool, typer.Option("--quick", help="Coarse grids, few seeds, short sweeps (about 25 s on 2 cores).")] = False,
    sweeps: Annotated[Path | None, typer.Option("--sweeps", help="Folder of sweep specs (default: the shipped configs/sweeps).")] = None,
    workers: Annotated[int | None, typer.Option("--workers", "-j", help="Stages run side by side on this many "
                                                "processes (default: one per CPU).")] = None,
    rerun: Annotated[bool, typer.Option("--rerun", help="Run every stage again instead of reusing unchanged ones.")] = False,
    max_run_steps: MaxRunStepsOption = MAX_RUN_STEPS,
) -> None:
    """Figures 3-10, the paper-versus-ours table, an animation: report.html / report.md.

    Each stage (synthesis, workspace, joint space, linearisation, LQG design, the example
    recovery, each sweep) is reused when its config, settings and code are unchanged.
    """
    from .. import report as reporting
    from ..cost import report_cost
    from ..sim.compiled_engine import usable_cpus

    workers = usable_cpus() if workers is None else workers
    check_workers(workers)
    if sweeps is not None and not (sweeps.is_dir() and any(sweeps.glob("*.yaml"))):
        fail(f"--sweeps {sweeps}: not a folder of sweep specs (*.yaml)")
    cfg = load(config, set_)
    if quick:
        cfg = load(config, [*(set_ or []), *reporting.quick_overrides(cfg)])
    stages = reporting.report_stages(sweeps or DEFAULT_SWEEPS_DIR)
    try:
        estimate = report_cost(cfg, stages, quick)
    except ConfigError as exc:
        fail(str(exc))
    check_cost(estimate, "report", max_run_steps)

    def finished(index: int, total: int, record) -> None:
        detail = f": {record.error}" if record.error else ""
        typer.echo(f"[{index:>2}/{total}] {record.name:<30} {record.status:<7} {record.seconds:7.1f} s{detail}")

    try:
        with open_run(cfg, out, force, "report", resume=True, resumable=True) as folder:
            announce(estimate, min(workers, usable_cpus()))
            outcome = reporting.run_report(cfg, folder, quick=quick, stages=stages, force=rerun, workers=workers,
                                           on_done=finished)
    except KeyboardInterrupt:   # finished stages stay in the folder and are reused (output/__init__.py, report/engine.py)
        typer.echo("interrupted: finished stages are kept; the same command again continues the report", err=True)
        raise typer.Exit(code=INTERRUPTED) from None
    counts = {status: sum(r.status == status for r in outcome.records) for status in ("ran", "reused", "failed")}
    typer.echo(f"report in {outcome.wall_time:.1f} s ({counts['ran']} ran, {counts['reused']} reused, "
               f"{counts['failed']} failed): {folder.file('report.html')}")
    if counts["failed"]:
        raise typer.Exit(code=1)
