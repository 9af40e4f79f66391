"""``spatialpend tune``: controller gains searched against the robustness scorecard with Optuna (sweeps/tuning/).

A thin shell: it reads the benchmark spec, the config and the search space, refuses what cannot run, opens
the run folder (its journal holds the study, so ``--resume`` continues it), calls sweeps.tuning.run_tuning
with a progress bar per phase, and writes trials.csv, the figures, summary.json and tuned.yaml.
"""

from __future__ import annotations

import math
import shlex
from pathlib import Path
from typing import Annotated

import typer

from ..config import DEFAULT_SWEEPS_DIR, ConfigError
from ..cost import MAX_RUN_STEPS
from .shell import (
    FEEDBACK_LAWS,
    INTERRUPTED,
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
    open_run,
    phase_progress,
    warn,
)

MAX_TIMEOUT_S = 30 * 86400.0
MAX_SEED = 2**32 - 1


@app.command()
def tune(
    controller: Annotated[list[str] | None, typer.Option(
        "--controller", help=f"Controller to tune (repeatable; default {FEEDBACK_LAWS[0]}; {', '.join(FEEDBACK_LAWS)} "
                             "or one from outside that declares tunables).")] = None,
    trials: Annotated[int, typer.Option("--trials", help="Finished trials per controller (the configured design is "
                                                         "the first).")] = 60,
    workers: Annotated[int, typer.Option("--workers", "-j", help="Processes working on each study at once.")] = 1,
    timeout: Annotated[float | None, typer.Option("--timeout", help="Start no trial after this many seconds "
                                                                    "(--resume continues).")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the sampler (TPE).")] = 0,
    held_out: Annotated[int, typer.Option("--held-out", help="Held-out seed sets the configured and the tuned "
                                                             "design are scored on.")] = 3,
    space: Annotated[Path | None, typer.Option("--space", help="Search space YAML (parameter: {low, high, log}); "
                                                               "default: the controller's registry tunables.")] = None,
    spec: Annotated[Path | None, typer.Option("--spec", help="Benchmark spec of the scorecard (default: the "
                                                             "shipped configs/sweeps/benchmark.yaml).")] = None,
    config: Annotated[Path | None, typer.Option("--config", "-c", help="Base config (default: the spec's "
                                                                       "base_config).")] = None,
    set_: SetOption = None, out: OutOption = None, force: ForceOption = False,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the study of the same --out (a stopped or "
                                                          "killed run, or one that asks for more trials).")] = False,
    quick: Annotated[bool, typer.Option("--quick", help="The scorecard's --quick levels, seeds and pushes.")] = False,
    max_run_steps: MaxRunStepsOption = MAX_RUN_STEPS,
) -> None:
    """Tune a controller's gains against the robustness scorecard (configs/sweeps/benchmark.yaml) with Optuna:
    trials scored on the training cases, the best design and the configured one scored on held-out seed sets.
    Writes trials.csv, trials.png, importances.png, held_out.png, summary.json and tuned.yaml."""
    from importlib.util import find_spec

    if find_spec("optuna") is None:
        fail("tune needs Optuna, an optional extra: pip install 'spatialpend[tune]'")
    from .. import sweeps
    from ..config import shown_path
    from ..cost import tune_cost
    from ..sweeps import tuning
    if not 1 <= trials <= tuning.MAX_TRIALS:
        fail(f"--trials must be a whole number from 1 to {tuning.MAX_TRIALS:,} (got {trials})")
    check_workers(workers)
    if timeout is not None and not (math.isfinite(timeout) and 0 < timeout <= MAX_TIMEOUT_S):
        fail(f"--timeout must be a number of seconds in (0, {MAX_TIMEOUT_S:g}] (got {timeout:g})")
    if not 0 <= seed <= MAX_SEED:
        fail(f"--seed must be a whole number from 0 to {MAX_SEED} (got {seed})")
    if not 1 <= held_out <= tuning.MAX_HELD_OUT:
        fail(f"--held-out must be a whole number from 1 to {tuning.MAX_HELD_OUT} (got {held_out})")
    if force and resume:
        fail("--force and --resume exclude each other")
    names = list(dict.fromkeys(controller or [FEEDBACK_LAWS[0]]))
    specs = [feedback_law(name) for name in names]
    for i, first in enumerate(specs):
        for second in specs[i + 1:]:
            shared = sorted(set(first.sections) & set(second.sections))
            if shared:
                fail(f"--controller {first.name} and {second.name} share the config section {shared[0]}: their tuned "
                     "values would overwrite each other in tuned.yaml; tune them in separate runs")
    spec_path = spec or DEFAULT_SWEEPS_DIR / "benchmark.yaml"
    try:
        scorecard = sweeps.load_spec(spec_path, expected_kind="benchmark")
        if scorecard.monte_carlo is not None:
            raise ConfigError(f"{shown_path(spec_path)}: monte_carlo: tune scores the scorecard; give a spec "
                              "without monte_carlo")
        if quick:
            scorecard = type(scorecard).model_validate({**scorecard.model_dump(), **sweeps.quick_sweep_update(scorecard)})
        cfg = sweeps.load_base_config(spec_path, scorecard, config, [*(set_ or []), "simulation.engine=compiled"])
        cfg = tuning.space.with_controller_sections(cfg, specs, f"{shown_path(spec_path)}: --controller")
        if space is not None:
            found = tuning.space.read_space_file(space, specs, cfg)
        else:
            found = {s.name: tuning.space.check_space(s.tunables, cfg, s, f"--controller {s.name}") for s in specs}
        for s in specs:
            s.build(cfg)                # the configured design must be made before any trial
    except (ConfigError, ValueError) as exc:   # ValueError: the configured design cannot be made for this plant
        fail(str(exc))
    # each controller as referenced (an outside one's reference as typed: what tuned.yaml and the spec must hold)
    spaces = {name: found[s.name] for name, s in zip(names, specs)}
    settings = tuning.TuneSettings(tuple(names), spaces, scorecard, trials, held_out, seed, timeout, workers)
    scorecards = trials + 2 * held_out
    estimate = tune_cost(scorecard, cfg, len(specs), scorecards, workers,
                         f"--trials {trials} and --held-out {held_out} ({scorecards} scorecards per controller)")
    check_cost(estimate, shown_path(spec_path), max_run_steps)
    try:
        with open_run(cfg, out, force, "tune", resume=resume, resumable=True, same_config=True) as folder:
            try:
                tuning.study.check_journal(folder.file(tuning.study.JOURNAL))
                _same_settings(folder, settings)
            except ConfigError as exc:
                fail(str(exc))
            folder.write_text(tuning.SETTINGS_FILE, _settings_yaml(settings))
            from ..sim.compiled_engine import usable_cpus

            announce(estimate, min(workers, usable_cpus()))
            from ..sim.advisories import run_warnings

            warn(run_warnings(cfg))
            with phase_progress() as update:
                def shown(phase: str, done: int, total: int, best: float | None) -> None:
                    update(phase, done, total, "" if best is None else f"best {best:.3f}")

                try:
                    output, tuned = tuning.run_tuning(settings, cfg, folder, shown)
                except ConfigError as exc:
                    fail(str(exc))
            typed = _reproduce_options(spec, quick, set_)
            output.summary["reproduce"] = {
                c: [f"spatialpend benchmark --config {folder.path / 'tuned.yaml'} --controllers {shlex.quote(c)} --seed {k}{typed}"
                    for k in output.summary["controllers"][c]["held_out_seeds"]] for c in settings.controllers}
            sweeps.write_output(folder, scorecard, output)
            from ..config import dump_config

            folder.write_text("tuned.yaml", dump_config(tuned, header=_tuned_header(output.summary)))
    except KeyboardInterrupt:   # the journal keeps every finished trial (output/__init__.py: the folder is kept)
        typer.echo("interrupted: finished trials are kept; continue with the same --out and --resume", err=True)
        raise typer.Exit(code=INTERRUPTED) from None
    for line in output.summary["score_lines"]:
        typer.echo(line)
    typer.echo(f"wrote {folder.path} (reproduce a held-out score: {output.summary['reproduce'][settings.controllers[0]][0]})")


def _settings_yaml(settings) -> str:
    import yaml

    return "# what this tuning run searches and scores on (a --resume must share it)\n" + yaml.safe_dump(
        settings.record(), sort_keys=False)


def _same_settings(folder, settings) -> None:
    """On a run folder being continued: refuse other settings than the ones its study was made with."""
    from ..config import first_difference
    from ..config.safe_yaml import read_yaml_file
    from ..sweeps.tuning import SETTINGS_FILE

    if not folder.has(SETTINGS_FILE):
        return
    kept = read_yaml_file(folder.file(SETTINGS_FILE), str(folder.file(SETTINGS_FILE)))
    key = first_difference(_as_written(settings.record()), kept)
    if key is not None:
        raise ConfigError(f"{folder.path}: --resume with other tuning settings than the folder's (first difference: "
                          f"{key}); use the same ones, or --force to start afresh")


def _as_written(record: dict) -> dict:
    import yaml

    return yaml.safe_load(yaml.safe_dump(record, sort_keys=False))


def _reproduce_options(spec: Path | None, quick: bool, set_: list[str] | None) -> str:
    """The benchmark options that give the held-out cases this run scored on, as typed."""
    options = ([f"--spec {shlex.quote(str(spec))}"] if spec is not None else []) + (["--quick"] if quick else [])
    options += [f"--set {shlex.quote(assignment)}" for assignment in set_ or []]
    return "".join(f" {option}" for option in options)


def _tuned_header(summary: dict) -> str:
    lines = ["tuned by `spatialpend tune`: every tuned controller's best trial (its values below), on this run's config"]
    for controller, found in summary["controllers"].items():
        lines.append(f"{controller}: " + ", ".join(f"{k} = {v:.6g}" for k, v in found["tuned_parameters"].items()))
    return "\n".join([*lines, *summary["score_lines"]])
