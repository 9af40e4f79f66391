"""The paper's headline numbers beside ours: the rows of the report's table and how they compare.

Sections 2 and 3 contribute the rows below; each sweep kind contributes its own
(``Sweep.headlines``). :func:`paper_headlines` lists them in the table's order: numbers, then
claims (``claim.*``), then the runs' set-up (``setup.*``), each group in stage order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from ..model import paper
from ..model.dynamics import INPUT_NAMES, STATE_NAMES
from ..model.paper import Headline
from ..sweeps import SWEEPS
from .engine import StageRecord
from .sweep_stages import CALIBRATED_PREFIX

_A_WHY = "NOTES 1: the published A, B do not follow from Table 1 (different effective pendulum parameters)"
_K_WHY = "NOTES 2: the printed K_r destabilises the paper's own A, B; ours is computed from our A, B"


@dataclass(frozen=True)
class MatrixHeadlines:
    """A printed matrix of section 3.2 compared entry by entry, keyed ``name[i,j]`` (0-based).

    Rows before ``first_row`` are not compared (the [0 I] / zero blocks of A and B); with
    ``skip_zeros`` the printed zeros are structural (the sign pattern agrees, NOTES 1) and get no row.
    The report shows each as ours, the paper's and the ratio side by side.
    """

    name: str
    paper: np.ndarray
    first_row: int
    stage: str
    why: str
    skip_zeros: bool
    row_names: tuple[str, ...]
    column_names: tuple[str, ...]

    def headlines(self) -> list[Headline]:
        return [
            Headline(f"{self.name}[{i},{j}]", f"{self.name}[{i + 1},{j + 1}]", float(value), "SI", "3.2", self.stage, self.why)
            for i, row in enumerate(self.paper[self.first_row:], start=self.first_row)
            for j, value in enumerate(row)
            if not (self.skip_zeros and value == 0)
        ]


_DERIVATIVES = tuple(f"d/dt {name}" for name in STATE_NAMES)  # row i of A and B gives dx_i/dt

MATRICES: tuple[MatrixHeadlines, ...] = (
    MatrixHeadlines("A", paper.A, 4, "linearize", _A_WHY, True, _DERIVATIVES, STATE_NAMES),
    MatrixHeadlines("B", paper.B, 4, "linearize", _A_WHY, True, _DERIVATIVES, INPUT_NAMES),
    # K_r's zeros are claims (its decoupled pattern, NOTES 2)
    MatrixHeadlines("K_r", np.asarray(paper.K_R, dtype=float), 0, paper.LQG, _K_WHY, False, INPUT_NAMES, STATE_NAMES),
)


SECTION_2_3_HEADLINES: tuple[Headline, ...] = (
    *(Headline(f"{name}_mm", f"GA link length {name}", value, "mm", "2.2", "synth",
               "NOTES 8: GA bounds, region and W are not given; ours are stated in the config")
      for name, value in zip(("L1", "L2", "L3", "L4"), paper.LENGTHS_MM)),
    Headline("joint_space_reachable_fraction", "joint space reachable, theta2 in [0, 360) deg, s5 in [-300, 300] mm", 1.0, "fraction (1 = complete)", "2.2", "jointspace", "", 1e-9),
    *(h for matrix in MATRICES for h in matrix.headlines()),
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
    """One row per headline (default :func:`paper_headlines`): paper, ours (from the run), ratio, comment,
    and ours on the calibrated plant where a ``sweep_<kind>_calibrated`` stage gave the value."""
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
            "ours_calibrated_plant": values.get(CALIBRATED_PREFIX + h.key),
        })
    return pd.DataFrame(rows)

