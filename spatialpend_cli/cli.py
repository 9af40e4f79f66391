"""The ``spatialpend`` command line: parse, load the config, call the library, write results.

Nothing here computes anything; each command is a thin shell around one library function. Bad
input of any kind ends with one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Callable, Iterator, NoReturn

os.environ.setdefault("MPLBACKEND", "Agg")

import typer

from .config import DEFAULT_CONFIG, Config, ConfigError, dump_config, load_config
from .results import RunFolder, RunFolderError

app = typer.Typer(
    help="Reproduce, check and extend 'Design and control of spatial inverted pendulum with two "
    "degrees of freedom': kinematics, GA synthesis, dynamics, SOSMC and LQG control, sweeps, report.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
    add_completion=False,
)
config_app = typer.Typer(help="Inspect configurations.", no_args_is_help=True)
app.add_typer(config_app, name="config")

ConfigOption = Annotated[
    Path,
    typer.Option("--config", "-c", help="YAML config file (units in the key names).", show_default=True),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", "-s", help="Override one key, e.g. --set mechanism.L2_mm=120 (repeatable)."),
]
OutOption = Annotated[
    str | None,
    typer.Option("--out", "-o", help="Run folder name under output.results_dir (or a path); default: command + time."),
]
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


def open_run(cfg: Config, out: str | None, force: bool, command: str, resume: bool = False) -> RunFolder:
    """Create the run folder and write the resolved config into it first."""
    try:
        folder = RunFolder.create(cfg.output.results_dir, out, command=command, force=force, resume=resume)
    except RunFolderError as exc:
        fail(str(exc))
    folder.write_config(cfg)
    return folder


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


# ---------------------------------------------------------------------------------------------
# Section 2: workspace (Figure 3), joint space (Figure 4), GA synthesis (eq 5)


def _mm(values) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ") mm"


@app.command()
def workspace(config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None,
              force: ForceOption = False) -> None:
    """Figure 3: pivot points O_j over the input grid, their density and LCI (points.csv, density.csv, PNG)."""
    from . import figures
    from .mechanism import workspace_tables

    cfg = load(config, set_)
    folder = open_run(cfg, out, force, "workspace")
    tables = workspace_tables(cfg)
    s = tables.summary
    folder.write_csv("points.csv", tables.points)
    folder.write_csv("density.csv", tables.density)
    folder.save_figure("fig3_workspace.png", figures.figure_workspace(
        tables.density, f" (L = {_mm(s['link_lengths_mm'])})", s["equilibrium_pivot_mm"]))
    folder.write_json("summary.json", s)
    typer.echo(f"workspace of L = {_mm(s['link_lengths_mm'])}: {s['reachable_points']} reachable pivot points, "
               f"{s['occupied_area_mm2']:.0f} mm^2 covered, mean LCI {s['lci_mean']}")
    typer.echo(f"wrote {folder.path}")


@app.command()
def jointspace(config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None,
               force: ForceOption = False) -> None:
    """Figure 4: the (theta2, s5) plane marked reachable / unreachable / near-singular (CSV, PNG, summary.json)."""
    from . import figures
    from .mechanism import jointspace_tables

    cfg = load(config, set_)
    folder = open_run(cfg, out, force, "jointspace")
    tables = jointspace_tables(cfg)
    s = tables.summary
    folder.write_csv("jointspace.csv", tables.joint)
    folder.save_figure("fig4_jointspace.png", figures.figure_jointspace(tables.joint, f" (L = {_mm(s['link_lengths_mm'])})"))
    folder.write_json("summary.json", s)
    typer.echo(f"reachable fraction {s['reachable_fraction']:.4f}, near-singular {s['near_singular_fraction']:.4f}: "
               f"{s['statement']}")
    typer.echo(f"wrote {folder.path}")


@app.command()
def synth(config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None,
          force: ForceOption = False) -> None:
    """Section 2.2: GA link synthesis with the fitness of eq 5 (generations.csv, convergence PNG, summary.json)."""
    from . import figures
    from .mechanism import synth_tables

    cfg = load(config, set_)
    folder = open_run(cfg, out, force, "synth")
    with progress("GA generations", cfg.synthesis.generations) as advance:
        tables = synth_tables(cfg, advance)
    s = tables.summary
    folder.write_csv("generations.csv", tables.history)
    folder.save_figure("ga_convergence.png", figures.figure_ga_convergence(tables.history, s["paper"]["fitness"]))
    folder.write_json("summary.json", s)
    typer.echo(f"best L = {_mm(s['best_lengths_mm'].values())}, f = {s['best']['fitness']:.6g} "
               f"(T = {s['best']['T']:.0f}, eta = {s['best']['eta']:.1f}, reachable {s['best']['reachable_fraction']:.4f})")
    typer.echo(f"paper's L = {_mm(s['paper_lengths_mm'].values())}, f = {s['paper']['fitness']:.6g} "
               f"(T = {s['paper']['T']:.0f}, eta = {s['paper']['eta']:.1f}); best / paper = {s['best_over_paper_fitness']:.3g}")
    typer.echo(f"wrote {folder.path}")
