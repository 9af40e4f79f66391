"""What every ``spatialpend`` command shares: the app, the common options, one-line failure and
warnings, the locked run folder, the progress bar (cli/model.py and cli/experiments.py hold the commands).

Bad input of any kind ends with one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import math
import os
import re
import signal
import sys
import threading
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Callable, Iterator, NoReturn

# The commands only save figures to files: Agg always, whatever MPLBACKEND says (Jupyter sets its
# inline backend, which does not load outside a kernel; a GUI one needs a display).
os.environ["MPLBACKEND"] = "Agg"
# One OpenBLAS thread unless told otherwise: the library's linear algebra is on small matrices (8 x 8
# designs, regressors of a few dozen columns), its parallel work is the compiled kernel's threads and
# the sweeps' processes, and an OpenBLAS pool only spins beside them (0.2 s of CPU in a single
# simulate, taken from its figure workers; identify runs faster without it too).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import typer
import typer.core
from typer import _click  # the click typer vendors: its commands and exceptions

from .. import control    # its names alone: it loads no controller until one is asked for

if TYPE_CHECKING:
    from ..config import Config
    from ..cost import Cost
    from ..output import RunFolder

# typer's rich help labels flags "<bool>" although they take no value (--force true is refused).
_shown_type = typer.core.TyperOption.display_type_rich
typer.core.TyperOption.display_type_rich = lambda self, ctx: None if self.is_flag else _shown_type(self, ctx)

# An absent --help is None, which typer coerces to a bool through pydantic (loading it costs
# `spatialpend COMMAND --help` a third of its time); as False it is taken as it is.
_help_option = _click.core.Command.get_help_option


def _help_option_false_when_absent(self, ctx):
    option = _help_option(self, ctx)
    if option is not None and option.default is None:
        option.default = False
    return option


_click.core.Command.get_help_option = _help_option_false_when_absent


MAX_ECHOED_WORD = 200     # characters of one word of a message (a name, path or value as typed) shown whole
MAX_MESSAGE = 2000


def bounded(message: str) -> str:
    """``message`` with every word longer than MAX_ECHOED_WORD cut to its start and its length, and at most
    about MAX_MESSAGE characters: what a user typed (a 100 000-character key, path or name) is echoed in a
    few hundred characters, whichever message quotes it."""
    message = re.sub(r"\S{%d,}" % (MAX_ECHOED_WORD + 1), _cut_word, message)
    return message if len(message) <= MAX_MESSAGE else f"{message[:MAX_MESSAGE // 2]}... ({len(message)} characters)"


def _cut_word(found: re.Match) -> str:
    word = found.group()
    core = word.rstrip(")]}:;,.'\"")          # the message's own punctuation after it stays
    return f"{core[:60]}... ({len(core)} characters){word[len(core):]}"


@contextmanager
def _one_line_usage_errors() -> Iterator[None]:
    """A bad option, argument or command as one line (typer draws a box of six): what is wrong, where help is."""
    try:
        yield
    except _click.ClickException as error:
        if isinstance(error, _click.exceptions.NoArgsIsHelpError):   # no arguments: the help (rich has printed it)
            if error.format_message():
                typer.echo(error.format_message(), err=True)
        else:
            message = " ".join(error.format_message().split())
            context = getattr(error, "ctx", None)
            where = f" (see {context.command_path} --help)" if context is not None else ""
            typer.echo(f"error: {bounded(message)}{where}", err=True)
        raise typer.Exit(code=error.exit_code) from None


class _Commands(typer.core.TyperGroup):
    """The root command. Every command's parsing happens within its make_context or invoke, so usage
    errors are caught here: typer's own handler would load its rich formatting (rich.markdown) first."""

    def make_context(self, *args, **kwargs):
        with _one_line_usage_errors():
            return super().make_context(*args, **kwargs)

    def invoke(self, ctx):
        with _one_line_usage_errors():
            return super().invoke(ctx)


INTERRUPTED = 130    # the exit code of a command stopped by Ctrl-C or SIGTERM


class _App(typer.Typer):
    """The command line: an interrupted command, once it has cleaned up, leaves at once (the
    interpreter's teardown of numba, scipy and pandas alone takes a second or more)."""

    def __call__(self, *args, **kwargs):
        try:
            return super().__call__(*args, **kwargs)
        except SystemExit as done:
            if done.code == INTERRUPTED:
                _leave_now(INTERRUPTED)
            raise


def _leave_now(code: int) -> NoReturn:
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code)


def main() -> None:
    """The console command `spatialpend` (the package's entry point): the app, and then, once nothing is
    left to wait for (finished_alone), out without the interpreter's teardown (0.2-0.5 s after a single
    simulate). Called from Python, app() itself ends in SystemExit as any click command does."""
    try:
        app()
    except SystemExit as done:
        if isinstance(done.code, int) and finished_alone():
            _leave_now(done.code)
        raise


def finished_alone() -> bool:
    """No child process (running or not yet reaped: a sweep's pool of workers, say) and no thread but
    daemons: the files are written and closed, so leaving without the teardown loses nothing. The
    check reaps nothing (WNOWAIT: a child's status stays for whoever waits for it); where waitid is
    missing (macOS) the teardown runs."""
    if any(thread is not threading.main_thread() and not thread.daemon for thread in threading.enumerate()):
        return False
    if not hasattr(os, "waitid"):
        return False
    try:
        os.waitid(os.P_ALL, 0, os.WEXITED | os.WNOHANG | os.WNOWAIT)
    except ChildProcessError:
        return True
    return False


app = _App(
    cls=_Commands,
    help="Reproduce, check and extend 'Design and control of spatial inverted pendulum with two "
    "degrees of freedom': kinematics, GA synthesis, dynamics, SOSMC and LQG control, sweeps, report. "
    "Results go under results/ in the current folder (output.results_dir); the default configs ship "
    "with the package (spatialpend config path), and a config of yours can start with 'extends: default.yaml'.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
    add_completion=False,
)


def _interrupt(signum, frame) -> NoReturn:
    raise KeyboardInterrupt


def _sigterm_handler(handler) -> None:
    """Set SIGTERM's handler in the process that set ours (from its main thread, as signal requires)."""
    if os.getpid() == _sigterm_pid and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


# A process forked while ours is set (the output workers, the report's stages) is born with the
# default SIGTERM: a Python handler would lose a SIGTERM that arrives before the child's interpreter
# has settled (CPython clears pending signals after a fork), and the child would never end.
_sigterm_pid: int | None = None
os.register_at_fork(before=lambda: _sigterm_handler(signal.SIG_DFL), after_in_parent=lambda: _sigterm_handler(_interrupt))


@app.callback()
def _process_setup() -> None:
    """The library's warnings (such as the compiled engine's notices) as one line each on stderr;
    SIGTERM ends a command as Ctrl-C does (a failed run leaves nothing, an interrupted sweep keeps its chunks)."""
    warnings.showwarning = lambda message, category, *args, **kwargs: typer.echo(
        f"{'note' if category.__name__ == 'EngineNotice' else 'warning'}: {message}", err=True)
    global _sigterm_pid
    if threading.current_thread() is threading.main_thread():
        _sigterm_pid = os.getpid()
        signal.signal(signal.SIGTERM, _interrupt)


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
BUILT_IN_CONTROLLERS = control.BUILT_IN_NAMES    # for help texts that load no controller (tests/test_startup.py)
FEEDBACK_LAWS = control.FEEDBACK_BUILT_INS
MAX_WORKERS = 1024     # processes or Dask tasks at once; more is a typing error, not a cluster
MaxRunStepsOption = Annotated[float, typer.Option(
    "--max-run-steps", help="Refuse a command of more run-steps (RK4 steps summed over runs) than this "
                            "(docs/input-and-run-folders.md).")]


def fail(message: str) -> NoReturn:
    """End the command with one line on stderr and exit code 2 (its echoes of the input bounded)."""
    typer.echo(f"error: {bounded(message)}", err=True)
    raise typer.Exit(code=2)


def feedback_law(reference: str):
    """The registry spec of `--controller reference` (control.resolve_controller), refused in one line if
    it cannot be resolved or is `none` (a command that needs a feedback law)."""
    from ..control import CONTROLLERS, ControllerError, resolve_controller

    try:
        spec = resolve_controller(reference)
    except ControllerError as exc:
        fail(f"--controller {reference}: {exc}")
    if spec.name == control.OPEN_LOOP:
        laws = ", ".join(c for c in CONTROLLERS if c != control.OPEN_LOOP)
        fail(f"--controller {reference}: choose a feedback law ({laws})")
    return spec


def load(config: Path, overrides: list[str] | None, options: dict[str, list[str]] | None = None) -> Config:
    """The validated config, or a one-line error (config.load_config: ``options`` as typed -> assignments)."""
    from ..config import ConfigError, load_config

    try:
        return load_config(config, overrides or [], options)
    except ConfigError as exc:
        fail(str(exc))


def check_cost(estimate: Cost, source: str, max_run_steps: float) -> None:
    """Refuse work over the caps in one line (cost.py), before anything is allocated."""
    from .. import cost

    if not (math.isfinite(max_run_steps) and max_run_steps > 0):
        fail(f"--max-run-steps must be a positive number (got {max_run_steps:g})")
    try:
        cost.check(estimate, source, max_run_steps)
    except cost.CostError as exc:
        fail(str(exc))


def announce(estimate: Cost, cpus: int = 1) -> None:
    """Long work's estimate (run-steps and time) on stderr, as it starts."""
    from .. import cost

    if estimate.seconds(cpus) > cost.LONG_WORK_S:
        typer.echo(cost.estimate_line(estimate, cpus), err=True)


def check_workers(workers: int) -> None:
    """--workers within [1, MAX_WORKERS]."""
    from ..config.safe_yaml import excerpt

    if not 1 <= workers <= MAX_WORKERS:
        fail(f"--workers must be between 1 and {MAX_WORKERS} (got {excerpt(workers)})")


def warn(messages: list[str]) -> None:
    """Settings that are valid but cannot give a meaningful run: one line each on stderr; the run goes on."""
    for message in messages:
        typer.echo(f"warning: {bounded(message)}", err=True)


@contextmanager
def open_run(cfg: Config, out: str | None, force: bool, command: str, resume: bool = False,
             resumable: bool = False, same_config: bool = False) -> Iterator[RunFolder]:
    """Lock the run folder for the command's life and write the resolved config first.

    The folder appears (complete) when the block ends without error; a failed command leaves
    nothing (output/__init__.py). The lock is taken first, so a second writer fails before any work.
    With ``same_config``, a folder continued (``--resume``) must hold this very config: its
    finished chunks would otherwise be mixed with the new config's.
    """
    from ..config import inside_installed_package
    from ..output import RunFolder, RunFolderError

    if inside_installed_package(cfg.output.results_dir):
        fail(f"output.results_dir {cfg.output.results_dir}: inside the installed spatialpend package; set "
             "it to a folder of yours")
    try:
        folder = RunFolder.create(cfg.output.results_dir, out, command=command, force=force, resume=resume,
                                  resumable=resumable)
    except RunFolderError as exc:
        fail(str(exc))
    with folder:
        if same_config and folder.has("config.yaml"):
            _refuse_other_config(cfg, folder)
        folder.write_config(cfg)
        yield folder


def _refuse_other_config(cfg: Config, folder: RunFolder) -> None:
    from ..config import ConfigError, first_difference
    from ..config.safe_yaml import read_yaml_file

    try:
        kept = read_yaml_file(folder.file("config.yaml"), str(folder.file("config.yaml")))
    except ConfigError as exc:
        fail(str(exc))
    key = first_difference(cfg.model_dump(mode="json"), kept)
    if key is not None:
        fail(f"{folder.path}: --resume with another config than the folder's (first difference: {key}); use the "
             "same config, or --force to start afresh")


def _bars(note: bool = False):
    """The progress display: description, bar, done / total, elapsed, ETA (and a note after them)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        *([TextColumn("{task.fields[note]}")] if note else []),
    )
    return Progress(*columns, transient=False)


@contextmanager
def progress(description: str, total: int) -> Iterator[Callable[[int], None]]:
    """A progress bar (done / total, ETA); yields ``advance(n)`` for the library's callback."""
    with _bars() as bar:
        task = bar.add_task(description, total=total)
        yield lambda n=1: bar.advance(task, n)


@contextmanager
def phase_progress() -> Iterator[Callable[[str, int, int, str], None]]:
    """One progress bar per phase of a command, each made when the phase first reports; yields
    ``update(phase, done, total, note)`` (the note follows the bar: the best score so far, say)."""
    with _bars(note=True) as bars:
        tasks: dict[str, object] = {}

        def update(phase: str, done: int, total: int, note: str = "") -> None:
            if phase not in tasks:
                tasks[phase] = bars.add_task(phase, total=total, note=note)
            bars.update(tasks[phase], completed=done, total=total, note=note)

        yield update
