"""What the report leads with: counts, causes and the largest differences, read off the headline table.

Pure functions of the headline table (:func:`headlines.headline_table`) and the stages' values;
nothing is computed anew. A row *agrees* when its comment is ``agrees``, has *no value* when the
run gave none, and otherwise *differs* for the reason its comment gives (the NOTES items), so
differing rows are grouped by that comment.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from .headlines import MATRICES, MatrixHeadlines

AGREES, DIFFERS, NO_VALUE = "agrees", "differs", "no value"
KINDS = ("number", "claim", "setup")


def row_kind(key: str) -> str:
    """``claim`` (a yes/no claim), ``setup`` (the runs' set-up) or ``number``."""
    prefix = key.split(".", 1)[0]
    return prefix if prefix in ("claim", "setup") else "number"


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def row_status(row: Mapping[str, Any]) -> str:
    if _missing(row["ours"]):
        return NO_VALUE
    return AGREES if row["comment"] == "agrees" else DIFFERS


@dataclass
class Cause:
    """Differing rows that share one reason (the comment, citing NOTES items)."""

    why: str
    keys: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=lambda: {kind: 0 for kind in KINDS})

    @property
    def notes_items(self) -> list[int]:
        return sorted({int(n) for group in re.findall(r"NOTES ([\d, ]+)", self.why) for n in re.findall(r"\d+", group)})


@dataclass
class Findings:
    """``counts[kind][status]``, the causes of the differing numbers and claims (most rows first) and
    the key differences."""

    counts: dict[str, dict[str, int]]
    causes: list[Cause]
    key_differences: list[str]
    missing: list[str]  # comments of the rows without a value (a stage failed or gave none)


def _times(factor: float) -> str:
    return f"{factor:,.0f}" if factor >= 1000 else f"{factor:.3g}"


def _ratio_text(ratio: float) -> str:
    if ratio < 0:
        return f"the opposite sign, {_times(abs(ratio))} times the size"
    return f"{_times(ratio)} times the paper's"


def format_value(value: Any) -> str:
    """A table cell: 4 significant digits, yes/no, or a dash for no value."""
    if _missing(value):
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return f"{value:.4g}"
    return str(value)


def _number_sentence(row: Mapping[str, Any], others: int) -> str:
    unit = "" if row["unit"] in ("", "SI") else f" {row['unit']}"
    ratio = row["ratio"]
    size = f" ({_ratio_text(ratio)})" if not _missing(ratio) else ""
    more = f"; {others} more number{'s' if others > 1 else ''} differ for the same reason" if others else ""
    quantity = row["quantity"][:1].upper() + row["quantity"][1:]
    return (f"{quantity} (§{row['section']}): ours {format_value(row['ours'])}{unit}, the paper's "
            f"{format_value(row['paper'])}{unit}{size}{more}.")


def _claim_sentence(row: Mapping[str, Any]) -> str:
    return f"The paper finds “{row['quantity']}” (§{row['section']}); we find {row['ours']}."


def _how_far(row: Mapping[str, Any]) -> float:
    """How far ours is from the paper's: |log10 ratio|, a sign flip counted as at least a factor of 10."""
    ratio = row["ratio"]
    if _missing(ratio):
        return 1.0  # a printed zero we do not reproduce
    return max(abs(math.log10(abs(ratio))) if ratio else math.inf, 1.0 if ratio < 0 else 0.0)


def key_differences(rows: Sequence[Mapping[str, Any]], limit: int = 4) -> list[str]:
    """The ``limit`` largest differences, a sentence each: every differing claim (the paper's
    conclusions) first, then per cause its number furthest from the paper's, furthest first."""
    differing = [r for r in rows if row_status(r) == DIFFERS and row_kind(r["key"]) != "setup"]
    chosen = [(_claim_sentence(r), r["comment"]) for r in differing if row_kind(r["key"]) == "claim"]
    by_cause: dict[str, list[Mapping[str, Any]]] = {}
    for r in differing:
        if row_kind(r["key"]) == "number":
            by_cause.setdefault(r["comment"], []).append(r)
    worst = sorted(((max(group, key=_how_far), len(group) - 1) for group in by_cause.values()),
                   key=lambda item: -_how_far(item[0]))
    chosen += [(_number_sentence(row, others), row["comment"]) for row, others in worst]
    sentences, said = [], {}
    for number, (text, why) in enumerate(chosen[:limit], start=1):
        sentences.append(f"{text} Why: as in {said[why]}." if why in said else f"{text} Why: {why}.")
        said.setdefault(why, number)
    return sentences


def findings(table: pd.DataFrame) -> Findings:
    rows = table.to_dict("records")
    counts = {kind: {AGREES: 0, DIFFERS: 0, NO_VALUE: 0} for kind in KINDS}
    causes: dict[str, Cause] = {}
    missing: dict[str, None] = {}
    for row in rows:
        kind, status = row_kind(row["key"]), row_status(row)
        counts[kind][status] += 1
        if status == DIFFERS and kind != "setup":  # a set-up that differs is counted, it has no cause
            cause = causes.setdefault(row["comment"], Cause(row["comment"]))
            cause.keys.append(row["key"])
            cause.counts[kind] += 1
        elif status == NO_VALUE:
            missing[row["comment"]] = None
    ordered = sorted(causes.values(), key=lambda c: -len(c.keys))
    return Findings(counts, ordered, key_differences(rows), list(missing))


# ---------------------------------------------------------------------------------------------
# A, B and K_r as matrices


@dataclass
class MatrixView:
    """One printed matrix beside ours: the compared rows, ``status`` per entry (agrees, differs,
    no value, or ``structural`` for a printed zero we also have)."""

    spec: MatrixHeadlines
    ours: np.ndarray
    paper: np.ndarray
    ratio: np.ndarray
    status: np.ndarray
    row_names: tuple[str, ...]

    @property
    def compared(self) -> int:
        return int(np.isin(self.status, (AGREES, DIFFERS)).sum())

    @property
    def agreeing(self) -> int:
        return int((self.status == AGREES).sum())


def matrix_keys() -> set[str]:
    """Keys of the headline rows the matrices show."""
    return {h.key for spec in MATRICES for h in spec.headlines()}


def matrix_views(values: Mapping[str, Any], table: pd.DataFrame) -> list[MatrixView]:
    """A, B and K_r: ours (from the stages' values), the paper's and the ratio, rows from ``first_row``."""
    status_by_key = {row["key"]: row_status(row) for row in table.to_dict("records")}
    views = []
    for spec in MATRICES:
        paper = spec.paper[spec.first_row:]
        ours = np.full(paper.shape, np.nan)
        status = np.empty(paper.shape, dtype=object)
        for (i, j), printed in np.ndenumerate(paper):
            key = f"{spec.name}[{i + spec.first_row},{j}]"
            value = values.get(key)
            if not _missing(value):
                ours[i, j] = float(value)
            if key in status_by_key:
                status[i, j] = status_by_key[key]
            elif _missing(value):
                status[i, j] = NO_VALUE
            else:
                status[i, j] = "structural" if abs(ours[i, j]) <= 1e-9 else DIFFERS
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(paper != 0, ours / np.where(paper != 0, paper, 1.0), np.nan)
        views.append(MatrixView(spec, ours, paper, ratio, status, spec.row_names[spec.first_row:]))
    return views
