"""report.html: one self-contained page that leads with its findings.

Order: the findings (counts, causes, the largest differences, a gallery of every stage's
figures linking to them, the contents), A, B and K_r as matrices (ours, the paper's, the ratio),
the detailed headline table (sortable by a few lines of inline JavaScript), then one section per
stage with each figure, its caption and its data. PNGs and the gallery's thumbnails are embedded
as data URIs, so the page can be mailed; the GIF and the CSVs are linked relative to the run folder.
"""

from __future__ import annotations

import base64
import html
import math
from datetime import datetime, timezone
from typing import Any, Mapping, Sequence

import pandas as pd

from ..output import RunFolder
from ..output.provenance import package_version
from .findings import (
    AGREES,
    DIFFERS,
    NO_VALUE,
    MatrixView,
    findings,
    format_value,
    matrix_keys,
    matrix_views,
    row_status,
)
from .headlines import collect_values
from .render import (
    TABLE_HEADER,
    Figure,
    cause_parts,
    gallery,
    headline_summary,
    matrix_heading,
    other_data,
    section_tables,
    stage_figures,
    stage_status_line,
    table_cells,
    thumbnail,
)

GALLERY_WIDTH = 240  # px of a gallery thumbnail (shown at half that, sharp on high-density screens)

_CSS = """
body { font: 15px/1.45 system-ui, sans-serif; max-width: 1200px; margin: 1em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; margin: 0.2em 0; } h2 { margin-top: 1.8em; border-bottom: 1px solid #ddd; }
h3 { font-size: 1.05em; margin: 0.6em 0 0.3em; }
.meta, .status { color: #666; font-size: 0.9em; } .status { font-style: italic; }
.lead { font-size: 1.15em; margin: 0.4em 0; }
.columns { display: grid; grid-template-columns: 1fr 1.4fr; gap: 0 2em; }
.columns ul, .columns ol { margin: 0; padding-left: 1.3em; font-size: 0.92em; } .columns li { margin: 0.2em 0; }
.gallery { display: flex; flex-wrap: wrap; gap: 8px; margin: 0.8em 0; }
.gallery a { display: block; width: 124px; text-align: center; font-size: 0.8em; color: #225; text-decoration: none; }
.gallery img { width: 120px; height: 80px; object-fit: contain; border: 1px solid #ccc; background: #fff; }
nav { font-size: 0.9em; } nav a { white-space: nowrap; }
table { border-collapse: collapse; font-size: 0.85em; } table.sortable { width: 100%; }
table.sortable td:first-child { min-width: 16em; } table.sortable td.comment { width: 34%; }
th, td { border: 1px solid #ccc; padding: 3px 6px; text-align: left; vertical-align: top; }
th { background: #f0f0f0; } table.sortable th { cursor: pointer; } table.sortable th:after { content: " \\2195"; color: #999; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr.differs td.comment { color: #a33; }
.matrices { display: flex; flex-wrap: wrap; gap: 1em; align-items: flex-start; margin-bottom: 0.6em; }
.matrices caption { font-weight: 600; text-align: left; padding-bottom: 2px; }
.matrices td, .matrices th { padding: 2px 5px; }
td.agrees { background: #e2f3e2; } td.differs { background: #fbe1e1; } td.flipped { background: #f3b4b4; }
td.structural { color: #999; } td.novalue { background: #eee; }
p.why { margin: 0 0 0.4em; color: #555; font-size: 0.92em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #333; max-width: 900px; }
"""

# Click a column header to sort by it (numbers by data-v, else by text); click again to reverse.
_SORT_JS = """
document.querySelectorAll('table.sortable th').forEach(function (th, column) {
  th.addEventListener('click', function () {
    var body = th.closest('table').tBodies[0], rows = Array.prototype.slice.call(body.rows);
    var sign = th.dataset.order === 'up' ? -1 : 1;
    th.dataset.order = sign > 0 ? 'up' : 'down';
    function key(row) { var cell = row.cells[column], v = cell.dataset.v; var n = parseFloat(v);
      return v !== undefined && !isNaN(n) ? [0, n] : [1, cell.textContent.toLowerCase()]; }
    rows.sort(function (a, b) { var x = key(a), y = key(b);
      return sign * (x[0] - y[0] || (x[1] < y[1] ? -1 : x[1] > y[1] ? 1 : 0)); });
    rows.forEach(function (row) { body.appendChild(row); });
  });
});
"""

_SYMBOLS = {"theta2": "θ₂", "s5": "s₅", "alpha": "α", "beta": "β", "tau2": "τ₂", "f5": "f₅"}


def symbol(name: str) -> str:
    """A state or input name as a symbol: theta2_dot -> θ̇₂, d/dt theta2_dot -> θ̈₂ (combining dots)."""
    dots = name.startswith("d/dt ") + name.endswith("_dot")
    base = name.removeprefix("d/dt ").removesuffix("_dot")
    text = _SYMBOLS.get(base, base)
    return text[0] + ("", "\u0307", "\u0308")[dots] + text[1:]


e = html.escape


def data_uri(data: bytes, kind: str = "png") -> str:
    return f"data:image/{kind};base64," + base64.b64encode(data).decode()


def _findings_html(table: pd.DataFrame, stages, manifests, quick: bool, folder: RunFolder) -> list[str]:
    found = findings(table)
    causes = [f"<li><b>{e(count)}</b>: {e(why)}</li>" for count, why in map(cause_parts, found.causes)]
    causes += [f"<li>no value: {e(m)}</li>" for m in found.missing]
    thumbs = [
        f"<a href='#{e(f.anchor)}' title='{e(f.caption)}'><img alt='{e(f.label)}' "
        f"src='{data_uri(thumbnail(folder.file(f.name), GALLERY_WIDTH))}'><br>{e(f.label)}</a>"
        for f in gallery(stages, manifests) if folder.has(f.name)
    ]
    contents = [("findings", "Findings"), ("matrices", "A, B and K_r"), ("headlines", "Every headline number"),
                *((stage.name, stage.title) for stage in stages)]
    return [
        "<section id='findings'>",
        f"<p class='lead'>{e(headline_summary(found, quick))}</p>",
        "<div class='columns'><div><h3>Where ours differ, and why</h3><ul>" + "".join(causes) + "</ul></div>",
        "<div><h3>The largest differences</h3><ol>"
        + "".join(f"<li>{e(s)}</li>" for s in found.key_differences) + "</ol></div></div>",
        "<div class='gallery'>" + "".join(thumbs) + "</div>",
        "<nav>Contents: " + " &middot; ".join(f"<a href='#{e(a)}'>{e(t)}</a>" for a, t in contents) + "</nav>",
        "</section>",
    ]


def _cell_class(view: MatrixView, i: int, j: int) -> str:
    status = view.status[i, j]
    if status == DIFFERS and view.ratio[i, j] < 0:
        return "flipped"
    return {AGREES: "agrees", DIFFERS: "differs", NO_VALUE: "novalue"}.get(status, "structural")


def _matrix_table(view: MatrixView, title: str, values, digits: str) -> str:
    head = "<tr><th></th>" + "".join(f"<th>{e(symbol(c))}</th>" for c in view.spec.column_names) + "</tr>"
    rows = []
    for i, row_name in enumerate(view.row_names):
        cells = "".join(f"<td class='num {_cell_class(view, i, j)}'>{'—' if math.isnan(v) else format(v, digits)}</td>"
                        for j, v in enumerate(values[i]))
        rows.append(f"<tr><th>{e(symbol(row_name))}</th>{cells}</tr>")
    return f"<table><caption>{e(title)}</caption>{head}{''.join(rows)}</table>"


def _matrices_html(views: Sequence[MatrixView]) -> list[str]:
    out = ["<section id='matrices'><h2>A, B and K_r beside the paper's</h2>",
           "<p>Ours, the paper's and ours / paper, entry by entry; green: within 10 %, red: differs, "
           "dark red: the opposite sign, grey: a printed zero we also have. A row of A or B is the derivative "
           "of a state (θ̈₂ = d/dt θ̇₂ ...), a row of K_r an input; the rows of A and B above those shown are "
           "[0 I] and 0 in both.</p>"]
    for view in views:
        name = view.spec.name
        out += [f"<h3>{e(matrix_heading(view))}</h3><p class='why'>{e(view.spec.why)}.</p><div class='matrices'>",
                _matrix_table(view, f"{name}, ours", view.ours, ".4g"),
                _matrix_table(view, f"{name}, the paper's", view.paper, ".4g"),
                _matrix_table(view, "ours / paper", view.ratio, ".3g"), "</div>"]
    out.append("</section>")
    return out


def _sort_value(value: Any) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return f" data-v='{value!r}'"
    return ""


def _table_html(table: pd.DataFrame) -> list[str]:
    rows = table[~table["key"].isin(matrix_keys())].to_dict("records")
    out = ["<section id='headlines'><h2>Every headline number beside the paper's</h2>",
           "<p>Every number in the <em>ours</em> column comes from this run; <em>ours, calibrated plant</em> repeats "
           "the section 4 limits on the plant calibrated to the paper's A and B (a difference that goes away there "
           "comes from the plant); click a column to sort. "
           "The matrix entries are above; <a href='headline_numbers.csv'>headline_numbers.csv</a> holds every row.</p>",
           "<table class='sortable'><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in TABLE_HEADER) + "</tr></thead><tbody>"]
    for row in rows:
        cells = table_cells(row)
        css = " class='differs'" if row_status(row) != AGREES else ""
        calibrated = row.get("ours_calibrated_plant")
        sort_values = ["", f" data-v='{e(row['section'])}'", "", _sort_value(row["paper"]), _sort_value(row["ours"]),
                       _sort_value(row["ratio"]), _sort_value(calibrated), ""]
        kinds = ["", "num", "", "num", "num" if sort_values[4] else "", "num", "num" if sort_values[6] else "", "comment"]
        out.append(f"<tr{css}>" + "".join(f"<td class='{k}'{v}>{e(c)}</td>" for k, v, c in zip(kinds, sort_values, cells))
                   + "</tr>")
    out.append("</tbody></table></section>")
    return out


def _figure_html(figure: Figure, folder: RunFolder) -> str:
    if figure.name.endswith(".png"):
        source = data_uri(folder.file(figure.name).read_bytes())
    else:
        source = e(figure.name)  # the animation stays a file beside the page
    data = f" Data: <a href='{e(figure.data)}'>{e(figure.data)}</a>." if figure.data else ""
    return (f"<figure id='{e(figure.anchor)}'><img alt='{e(figure.name)}' src='{source}'>"
            f"<figcaption><a href='{e(figure.name)}'>{e(figure.name)}</a>: {e(figure.caption)}{data}</figcaption></figure>")


def _frame_html(frame: pd.DataFrame) -> str:
    return ("<table><tr>" + "".join(f"<th>{e(str(c))}</th>" for c in frame.columns) + "</tr>"
            + "".join("<tr>" + "".join(f"<td>{e(format_value(v))}</td>" for v in row) + "</tr>"
                      for row in frame.itertuples(index=False)) + "</table>")


def _stage_html(stage, manifest: Mapping[str, Any], record, folder: RunFolder,
                section_table: pd.DataFrame | None = None) -> list[str]:
    out = [f"<section id='{e(stage.name)}'><h2>{e(stage.title)}</h2>",
           f"<p class='status'>Stage <code>{e(stage.name)}</code>: {e(stage_status_line(record))}.</p>"]
    if stage.caption:
        out.append(f"<p>{e(stage.caption)}</p>")
    if manifest.get("notes"):
        out.append("<ul>" + "".join(f"<li>{e(n)}</li>" for n in manifest["notes"]) + "</ul>")
    if section_table is not None:
        out.append(_frame_html(section_table))
    figures = [f for f in stage_figures(stage, manifest) if folder.has(f.name)]
    out += [_figure_html(f, folder) for f in figures]
    links = other_data(manifest, figures)
    if links:
        out.append("<p>More data: " + ", ".join(f"<a href='{e(n)}'>{e(n)}</a>" for n in links) + "</p>")
    out.append("</section>")
    return out


def render_html(stages, manifests, records, table, quick, folder: RunFolder) -> str:
    """The self-contained page (see the module docstring)."""
    by_name = {r.name: r for r in records}
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    out = [
        "<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        "<title>spatialpend: reproduction report</title>", f"<style>{_CSS}</style></head><body>",
        "<h1>spatialpend: reproducing the spatial inverted pendulum paper</h1>",
        f"<p class='meta'>Generated {e(stamp)} by <code>spatialpend report{' --quick' if quick else ''}</code> "
        f"(spatialpend {e(package_version())}). Provenance: <a href='provenance.json'>provenance.json</a>.</p>",
        *_findings_html(table, stages, manifests, quick, folder),
        *_matrices_html(matrix_views(collect_values(manifests.values()), table)),
        *_table_html(table),
    ]
    tables = section_tables(stages, manifests)
    for stage in stages:
        out += _stage_html(stage, manifests.get(stage.name, {}), by_name.get(stage.name), folder, tables.get(stage.name))
    out += [f"<script>{_SORT_JS}</script>", "</body></html>"]
    return "\n".join(out) + "\n"
