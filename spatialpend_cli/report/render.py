"""Rendering: report.md, report.html (self-contained), the README section and its thumbnails.

Everything here reads the stages' manifests and the headline table; nothing is computed, and no
stage's key depends on this module (editing it reruns no stage).
"""

from __future__ import annotations

import base64
import html
import math
import os
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping, Sequence

import pandas as pd

from ..provenance import package_version
from ..results import RunFolder
from .engine import StageRecord


README_FIGURES = ("fig03_workspace.png", "fig06_impulse_alpha.png")


THUMBNAIL_WIDTH = 480


def thumbnail(png: Path, width: int = THUMBNAIL_WIDTH) -> bytes:
    """A PNG scaled to ``width`` pixels (for the README)."""
    import io

    from PIL import Image

    with Image.open(png) as image:
        scaled = image.convert("RGB").resize((width, round(image.height * width / image.width)), Image.LANCZOS)
    buffer = io.BytesIO()
    scaled.save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


def readme_section(records: Sequence[StageRecord], table: pd.DataFrame, quick: bool, wall_time: float) -> str:
    """The README's "Reproducing the paper" section as of this report (thumbnails under docs/img/)."""
    command = "spatialpend report" + (" --quick" if quick else "")
    cold = sum(r.compute_seconds for r in records)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d")
    stage_times = ", ".join(f"{r.name} {r.compute_seconds:.0f} s" for r in records)
    images = " ".join(f"![{name}](docs/img/{name})" for name in README_FIGURES)
    return (
        "## Reproducing the paper\n\n"
        "```sh\n"
        "make report                      # spatialpend report: every figure, the table, the animation\n"
        "make report REPORT_ARGS=--quick  # coarse grids, few seeds, short sweeps\n"
        "```\n\n"
        "Both write `results/report/`: `report.html` (opens from disk), `report.md`, `fig03_workspace.png` ... "
        "`fig10_length.png` each with its CSV, `animation.gif` and `provenance.json`. Each stage is reused "
        "while its config, settings and code are unchanged, so a second run takes seconds and editing one "
        "sweep spec reruns that sweep alone (`--rerun` forces everything). `--set section.key=value` changes "
        "the config of every stage, `--sweeps DIR` reads other sweep specs, `--workers N` runs the sweeps' "
        "chunks in N processes, and a stage that fails is reported in its section and in the table while the "
        "others still run (exit code 1).\n\n"
        f"On a {os.cpu_count()}-core machine `{command}` took {cold / 60:.1f} min from scratch ({stage_times}); "
        f"this run took {wall_time:.0f} s ({sum(r.status == 'reused' for r in records)} of {len(records)} stages reused).\n\n"
        f"{images}\n\n"
        f"The paper's headline numbers beside ours, from `{command}` on {stamp} "
        "(`results/report/headline_numbers.csv`):\n\n"
        + markdown_headline_table(table)
    )


def _format(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return f"{value:.4g}"
    return str(value)


def _table_cells(row: Mapping[str, Any]) -> list[str]:
    ratio = "" if row["ratio"] is None or pd.isna(row["ratio"]) else f"{row['ratio']:.3g}"
    return [row["quantity"], f"§{row['section']}", row["unit"], _format(row["paper"]), _format(row["ours"]), ratio, row["comment"]]


TABLE_HEADER = ["quantity", "paper §", "unit", "paper", "ours", "ours / paper", "comment"]


def markdown_headline_table(table: pd.DataFrame) -> str:
    """The headline table as GitHub markdown (also pasted into the README)."""
    lines = ["| " + " | ".join(TABLE_HEADER) + " |", "|" + "---|" * len(TABLE_HEADER)]
    for row in table.to_dict("records"):
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in _table_cells(row)) + " |")
    return "\n".join(lines) + "\n"


def _stage_status_line(record: StageRecord | None) -> str:
    if record is None:
        return "not run"
    if record.status == "failed":
        return f"failed after {record.seconds:.1f} s: {record.error}"
    if record.status == "reused":
        return f"reused (computed in {record.compute_seconds:.1f} s)"
    return f"ran in {record.seconds:.1f} s"


def render_markdown(stages, manifests, records, table, quick) -> str:
    by_name = {r.name: r for r in records}
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "# spatialpend: reproduction report\n",
        f"Generated {stamp} by `spatialpend report{' --quick' if quick else ''}` "
        f"(spatialpend {package_version()}). Provenance: [provenance.json](provenance.json).\n",
        "## The paper's headline numbers beside ours\n",
        "Every number in the *ours* column comes from this run; the CSV is "
        "[headline_numbers.csv](headline_numbers.csv).\n",
        markdown_headline_table(table),
    ]
    for stage in stages:
        manifest = manifests.get(stage.name, {})
        parts.append(f"## {stage.title}\n")
        parts.append(f"*Stage `{stage.name}`: {_stage_status_line(by_name.get(stage.name))}.*\n")
        if stage.caption:
            parts.append(stage.caption + "\n")
        parts.extend(f"- {note}" for note in manifest.get("notes", []))
        parts.append("")
        for name in manifest.get("files", []):
            if name.endswith((".png", ".gif")):
                parts.append(f"![{name}]({name})\n")
        links = [f"[{n}]({n})" for n in manifest.get("files", []) if n.endswith((".csv", ".mp4"))]
        if links:
            parts.append("Data: " + ", ".join(links) + "\n")
    return "\n".join(parts)


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 3px 6px; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.differs td.comment { color: #a33; }
img { max-width: 100%; border: 1px solid #eee; margin: 0.5em 0; }
.status { color: #666; font-style: italic; }
"""


def _data_uri(path: Path) -> str:
    kind = "gif" if path.suffix == ".gif" else "png"
    return f"data:image/{kind};base64," + base64.b64encode(path.read_bytes()).decode()


def render_html(stages, manifests, records, table, quick, folder: RunFolder) -> str:
    """A self-contained page: PNGs embedded, the GIF and CSVs linked relatively."""
    by_name = {r.name: r for r in records}
    e = html.escape
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    out = [
        "<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>",
        "<title>spatialpend: reproduction report</title>", f"<style>{_CSS}</style></head><body>",
        "<h1>spatialpend: reproduction report</h1>",
        f"<p>Generated {e(stamp)} by <code>spatialpend report{' --quick' if quick else ''}</code> "
        f"(spatialpend {e(package_version())}). Provenance: <a href='provenance.json'>provenance.json</a>.</p>",
        "<p>Contents: <a href='#headlines'>the paper's numbers beside ours</a>"
        + "".join(f" &middot; <a href='#{e(stage.name)}'>{e(stage.title)}</a>" for stage in stages) + "</p>",
        "<h2 id='headlines'>The paper's headline numbers beside ours</h2>",
        "<p>Every number in the <em>ours</em> column comes from this run "
        "(<a href='headline_numbers.csv'>headline_numbers.csv</a>).</p>",
        "<table><tr>" + "".join(f"<th>{e(h)}</th>" for h in TABLE_HEADER) + "</tr>",
    ]
    for row in table.to_dict("records"):
        cells = _table_cells(row)
        css = " class='differs'" if row["comment"] not in ("", "agrees") else ""
        kinds = ["", "", "", "num", "num", "num", "comment"]
        out.append(f"<tr{css}>" + "".join(f"<td class='{k}'>{e(c)}</td>" for k, c in zip(kinds, cells)) + "</tr>")
    out.append("</table>")
    for stage in stages:
        manifest = manifests.get(stage.name, {})
        out.append(f"<h2 id='{e(stage.name)}'>{e(stage.title)}</h2>")
        out.append(f"<p class='status'>Stage <code>{e(stage.name)}</code>: {e(_stage_status_line(by_name.get(stage.name)))}.</p>")
        if stage.caption:
            out.append(f"<p>{e(stage.caption)}</p>")
        if manifest.get("notes"):
            out.append("<ul>" + "".join(f"<li>{e(n)}</li>" for n in manifest["notes"]) + "</ul>")
        for name in manifest.get("files", []):
            if name.endswith(".png"):
                out.append(f"<figure><img alt='{e(name)}' src='{_data_uri(folder.file(name))}'><figcaption>{e(name)}</figcaption></figure>")
            elif name.endswith(".gif"):
                out.append(f"<figure><img alt='{e(name)}' src='{e(name)}'><figcaption><a href='{e(name)}'>{e(name)}</a></figcaption></figure>")
        links = [n for n in manifest.get("files", []) if n.endswith((".csv", ".mp4"))]
        if links:
            out.append("<p>Data: " + ", ".join(f"<a href='{e(n)}'>{e(n)}</a>" for n in links) + "</p>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"

