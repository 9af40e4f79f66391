"""What the rig sweeps (control_period, delay, quantisation, rig_hold) share: the designs of each
controller as config updates, the recovery test (every disturbance of a set recovered), the
bisection that first checks its lower end, and the values keys of the "On a rig" table.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config
from .bisection import Threshold, bisect_threshold
from .cases import Case, first_replicate_case, merge_updates
from .chunks import ChunkRunner, run_stage
from .specs import SpecModel, SweepSpec

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


class Disturbance(SpecModel):
    """One disturbance of the recovery test (the `disturbance` keys it sets)."""

    alpha0_deg: float = 0.0
    beta0_deg: float = 0.0
    impulse_mNm: float = 0.0
    impulse_axis: str = "alpha"

    @property
    def label(self) -> str:
        if self.impulse_mNm:
            return f"{self.impulse_mNm:g} mN m on {self.impulse_axis}"
        return f"alpha0 {self.alpha0_deg:g} deg" if self.alpha0_deg else f"beta0 {self.beta0_deg:g} deg"


DEFAULT_RECOVERY = [Disturbance(alpha0_deg=3.0), Disturbance(beta0_deg=3.0), Disturbance(impulse_mNm=300.0)]


def designs(controller: str) -> Mapping[str, Mapping[str, Any]]:
    """The controller's designs, name -> config update (its spec's: control.CONTROLLERS)."""
    from ..control import resolve_controller

    return resolve_controller(controller).designs


def design_update(controller: str, design: str) -> dict[str, dict[str, Any]]:
    return merge_updates({"simulation": {"controller": controller}}, designs(controller)[design])


def designs_of(controllers: Sequence[str], wanted: Sequence[str]) -> list[tuple[str, str]]:
    """(controller, design) pairs: each controller's designs among `wanted` (one with a single design: that one)."""
    return [(c, d) for c in controllers for d in designs(c) if d in wanted or len(designs(c)) == 1]


def recovery_cases(spec: SweepSpec, labels: Mapping[str, Any], update: Mapping[str, Mapping[str, Any]],
                   recovery: Sequence[Disturbance]) -> list[Case]:
    """One case per disturbance of the recovery test, each with `update` (replicate 0's seed)."""
    return [first_replicate_case(spec, {**labels, "disturbance": d.label},
                                 merge_updates(update, {"disturbance": d.model_dump()})) for d in recovery]


def bisect_checked(runner: ChunkRunner, stage: str, problems: Sequence[Mapping[str, Any]],
                   cases_at: Callable[[Mapping[str, Any], float], list[Case]], base: Config, spec: SweepSpec,
                   low: float, high: float, tolerance: float, points_per_round: int, statuses: Sequence[str],
                   ) -> tuple[list[Threshold | None], pd.DataFrame]:
    """Bisection on `value` of every problem whose lower end `low` recovers (None for the others).

    Each candidate is judged on all its cases (cases_at(problem, value), labelled with `problem`,
    `value` and the disturbance); every round's candidates of every problem are one stage. Returns
    the thresholds and the table of every evaluation (with `round`).
    """
    import pandas as pd

    evaluations: list[pd.DataFrame] = []

    def judged(problem_index: np.ndarray, values: np.ndarray) -> np.ndarray:
        candidates = [cases_at(problems[p], float(v)) for p, v in zip(problem_index, values)]
        table, _ = run_stage(runner, f"{stage}-r{len(evaluations)}", [c for cs in candidates for c in cs], base, spec)
        evaluations.append(table.assign(round=len(evaluations)))
        ok = table["status"].isin(statuses).to_numpy()          # in case order: candidate by candidate
        return ok.reshape(len(candidates), -1).all(axis=1)

    at_low = judged(np.arange(len(problems)), np.full(len(problems), low))
    holding = np.flatnonzero(at_low)
    thresholds: list[Threshold | None] = [None] * len(problems)
    if holding.size:
        found = bisect_threshold(lambda p, v: judged(holding[p], v), low, np.full(holding.size, high),
                                 tolerance, points_per_round)
        for p, t in zip(holding, found):
            thresholds[p] = t
    return thresholds, pd.concat(evaluations, ignore_index=True)


def limit_columns(threshold: Threshold | None, to_unit: Callable[[float], float], unit: str) -> dict[str, Any]:
    """limit_<unit>, first_failure_<unit> and bracketed of one bisection (NaN limit: fails at the low end)."""
    if threshold is None:
        return {f"limit_{unit}": math.nan, f"first_failure_{unit}": math.nan, "bracketed": True, "holds_at_low": False}
    failure = to_unit(threshold.first_failure) if math.isfinite(threshold.first_failure) else math.inf
    return {f"limit_{unit}": to_unit(threshold.limit), f"first_failure_{unit}": failure,
            "bracketed": threshold.bracketed, "holds_at_low": True}


def drawn_by_rig(name: str, **options: Any) -> Callable[[pd.DataFrame], Any]:
    """``figures_rig.<name>(data, **options)``, matplotlib imported only when a figure is drawn."""
    import pandas as pd

    def draw(data: pd.DataFrame):
        from ..figures import rig as figures_rig

        return getattr(figures_rig, name)(data, **options)
    return draw


def linear_spectral_radius(base: Config, controller: str, design: str, period: float, delay: int) -> float:
    """Spectral radius of the sampled linear loop of the controller's design at `period` with `delay` (its spec's
    sampled_linear_loop hook, control/registry.py), NaN where it has none: below 1, the linearised loop is stable."""
    from ..control import resolve_controller
    from ..control.discrete import spectral_radius
    from .cases import build_config

    spec = resolve_controller(controller)
    if spec.sampled_linear_loop is None or not math.isfinite(period):
        return math.nan
    update = merge_updates(design_update(controller, design), {"simulation": {"control_period_s": period},
                                                               "sensors": {"delay_samples": int(delay)}})
    return spectral_radius(spec.sampled_linear_loop(spec.build(build_config(base, update)), None))
