"""What `spatialpend tune` scores a design on, and the tables of what it found.

The score is the robustness scorecard's overall score (sweeps/benchmark.py: its categories, levels,
spreads and equal weights) of one controller designed on the trial's config, on the compiled engine:

- training cases: the benchmark spec as given (its ``seed``), what every trial is scored on;
- held-out cases: the same spec at ``seed + 1``, ``seed + 2``, ...: other noise realisations (measurement
  and actuator noise seeds) and other random pushes, the same categories. The one-at-a-time plant
  factors, the lags and the delays are a grid, not draws: they are the same in both.

The configured design and the tuned one (the trial best on the training cases) are both scored on every
held-out seed set; the spread of a design's overall score between the sets says how far apart two sets
of draws put the same design, the measure a difference between the two designs must exceed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ...config import Config
from .. import benchmark
from ..benchmark import BenchmarkSpec
from ..chunks import ChunkRunner
from .space import with_values
from .study import INTERRUPTED, TrialOutcome

if TYPE_CHECKING:
    import pandas as pd
    from optuna.trial import FrozenTrial

CONFIGURED, TUNED = "configured", "tuned"


def one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".replace("\n", " ")


@dataclass(frozen=True)
class Scorecard:
    """The scorecard of one controller (the spec's categories and levels, this controller alone); called with
    a trial's parameter values, the TrialOutcome of the design they make on ``base``."""

    spec: BenchmarkSpec
    base: Config
    controller: str

    def scores(self, cfg: Config, seed: int | None = None) -> dict[str, float]:
        """Each category's score and ``overall`` of the design `cfg` makes, on the cases of `seed` (None: the spec's)."""
        spec = self.spec.model_copy(update={"controllers": [self.controller],
                                            **({} if seed is None else {"seed": seed})})
        _, _, table = benchmark.score(spec, cfg, ChunkRunner())
        row = table.iloc[0]
        return {category: float(row[category]) for category in [*spec.categories, "overall"]}

    def __call__(self, values: Mapping[str, float]) -> TrialOutcome:
        start = time.perf_counter()
        try:
            scores = self.scores(with_values(self.base, values, f"tune {self.controller} trial"))
        except (ValueError, ArithmeticError) as exc:   # a design that cannot be made (a failed Riccati solve, ...)
            return TrialOutcome(None, {}, one_line(exc), time.perf_counter() - start)
        overall = scores.pop("overall")
        if not math.isfinite(overall):
            return TrialOutcome(None, scores, "no level of any category was run", time.perf_counter() - start)
        return TrialOutcome(overall, scores, "", time.perf_counter() - start)


def held_out_seeds(spec: BenchmarkSpec, count: int) -> list[int]:
    """The seeds of the held-out sets: the spec's seed + 1, + 2, ..."""
    return [spec.seed + k for k in range(1, count + 1)]


def _scores_with_threads(scorecard: Scorecard, cfg: Config, seed: int, threads: int) -> dict[str, float]:
    from ...sim import compiled_engine

    compiled_engine.set_threads(threads)
    return scorecard.scores(cfg, seed)


def held_out_table(scorecard: Scorecard, designs: Mapping[str, Config], seeds: Sequence[int], workers: int = 1,
                   progress: Callable[[int], None] | None = None) -> pd.DataFrame:
    """One row per design and held-out seed: its category scores and overall. Designs with the same config are
    scored once."""
    import pandas as pd

    unique: dict[str, str] = {}                          # design -> the design whose scores it shares
    for name, cfg in designs.items():
        unique[name] = next((other for other in unique.values() if designs[other] == cfg), name)
    jobs = [(name, seed) for name in dict.fromkeys(unique.values()) for seed in seeds]
    if workers > 1 and len(jobs) > 1:
        from joblib import Parallel, delayed

        from ...sim.compiled_engine import usable_cpus

        threads = max(1, usable_cpus() // min(workers, len(jobs)))
        parallel = Parallel(n_jobs=min(workers, len(jobs)), return_as="generator")
        found = parallel(delayed(_scores_with_threads)(scorecard, designs[name], seed, threads) for name, seed in jobs)
    else:
        found = (scorecard.scores(designs[name], seed) for name, seed in jobs)
    scores = {}
    for job, result in zip(jobs, found):
        scores[job] = result
        if progress is not None:
            progress(1)
    rows = [{"controller": scorecard.controller, "design": name, "seed": seed, **scores[(unique[name], seed)]}
            for name in designs for seed in seeds]
    return pd.DataFrame(rows)


def state_of(trial: FrozenTrial) -> str:
    if trial.user_attrs.get(INTERRUPTED):
        return "interrupted"
    return trial.state.name.lower()


def trials_table(controller: str, trials: Sequence[FrozenTrial], parameters: Sequence[str],
                 categories: Sequence[str]) -> pd.DataFrame:
    """One row per trial: its state, training score and category scores, parameters, time, worker and failure."""
    import pandas as pd

    rows = []
    for trial in trials:
        attrs = trial.user_attrs
        seconds = ((trial.datetime_complete - trial.datetime_start).total_seconds()
                   if trial.datetime_complete and trial.datetime_start else math.nan)
        rows.append({
            "controller": controller, "trial": trial.number, "state": state_of(trial),
            "design": attrs.get("design", "sampled"),
            "training_score": trial.value if trial.value is not None else math.nan,
            **{f"score_{c}": attrs.get(f"score.{c}", math.nan) for c in categories},
            **{name: trial.params.get(name, math.nan) for name in parameters},
            "seconds": seconds, "scorecard_s": attrs.get("scorecard_s", math.nan), "worker": attrs.get("worker"),
            "retry_of": attrs.get("retry_of"), "failure": attrs.get("failure", ""),
        })
    return pd.DataFrame(rows)


def best_trial(trials: Sequence[FrozenTrial]) -> FrozenTrial | None:
    """The complete trial of the highest training score (the earliest of equals: the configured design first)."""
    from optuna.trial import TrialState

    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    return min(complete, key=lambda t: (-t.value, t.number)) if complete else None


def configured_trial(trials: Sequence[FrozenTrial]) -> FrozenTrial | None:
    """The finished trial of the configured design, if it finished."""
    from optuna.trial import TrialState

    return next((t for t in trials if t.user_attrs.get("design") == CONFIGURED
                 and t.state in (TrialState.COMPLETE, TrialState.FAIL) and not t.user_attrs.get(INTERRUPTED)), None)


def spread(values: Sequence[float]) -> float:
    """Largest minus smallest."""
    return float(np.ptp(np.asarray(values, dtype=float))) if len(values) else math.nan


def controller_summary(controller: str, trials: Sequence[FrozenTrial], requested: int, held_out: pd.DataFrame,
                       tuned_values: Mapping[str, float]) -> dict[str, Any]:
    """What the run found for one controller: trials, training scores, the held-out scores of both designs
    per seed set, their means and spreads, and the margin between them."""
    from .study import finished

    best, configured = best_trial(trials), configured_trial(trials)
    per_set = {design: held_out[held_out.design == design].set_index("seed")["overall"] for design in (CONFIGURED, TUNED)}
    means = {design: float(values.mean()) for design, values in per_set.items()}
    spreads = {design: spread(values.to_numpy()) for design, values in per_set.items()}
    margin = means[TUNED] - means[CONFIGURED]
    return {
        "trials_requested": requested,
        "trials_finished": sum(finished(t) for t in trials),
        "trials_failed": sum(state_of(t) == "fail" for t in trials),
        "training_score": {CONFIGURED: configured.value if configured is not None else None,
                           TUNED: best.value if best is not None else None},
        "best_trial": best.number if best is not None else None,
        "tuned_parameters": dict(tuned_values),
        "held_out_seeds": [int(s) for s in per_set[CONFIGURED].index],
        "held_out_overall": {design: {int(seed): float(v) for seed, v in values.items()} for design, values in per_set.items()},
        "held_out_mean": means,
        "held_out_spread": spreads,
        "held_out_margin": margin,
        "margin_beyond_spread": bool(margin > max(spreads.values())),
        "held_out_categories": {design: held_out[held_out.design == design].drop(
            columns=["controller", "design", "seed"]).mean().to_dict() for design in (CONFIGURED, TUNED)},
    }


def summary_line(controller: str, found: Mapping[str, Any]) -> str:
    """One line per controller: training scores, then the held-out means side by side with spread and margin."""
    train = found["training_score"]
    shown = {k: "n/a" if v is None else f"{v:.3f}" for k, v in train.items()}
    best = "" if found["best_trial"] is None else f", trial {found['best_trial']}"
    mean, spreads = found["held_out_mean"], found["held_out_spread"]
    sets = len(found["held_out_seeds"])
    return (f"{controller}: training {shown[CONFIGURED]} -> {shown[TUNED]} (best of {found['trials_finished']} trials"
            f"{best}); held-out over {sets} seed set{'s' if sets > 1 else ''}: configured {mean[CONFIGURED]:.3f}, "
            f"tuned {mean[TUNED]:.3f} ({found['held_out_margin']:+.3f}; spread between sets "
            f"{spreads[CONFIGURED]:.3f} configured, {spreads[TUNED]:.3f} tuned)")
