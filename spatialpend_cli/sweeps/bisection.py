"""Bisection: the largest value a predicate holds for, many problems at once, each round one stage.

Bisection rounds are deterministic given earlier rounds, so a resumed bisection finds its earlier
rounds' chunks again. The impulse helpers at the end are shared by every sweep that bisects on an
impulse (impulse, length).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config
from .cases import Case
from .chunks import ChunkRunner, run_stage
from .specs import BisectingSweepSpec, BisectionSpec

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


@dataclass(frozen=True)
class Threshold:
    """Outcome of one bisection: the predicate held at ``limit`` and failed at ``first_failure``."""

    limit: float
    first_failure: float       # inf if no candidate failed
    bracketed: bool            # False: even ``high`` satisfied the predicate (limit >= high)


def bisection_rounds(low: float, high: float, tolerance: float, points_per_round: int) -> int:
    """Rounds :func:`bisect_threshold` needs at most (the first round includes ``high`` itself)."""
    width, rounds = (high - low) / points_per_round, 1
    while width > tolerance * (1 + 1e-9):
        width, rounds = width / (points_per_round + 1), rounds + 1
    return rounds


def bisect_threshold(predicate_batch: Callable[[np.ndarray, np.ndarray], np.ndarray],
                     low, high, tolerance: float, points_per_round: int = 1) -> list[Threshold]:
    """Largest value satisfying a predicate, for several independent problems at once.

    ``predicate_batch(problems, values)`` gets flat arrays (problem index, candidate value) for every
    active problem and returns a boolean array: True where the value is recovered / acceptable.
    ``low`` (scalar or one per problem) is assumed to satisfy it. The first round tries
    ``points_per_round`` points evenly spaced up to and including ``high`` (so an unbracketed problem
    is detected); later rounds try ``points_per_round`` interior points of the bracket. After each
    round the bracket becomes [last success before the first failure, first failure], so the loop
    ends with ``first_failure - limit <= tolerance`` and the predicate's first switch inside.
    Several points per round cut the bracket by ``points_per_round + 1`` per round, which suits a
    batched simulator: one call evaluates every candidate of every problem.
    """
    lows, highs = np.broadcast_arrays(np.asarray(low, dtype=float), np.asarray(high, dtype=float))
    lows, highs = np.atleast_1d(lows).astype(float).copy(), np.atleast_1d(highs).astype(float).copy()
    n = lows.size
    first_failure = np.full(n, np.inf)
    bracketed = np.ones(n, dtype=bool)
    active = highs - lows > tolerance * (1 + 1e-9)
    first_round = True
    k = points_per_round
    while active.any():
        problems = np.flatnonzero(active)
        fractions = np.arange(1, k + 1) / (k if first_round else k + 1)
        candidates = lows[problems, None] + (highs - lows)[problems, None] * fractions[None, :]
        if first_round:
            candidates[:, -1] = highs[problems]      # exactly ``high``, free of rounding
        ok = np.asarray(predicate_batch(np.repeat(problems, k), candidates.ravel()), dtype=bool).reshape(-1, k)
        for row, p in enumerate(problems):
            fails = np.flatnonzero(~ok[row])
            if fails.size == 0:
                lows[p] = candidates[row, -1]
                if first_round:
                    bracketed[p] = False
                    highs[p] = lows[p]
                continue
            f = fails[0]
            highs[p] = first_failure[p] = candidates[row, f]
            if f > 0:
                lows[p] = candidates[row, f - 1]
        active = highs - lows > tolerance * (1 + 1e-9)
        first_round = False
    return [Threshold(float(lows[p]), float(first_failure[p]), bool(bracketed[p])) for p in range(n)]


def bisect_stage(runner: ChunkRunner, stage: str, problems: Sequence[Mapping[str, Any]],
                 make_case: Callable[[Mapping[str, Any], float], Case], base: Config,
                 spec: BisectingSweepSpec) -> tuple[list[Threshold], pd.DataFrame]:
    """Bisection of each problem, every round's candidates of every problem in one stage of chunks.

    Each problem names its ``criterion`` (a key of ``spec.criteria``). Returns the thresholds and
    the table of every evaluation (labels, ``round``, outcome).
    """
    import pandas as pd

    bisection = spec.bisection
    evaluations: list[pd.DataFrame] = []

    def recovered(problem_index: np.ndarray, values: np.ndarray) -> np.ndarray:
        round_stage = f"{stage}-r{len(evaluations)}"
        cases = [make_case(problems[p], v) for p, v in zip(problem_index, values)]
        table, _ = run_stage(runner, round_stage, cases, base, spec)
        evaluations.append(table.assign(round=len(evaluations)))
        return np.array([status in spec.criteria[criterion]
                         for status, criterion in zip(table["status"], table["criterion"])])

    thresholds = bisect_threshold(recovered, bisection.low, np.full(len(problems), bisection.high),
                                  bisection.tolerance, bisection.points_per_round)
    evaluated = sum(len(t) for t in evaluations)
    runner.advance(bisection_size(bisection, len(problems)) - evaluated)
    return thresholds, pd.concat(evaluations, ignore_index=True)


def bisection_size(bisection: BisectionSpec, n_problems: int) -> int:
    """Upper bound on the runs of a bisection stage (for the progress bar's total)."""
    rounds = bisection_rounds(bisection.low, bisection.high, bisection.tolerance, bisection.points_per_round)
    return rounds * bisection.points_per_round * n_problems


def row_at(table: pd.DataFrame, value_column: str, value: float, **labels) -> pd.Series | None:
    """The evaluation of one problem at one value (the limit's max deviation etc.)."""
    mask = np.isclose(table[value_column], value, rtol=0, atol=1e-12)
    for key, wanted in labels.items():
        mask &= table[key] == wanted
    rows = table[mask]
    return rows.iloc[0] if len(rows) else None


def with_axis_deviation(table: pd.DataFrame) -> pd.DataFrame:
    """Add ``max_deviation_deg``: the max |angle| on the axis the impulse acts on."""
    deviation = np.where(table["axis"] == "alpha", table["max_abs_alpha_deg"], table["max_abs_beta_deg"])
    return table.assign(max_deviation_deg=deviation)


def bisect_impulses(runner: ChunkRunner, problems: Sequence[Mapping[str, Any]],
                    make_case: Callable[[Mapping[str, Any], float], Case], base: Config,
                    spec: BisectingSweepSpec) -> tuple[list[Threshold], pd.DataFrame, pd.DataFrame]:
    """Largest recoverable impulse (mN m) of each problem: thresholds, every evaluation, the limits table."""
    import pandas as pd

    thresholds, evaluations = bisect_stage(runner, "bisection", problems, make_case, base, spec)
    evaluations = with_axis_deviation(evaluations)
    duration = base.disturbance.impulse_duration_s
    limits = pd.DataFrame([limit_row(p, t, evaluations, duration) for p, t in zip(problems, thresholds)])
    return thresholds, evaluations, limits


def limit_row(problem: Mapping[str, Any], threshold: Threshold, evaluations: pd.DataFrame,
              impulse_duration_s: float) -> dict[str, Any]:
    """Limit of one impulse bisection, as peak torque and as angular impulse, with its max deviation."""
    at = row_at(evaluations, "magnitude_mNm", threshold.limit, **problem)
    limit_Nm = threshold.limit * 1e-3
    return {
        **problem,
        "limit_mNm": threshold.limit,
        "limit_Nm": limit_Nm,
        "limit_angular_impulse_Nms": limit_Nm * impulse_duration_s,
        "first_failure_mNm": threshold.first_failure,
        "bracketed": threshold.bracketed,
        "max_deviation_at_limit_deg": float(at["max_deviation_deg"]) if at is not None else math.nan,
        "settling_time_at_limit_s": float(at["settling_time_s"]) if at is not None else math.nan,
    }

