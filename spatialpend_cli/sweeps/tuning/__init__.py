"""`spatialpend tune`: a controller's gains searched against the robustness scorecard with Optuna.

For each controller: an Optuna study (study.py) in the run folder's journal searches its space (space.py:
the registry's tunables, or a space file) for the design of the highest training score (scoring.py: the
scorecard's overall score on the benchmark spec's cases); the configured design and the best trial's are
then scored on held-out seed sets. Outputs: every trial (``trials``), the parameters' importances, the
held-out scorecard of both designs, the summary, and the tuned config (every tuned controller's best
values on the base config). Needs the optional extra ``tune`` (Optuna).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ...config import Config, with_sections
from ...control import Tunable
from ...figures.plots import Plot, drawn_by
from ...output import RunFolder
from ..base import SweepOutput
from ..benchmark import BenchmarkSpec
from . import scoring, study
from .scoring import CONFIGURED, TUNED, Scorecard
from .space import default_values, space_records, with_values

MAX_TRIALS = 100_000
MAX_HELD_OUT = 100
SETTINGS_FILE = "tune.yaml"

# progress(phase, done, total, best): the phase's label ("lqr trials", "lqr held-out"), its count done of
# total, and the best training score so far (None where there is none)
Progress = Callable[[str, int, int, "float | None"], None]


@dataclass(frozen=True)
class TuneSettings:
    """One tuning run: its controllers and their spaces, the training scorecard, trials, held-out sets, seed."""

    controllers: tuple[str, ...]   # as referenced: a built-in's name, an outside one's reference (configs hold it)
    spaces: Mapping[str, tuple[Tunable, ...]]
    spec: BenchmarkSpec            # the training scorecard (its controllers are ignored: each is scored alone)
    trials: int
    held_out: int
    seed: int
    timeout_s: float | None = None
    workers: int = 1

    def record(self) -> dict[str, Any]:
        """What a resumed run must share with the run it continues (the trials, time and workers may change)."""
        return {"controllers": list(self.controllers), "seed": self.seed, "held_out_sets": self.held_out,
                "spaces": {c: space_records(self.spaces[c]) for c in self.controllers},
                "scorecard": self.spec.model_dump(mode="json")}


def tuned_config(base: Config, values: Mapping[str, Mapping[str, float]], controllers: Sequence[str]) -> Config:
    """`base` with every controller's tuned values, running the first of them."""
    merged = {name: value for controller in controllers for name, value in values[controller].items()}
    cfg = with_values(base, merged, "tuned config")
    return with_sections(cfg, {"simulation": {"controller": controllers[0]}}, "tuned config")


def run_tuning(settings: TuneSettings, base: Config, folder: RunFolder, progress: Progress | None = None) -> tuple[SweepOutput, Config]:
    """Every controller's study in ``folder``'s journal, then the held-out scores of both designs: the output
    (tables as figure data, summary) and the tuned config."""
    import pandas as pd

    journal = folder.file(study.JOURNAL)
    study.repair_journal(journal)
    tuned: dict[str, dict[str, float]] = {}
    summaries: dict[str, Any] = {}
    frames: dict[str, list[pd.DataFrame]] = {"trials": [], "importances": [], "held_out": []}
    deadline = None if settings.timeout_s is None else time.time() + settings.timeout_s
    for controller in settings.controllers:
        space = settings.spaces[controller]
        scorecard = Scorecard(settings.spec, base, controller)
        configured = default_values(space, base)
        study.prepare(journal, controller, configured)
        plan = study.StudyPlan(str(journal), controller, tuple(space), settings.trials, deadline, settings.seed, scorecard)

        def trials_done(trials, label=f"{controller} trials") -> None:
            if progress is not None:
                complete = [t.value for t in trials if t.value is not None]
                progress(label, sum(study.finished(t) for t in trials), settings.trials, max(complete, default=None))

        study.optimise(plan, settings.workers, trials_done)
        trials = study.trials_of(journal, controller)
        best = scoring.best_trial(trials)
        tuned[controller] = {**configured, **(best.params if best is not None else {})}
        designs = {CONFIGURED: base, TUNED: with_values(base, tuned[controller], f"tuned {controller}")}
        seeds = scoring.held_out_seeds(settings.spec, settings.held_out)
        label, total = f"{controller} held-out", len(seeds) * (1 + (designs[TUNED] != base))
        done = [0]

        def scored(n: int) -> None:
            done[0] += n
            if progress is not None:
                progress(label, done[0], total, None)

        held = scoring.held_out_table(scorecard, designs, seeds, settings.workers, scored)
        summaries[controller] = scoring.controller_summary(controller, trials, settings.trials, held, tuned[controller])
        frames["trials"].append(scoring.trials_table(controller, trials, [t.name for t in space], settings.spec.categories))
        frames["importances"].append(pd.DataFrame(
            [{"controller": controller, "parameter": name, "importance": value}
             for name, value in study.importances(journal, controller).items()],
            columns=["controller", "parameter", "importance"]))
        frames["held_out"].append(held)
    study.remove_lock(journal)
    tables = {name: pd.concat(parts, ignore_index=True) for name, parts in frames.items()}
    lines = [scoring.summary_line(c, summaries[c]) for c in settings.controllers]
    summary = {
        "command": "tune",
        "objective": "the robustness scorecard's overall score (mean of its categories' scores) on the training "
                     f"cases (the benchmark spec at seed {settings.spec.seed}), on the compiled engine",
        "held_out": f"the same scorecard at seeds {scoring.held_out_seeds(settings.spec, settings.held_out)}: other "
                    "noise realisations and pushes; the plant-factor, lag and delay grids are the same",
        "spread": "largest minus smallest overall score of a design between the held-out seed sets",
        "settings": settings.record() | {"trials": settings.trials, "timeout_s": settings.timeout_s,
                                         "workers": settings.workers},
        "controllers": summaries,
        "score_lines": lines,
    }
    figures = {
        "trials": Plot(tables["trials"], drawn_by("figure_tune_trials", module="tune"),
                       "Training score of every trial, the best so far, and the configured design's."),
        "importances": Plot(tables["importances"], drawn_by("figure_tune_importances", module="tune"),
                            "Each parameter's importance for the training score (PED-ANOVA)."),
        "held_out": Plot(tables["held_out"], drawn_by("figure_tune_held_out", module="tune"),
                         "Held-out scorecard of the configured and the tuned design: mean over the seed sets, "
                         "the bars their range."),
    }
    return SweepOutput({}, summary, figures), tuned_config(base, tuned, settings.controllers)
