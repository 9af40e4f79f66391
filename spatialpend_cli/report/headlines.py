"""The paper's headline numbers beside ours: the rows of the report's table and how they compare.

Sections 2 and 3 contribute the rows below; each sweep kind contributes its own
(``Sweep.headlines``). :func:`paper_headlines` lists them in the table's order: numbers, then
claims (``claim.*``), then the runs' set-up (``setup.*``), each group in stage order.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import pandas as pd

from .. import paper
from ..paper import Headline
from ..sweeps import SWEEPS
from .engine import StageRecord

_A_WHY = "NOTES 1: the published A, B do not follow from Table 1 (different effective pendulum parameters)"
_K_WHY = "NOTES 2: the printed K_r destabilises the paper's own A, B; ours is computed from our A, B"


def _matrix_headlines(name: str, values: Sequence[Sequence[float]], first_row: int, stage: str, why: str,
                      skip_zeros: bool) -> list[Headline]:
    """One headline per printed entry of a matrix, keyed ``name[i,j]`` (0-based, shown 1-based)."""
    return [
        Headline(f"{name}[{i},{j}]", f"{name}[{i + 1},{j + 1}]", float(value), "SI", "3.2", stage, why)
        for i, row in enumerate(values, start=first_row)
        for j, value in enumerate(row)
        if not (skip_zeros and value == 0)
    ]



SECTION_2_3_HEADLINES: tuple[Headline, ...] = (
    *(Headline(f"{name}_mm", f"GA link length {name}", value, "mm", "2.2", "synth",
               "NOTES 8: GA bounds, region and W are not given; ours are stated in the config")
      for name, value in zip(("L1", "L2", "L3", "L4"), paper.LENGTHS_MM)),
    Headline("joint_space_reachable_fraction", "joint space reachable, theta2 in [0, 360) deg, s5 in [-300, 300] mm", 1.0, "fraction (1 = complete)", "2.2", "jointspace", "", 1e-9),
    # zeros of A and B are structural (the sign pattern agrees, NOTES 1); K_r's zeros are claims
    *_matrix_headlines("A", paper.A[4:], 4, "linearize", _A_WHY, skip_zeros=True),
    *_matrix_headlines("B", paper.B[4:], 4, "linearize", _A_WHY, skip_zeros=True),
    *_matrix_headlines("K_r", paper.K_R, 0, "lqg", _K_WHY, skip_zeros=False),
)


def _group(headline: Headline) -> int:
    return {"claim": 1, "setup": 2}.get(headline.key.split(".", 1)[0], 0)


def paper_headlines() -> tuple[Headline, ...]:
    """Every headline of the report's table, in order: sections 2, 3, then each registered sweep's."""
    rows = [*SECTION_2_3_HEADLINES, *(h for sweep in SWEEPS.values() for h in sweep.headlines)]
    return tuple(sorted(rows, key=_group))   # stable: stage order within each group


PAPER_HEADLINES = paper_headlines()
"""The headline rows of the registered sweeps as of import (paper_headlines() follows later registrations)."""


def collect_values(manifests: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for manifest in manifests:
        values.update(manifest.get("values", {}))
    return values


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def compare(headline: Headline, ours: Any) -> tuple[float | None, str]:
    """The ratio ours / paper (numbers only) and the comment for the table."""
    if ours is None:
        return None, ""
    if isinstance(headline.paper, str):
        verdict = str(ours).split(" ", 1)[0]
        return None, "agrees" if verdict == headline.paper else (headline.why or "differs")
    if not _is_number(ours):
        return None, "the run gave no finite value (see the stage's notes)"
    if headline.paper == 0:
        agrees = abs(ours) <= 1e-9 + headline.tolerance * 0.01
        return None, "agrees" if agrees else (headline.why or "differs")
    ratio = ours / headline.paper
    agrees = abs(ratio - 1) <= headline.tolerance
    return ratio, "agrees" if agrees else (headline.why or "differs")


def headline_table(values: Mapping[str, Any], records: Mapping[str, StageRecord],
                   headlines: Sequence[Headline] | None = None) -> pd.DataFrame:
    """One row per headline (default :func:`paper_headlines`): paper, ours (from the run), ratio, comment."""
    rows = []
    for h in paper_headlines() if headlines is None else headlines:
        ours = values.get(h.key)
        ratio, comment = compare(h, ours)
        if ours is None:
            record = records.get(h.stage)
            if record is None:
                comment = f"stage {h.stage} not in this report"
            elif record.status == "failed":
                comment = f"stage {h.stage} failed (its section says why)"
            else:
                comment = f"stage {h.stage} gave no value (its notes say why)"
        rows.append({
            "key": h.key, "quantity": h.quantity, "section": h.section, "unit": h.unit,
            "paper": h.paper, "ours": ours, "ratio": ratio, "comment": comment,
        })
    return pd.DataFrame(rows)

