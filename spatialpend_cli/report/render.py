"""Rendering: report.md, the docs section (docs/reproducing.md) and its thumbnails, and what report.md and report.html
(``html_page``) share: the opening sentences, the figures of each stage and the gallery.

Everything here reads the stages' manifests and the headline table; nothing is computed, and no
stage's key depends on this module (editing it reruns no stage).
"""

from __future__ import annotations

import math
import os
import re
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Sequence

import pandas as pd

from ..output.provenance import package_version
from .engine import StageRecord
from .findings import (
    AGREES,
    DIFFERS,
    NO_VALUE,
    Cause,
    Findings,
    MatrixView,
    findings,
    format_value,
    matrix_keys,
    matrix_views,
)
from .headlines import collect_values

DOCS_FIGURES = ("fig03_workspace.png", "fig06_impulse_alpha.png")


THUMBNAIL_WIDTH = 480


def thumbnail(png: Path, width: int = THUMBNAIL_WIDTH) -> bytes:
    """A PNG (or a GIF's first frame) scaled to ``width`` pixels, as PNG (the docs', the gallery's)."""
    import io

    from PIL import Image

    with Image.open(png) as image:
        scaled = image.convert("RGB").resize((width, round(image.height * width / image.width)), Image.LANCZOS)
    buffer = io.BytesIO()
    scaled.save(buffer, format="PNG")
    return buffer.getvalue()


def reproducing_section(records: Sequence[StageRecord], table: pd.DataFrame, quick: bool, wall_time: float,
                   workers: int = 1) -> str:
    """docs/reproducing.md's "The report" section as of this report (its figures under docs/img/)."""
    command = "spatialpend report" + (" --quick" if quick else "")
    cold = sum(r.compute_seconds for r in records)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d")
    stage_times = ", ".join(f"{r.name} {r.compute_seconds:.0f} s" for r in records)
    images = " ".join(f"![{name}](img/{name})" for name in DOCS_FIGURES)
    return (
        "## The report: every figure and the table\n\n"
        "```sh\n"
        "make report                      # spatialpend report: every figure, the table, the animation\n"
        "make report REPORT_ARGS=--quick  # coarse grids, few seeds, short sweeps\n"
        "```\n\n"
        "Both write `results/report/`: `report.html` (one self-contained file that opens from disk: it leads with "
        "the findings (how many of the paper's numbers we reproduce, the causes of the differences, the largest "
        "ones, a gallery of the figures), then A, B and K_r beside the paper's, the sortable table and a section "
        "per stage), `report.md` (the same order), `fig03_workspace.png` ... "
        "`fig10_length.png` each with its CSV, `animation.gif` and `provenance.json`. Each stage is reused "
        "while its config, settings and code are unchanged, so a second run takes seconds and editing one "
        "sweep spec reruns that sweep alone (`--rerun` forces everything). `--set section.key=value` changes "
        "the config of every stage, `--sweeps DIR` reads other sweep specs, `--workers N` runs N stages side by "
        "side (default: one process per CPU), and a stage that fails is reported in its section and in the table "
        "while the others still run (exit code 1).\n\n"
        f"On a {os.cpu_count()}-core machine `{command}` ran its {len(records)} stages on {workers} "
        f"process{'es' if workers > 1 else ''} and took {wall_time:.0f} s "
        f"({sum(r.status == 'reused' for r in records)} of {len(records)} stages reused, the simulation kernel "
        f"already compiled). Each stage's own time, in the run that computed it: {stage_times} "
        f"({cold:.0f} s added up).\n\n"
        f"{images}\n\n"
        f"The paper's headline numbers beside ours, from `{command}` on {stamp} "
        "(`results/report/headline_numbers.csv`):\n\n"
        + markdown_headline_table(table)
    )


def table_cells(row: Mapping[str, Any]) -> list[str]:
    ratio = "" if row["ratio"] is None or pd.isna(row["ratio"]) else f"{row['ratio']:.3g}"
    return [row["quantity"], f"§{row['section']}", row["unit"], format_value(row["paper"]), format_value(row["ours"]),
            ratio, format_value(row.get("ours_calibrated_plant")), row["comment"]]


# "ours" runs on the configured plant (Table 1); the calibrated column on configs/paper_calibrated.yaml's
# plant (section 4 limits only: which disagreements with the paper come from the plant)
TABLE_HEADER = ["quantity", "paper §", "unit", "paper", "ours", "ours / paper", "ours, calibrated plant", "comment"]


def markdown_headline_table(table: pd.DataFrame) -> str:
    """The headline table as GitHub markdown (also pasted into docs/reproducing.md)."""
    lines = ["| " + " | ".join(TABLE_HEADER) + " |", "|" + "---|" * len(TABLE_HEADER)]
    for row in table.to_dict("records"):
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in table_cells(row)) + " |")
    return "\n".join(lines) + "\n"


def stage_status_line(record: StageRecord | None) -> str:
    if record is None:
        return "not run"
    if record.status == "failed":
        return f"failed after {record.seconds:.1f} s: {record.error}"
    if record.status == "reused":
        return f"reused (computed in {record.compute_seconds:.1f} s)"
    return f"ran in {record.seconds:.1f} s"


# ---------------------------------------------------------------------------------------------
# What both pages show, in their order: findings, matrices, the detailed table, one section per stage


class Figure(NamedTuple):
    """A figure a stage wrote: its file, caption, data file (or None), the anchor of its section."""

    name: str
    caption: str
    data: str | None
    stage: str

    @property
    def anchor(self) -> str:
        return "figure-" + Path(self.name).stem

    @property
    def paper_number(self) -> int | None:
        """N of a ``figNN_*`` file (the paper's Figure N), else None."""
        match = re.match(r"fig(\d+)_", self.name)
        return int(match.group(1)) if match else None

    @property
    def label(self) -> str:
        number = self.paper_number
        return f"Fig. {number}" if number is not None else Path(self.name).stem.replace("_", " ")


def stage_figures(stage, manifest: Mapping[str, Any]) -> list[Figure]:
    """The stage's figures (PNG, GIF) in the order it wrote them, each with its caption (the
    figure's own, else the stage's caption or title) and its data (the CSV of the same name)."""
    files = manifest.get("files", [])
    captions = manifest.get("captions", {})
    out = []
    for name in files:
        if name.endswith((".png", ".gif")):
            data = Path(name).stem + ".csv"
            caption = (captions.get(name) or stage.caption or stage.title).rstrip()
            out.append(Figure(name, caption if caption.endswith((".", "!", "?")) else caption + ".",
                              data if data in files else None, stage.name))
    return out


def other_data(manifest: Mapping[str, Any], figures: Sequence[Figure]) -> list[str]:
    """The stage's data files no figure links to."""
    shown = {f.data for f in figures}
    return [n for n in manifest.get("files", []) if n.endswith((".csv", ".mp4")) and n not in shown]


def gallery(stages, manifests) -> list[Figure]:
    """Every stage's figures: the paper's (``figNN_*``) in the paper's order, then the others in stage order."""
    figures = [f for stage in stages for f in stage_figures(stage, manifests.get(stage.name, {}))]
    paper = sorted((f for f in figures if f.paper_number is not None), key=lambda f: f.paper_number)
    return paper + [f for f in figures if f.paper_number is None]


def count_line(counts: Mapping[str, Mapping[str, int]], kind: str, noun: str) -> str:
    c = counts[kind]
    total = sum(c.values())
    missing = f", {c[NO_VALUE]} without a value" if c[NO_VALUE] else ""
    return f"{c[AGREES]} of {total} {noun}{missing}"


def headline_summary(found: Findings, quick: bool) -> str:
    """The opening sentences: how many of the paper's numbers and claims we reproduce."""
    numbers = count_line(found.counts, "number", "numbers")
    claims = count_line(found.counts, "claim", "claims")
    setup = found.counts["setup"]
    differ = " and ".join(f"{found.counts[kind][DIFFERS]} {noun}" for kind, noun in (("number", "numbers"), ("claim", "claims"))
                          if found.counts[kind][DIFFERS])
    return (f"This run reproduces {numbers} and {claims} of the paper's headlines; {differ or 'none'} differ, "
            f"for the reasons below (a number agrees within 10 % unless its row says otherwise; the runs' "
            f"set-up matches the paper's in {setup[AGREES]} of {sum(setup.values())} rows)."
            + (" This is a --quick report: coarse grids, few seeds and short sweeps, so its numbers are rougher "
               "than a full report's." if quick else ""))


def cause_parts(cause: Cause) -> tuple[str, str]:
    """("14 numbers, 2 claims", the reason)."""
    return ", ".join(f"{n} {kind}{'s' if n > 1 else ''}" for kind, n in cause.counts.items() if n), cause.why


def _matrix_cell(value: float) -> str:
    return "—" if math.isnan(value) else f"{value:.4g}"


def _markdown_matrix(view: MatrixView) -> str:
    names = view.spec.column_names
    lines = [f"| {view.spec.name} | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for i, row_name in enumerate(view.row_names):
        cells = [f"{_matrix_cell(view.ours[i, j])} ({_matrix_cell(view.paper[i, j])}"
                 + (f", ×{view.ratio[i, j]:.3g})" if not math.isnan(view.ratio[i, j]) else ")")
                 for j in range(len(names))]
        lines.append(f"| {row_name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def matrix_heading(view: MatrixView) -> str:
    rows = (f"rows {view.spec.first_row + 1}-{view.spec.first_row + len(view.row_names)}"
            if view.spec.first_row else "every row")
    return f"{view.spec.name} ({rows}, {view.spec.stage} stage): {view.agreeing} of {view.compared} printed entries agree"


def section_tables(stages, manifests) -> dict[str, pd.DataFrame]:
    """The tables stages show in their sections (Stage.table), arranged from every stage's values."""
    values = collect_values(manifests.values())
    return {stage.name: stage.table(values) for stage in stages if getattr(stage, "table", None) is not None}


def markdown_table(frame: pd.DataFrame) -> str:
    lines = ["| " + " | ".join(map(str, frame.columns)) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(format_value(v).replace("|", "\\|") for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def render_markdown(stages, manifests, records, table, quick) -> str:
    by_name = {r.name: r for r in records}
    found = findings(table)
    tables = section_tables(stages, manifests)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "# spatialpend: reproduction report\n",
        f"Generated {stamp} by `spatialpend report{' --quick' if quick else ''}` "
        f"(spatialpend {package_version()}). Provenance: [provenance.json](provenance.json).\n",
        "## Findings\n",
        headline_summary(found, quick) + "\n",
        "Where ours differ, and why:\n",
        *(f"- **{count}**: {why}" for count, why in map(cause_parts, found.causes)),
        *(f"- no value: {m}" for m in found.missing),
        "",
        "The largest differences:\n",
        *(f"{i}. {s}" for i, s in enumerate(found.key_differences, start=1)),
        "",
        "Figures: " + " · ".join(f"[{f.label}]({f.name})" for f in gallery(stages, manifests)) + "\n",
        "## A, B and K_r beside the paper's\n",
        "Each cell: ours (the paper's, ×ours / paper).\n",
    ]
    for view in matrix_views(collect_values(manifests.values()), table):
        parts += [f"{matrix_heading(view)}. {view.spec.why}.\n", _markdown_matrix(view)]
    keys = matrix_keys()
    parts += [
        "## The paper's headline numbers beside ours\n",
        "Every number in the *ours* column comes from this run; the CSV is "
        "[headline_numbers.csv](headline_numbers.csv) (it also holds the matrix entries above). *Ours, calibrated plant* repeats "
        "the section 4 limits with the plant of the parameter set calibrated to the paper's A and B, so a "
        "difference that goes away there comes from the plant.\n",
        markdown_headline_table(table[~table["key"].isin(keys)]),
    ]
    for stage in stages:
        manifest = manifests.get(stage.name, {})
        parts.append(f"## {stage.title}\n")
        parts.append(f"*Stage `{stage.name}`: {stage_status_line(by_name.get(stage.name))}.*\n")
        if stage.caption:
            parts.append(stage.caption + "\n")
        parts.extend(f"- {note}" for note in manifest.get("notes", []))
        parts.append("")
        if stage.name in tables:
            parts.append(markdown_table(tables[stage.name]))
        figures = stage_figures(stage, manifest)
        for figure in figures:
            data = f" Data: [{figure.data}]({figure.data})." if figure.data else ""
            parts.append(f"![{figure.name}]({figure.name})\n\n*{figure.caption}*{data}\n")
        links = [f"[{n}]({n})" for n in other_data(manifest, figures)]
        if links:
            parts.append("More data: " + ", ".join(links) + "\n")
    return "\n".join(parts)
