"""Helpers the sweep kinds share to summarise their tables: the ours-versus-paper rows, the
report notes on bisection limits, and the thinning of value lists for ``--quick``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd


def comparison(quantity: str, ours: float, paper: float | None, unit: str) -> dict[str, Any]:
    """One line of the ours-versus-paper table (ratio ours / paper)."""
    ratio = ours / paper if paper not in (None, 0) and np.isfinite(ours) else None
    return {"quantity": quantity, "ours": ours, "paper": paper, "ratio": ratio, "unit": unit}


def two_round_bisection(bisection) -> dict[str, Any]:
    """The tolerance that two rounds of the bisection reach (never finer than the spec's)."""
    k = bisection.points_per_round
    two_rounds = (bisection.high - bisection.low) / k / (k + 1)
    return {**bisection.model_dump(), "tolerance": max(two_rounds * (1 + 1e-6), bisection.tolerance)}


def every_other(values: Sequence[float], keep: Sequence[float] = ()) -> list[float]:
    return sorted({*values[::2], values[-1], *(v for v in keep if v in values)})


def yes_no(flag: bool) -> str:
    """The verdict word a claim's value starts with (compare() reads it)."""
    return "yes" if flag else "no"


def limit_of(limits: pd.DataFrame, column: str, **labels) -> float | None:
    rows = limits
    for key, value in labels.items():
        rows = rows[rows[key] == value]
    return float(rows[column].iloc[0]) if len(rows) else None


def bracket_notes(limits: pd.DataFrame, column: str, unit: str) -> list[str]:
    return [f"{r['controller']} {r.get('axis', '')} ({r['criterion']}): limit {r[column]:g} {unit} is the bracket's top "
            "(never failed below it); raise the spec's bisection.high" for r in limits.to_dict("records") if not r["bracketed"]]


def primary(limits: pd.DataFrame, spec) -> pd.DataFrame:
    """The limits under the spec's first criterion ("stabilised": back upright by the end, the paper's reading)."""
    return limits[limits["criterion"] == spec.primary_criterion]


def other_criteria_notes(limits: pd.DataFrame, spec, column: str, unit: str, labels: Sequence[str]) -> list[str]:
    """One line per limit under the spec's other criteria (e.g. "survived": no fall, maybe unsettled)."""
    others = limits[limits["criterion"] != spec.primary_criterion]
    return [f"under the '{r['criterion']}' criterion (statuses {', '.join(spec.criteria[r['criterion']])}): "
            f"{' '.join(str(r[k]) for k in labels)}: limit {r[column]:.4g} {unit}" for r in others.to_dict("records")]

