"""The reproduction report: every stage of the paper, reused by content hash, set beside the paper.

A *stage* (synthesis, workspace, joint space, linearisation, LQG design, the example recovery, each
sweep) is a function from the resolved config and its own settings to tables, figures and
headline values. :func:`run_report` runs the stages in order and writes everything into one
folder (``results/report`` by default):

- one CSV per table and one PNG per figure, named by the stage (``fig03_workspace.png`` ...);
- ``.cache/<stage>.json``, the stage's manifest: its key, the files it wrote and its values;
- ``report.md`` and ``report.html`` (every figure, the notes of each stage and the headline table:
  each number of :data:`PAPER_HEADLINES` beside ours, the ratio and a comment where they differ);
- ``provenance.json`` (package version, git commit, config hash, seeds, wall time per stage).

Reuse: a stage's key is the hash of its settings, the config sections it reads and its *code
version* (the package version plus the source of the modules it depends on, followed through
their in-package imports, plus this file). When the manifest holds the same key and every file it
lists exists, the stage is not called again; so a second report with nothing changed takes
seconds, and changing one sweep's spec reruns that sweep alone.

Nothing here prints: progress goes to the ``on_start`` / ``on_done`` callbacks of :func:`run_report`.
"""

from __future__ import annotations

import ast
import base64
import hashlib
import html
import json
import math
import platform
import subprocess
import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np
import pandas as pd

from .config import Config
from .results import RunFolder, atomic_write_bytes, to_json

PACKAGE_DIR = Path(__file__).resolve().parent
CACHE_DIR = ".cache"

# ---------------------------------------------------------------------------------------------
# The paper's headline numbers (data, not code): NOTES.md "The paper's headline numbers".


@dataclass(frozen=True)
class Headline:
    """One number (or claim) the paper reports, and where ours comes from.

    ``key`` names the value a stage reports (``StageResult.values``); ``why`` is the known reason
    (NOTES.md item) shown when ours differs from the paper's by more than ``tolerance`` (relative).
    """

    key: str
    quantity: str
    paper: float | str
    unit: str
    section: str
    stage: str
    why: str = ""
    tolerance: float = 0.1


_A_WHY = "NOTES 1: the published A, B do not follow from Table 1 (different effective pendulum parameters)"
_K_WHY = "NOTES 2: the printed K_r destabilises the paper's own A, B; ours is computed from our A, B"
_IMPULSE_WHY = "NOTES 5: the printed impulse unit/duration cannot give the reported deflections"
_CONTROL_WHY = "different plant (NOTES 1), and SOSMC/Kalman choices the paper leaves open (NOTES 10, 11)"


def _matrix_headlines(name: str, values: Sequence[Sequence[float]], first_row: int, stage: str, why: str,
                      skip_zeros: bool) -> list[Headline]:
    """One headline per printed entry of a matrix, keyed ``name[i,j]`` (0-based, shown 1-based)."""
    return [
        Headline(f"{name}[{i},{j}]", f"{name}[{i + 1},{j + 1}]", value, "SI", "3.2", stage, why)
        for i, row in enumerate(values, start=first_row)
        for j, value in enumerate(row)
        if not (skip_zeros and value == 0)
    ]


_PAPER_A_LOWER = [  # rows 5-8, columns 1-8 of A (section 3.2); rows 1-4 are the identity block
    [0, 0, 4.17, -14.81, 0, 0, 0, 0],
    [0, 0, -0.62, -0.29, 0, 0, 0, 0],
    [0, 0, 48.56, -1.88, 0, 0, 0, 0],
    [0, 0, -1.88, 52.68, 0, 0, 0, 0],
]
_PAPER_B_LOWER = [[202.82, 3.98], [3.98, 1.75], [25.8, -3.82], [-91.44, -1.80]]  # rows 5-8 of B
_PAPER_K_R = [
    [2.27, 0, 0, 1.44, 21.71, 0, 0, 7.07],
    [0, -6.83, 1.43, 0, 0, -60.07, 7.07, 0],
]


PAPER_HEADLINES: tuple[Headline, ...] = (
    Headline("L1_mm", "GA link length L1", 300.0, "mm", "2.2", "synth", "NOTES 8: GA bounds, region and W are not given; ours are stated in the config"),
    Headline("L2_mm", "GA link length L2", 100.0, "mm", "2.2", "synth", "NOTES 8: GA bounds, region and W are not given; ours are stated in the config"),
    Headline("L3_mm", "GA link length L3", 350.0, "mm", "2.2", "synth", "NOTES 8: GA bounds, region and W are not given; ours are stated in the config"),
    Headline("L4_mm", "GA link length L4", 200.0, "mm", "2.2", "synth", "NOTES 8: GA bounds, region and W are not given; ours are stated in the config"),
    Headline("joint_space_reachable_fraction", "joint space reachable, theta2 in [0, 360) deg, s5 in [-300, 300] mm", 1.0, "fraction (1 = complete)", "2.2", "jointspace", "", 1e-9),
    # zeros of A and B are structural (the sign pattern agrees, NOTES 1); K_r's zeros are claims
    *_matrix_headlines("A", _PAPER_A_LOWER, 4, "linearize", _A_WHY, skip_zeros=True),
    *_matrix_headlines("B", _PAPER_B_LOWER, 4, "linearize", _A_WHY, skip_zeros=True),
    *_matrix_headlines("K_r", _PAPER_K_R, 0, "lqg", _K_WHY, skip_zeros=False),
    Headline("impulse_limit_alpha_mNm.sosmc", "largest alpha impulse recovered, SOSMC", 7.5, "mN m (1 ms)", "4", "sweep_impulse", _IMPULSE_WHY),
    Headline("impulse_limit_alpha_mNm.lqg", "largest alpha impulse recovered, LQG", 10.0, "mN m (1 ms)", "4", "sweep_impulse", _IMPULSE_WHY),
    Headline("max_alpha_deg_at_7.5mNm.sosmc", "max |alpha| at a 7.5 mN m alpha impulse, SOSMC", 4.0, "deg", "4", "sweep_impulse", _IMPULSE_WHY),
    Headline("max_alpha_deg_at_7.5mNm.lqg", "max |alpha| at a 7.5 mN m alpha impulse, LQG", 5.5, "deg", "4", "sweep_impulse", _IMPULSE_WHY),
    Headline("max_beta_deg_at_3.5mNm.sosmc", "max |beta| at a 3.5 mN m beta impulse, SOSMC", 2.1, "deg", "4", "sweep_impulse", _IMPULSE_WHY),
    Headline("max_beta_deg_at_3.5mNm.lqg", "max |beta| at a 3.5 mN m beta impulse, LQG", 6.0, "deg", "4", "sweep_impulse", _IMPULSE_WHY),
    Headline("initial_limit_alpha_deg.sosmc", "largest initial alpha recovered, SOSMC", 8.0, "deg", "4", "sweep_initial_angle", _CONTROL_WHY),
    Headline("initial_limit_beta_deg.sosmc", "largest negative initial beta recovered, SOSMC", -8.0, "deg", "4", "sweep_initial_angle", _CONTROL_WHY),
    Headline("initial_limit_alpha_deg.lqg", "largest initial alpha recovered, LQG", 11.0, "deg", "4", "sweep_initial_angle", _CONTROL_WHY),
    Headline("initial_limit_beta_deg.lqg", "largest negative initial beta recovered, LQG", -11.0, "deg", "4", "sweep_initial_angle", _CONTROL_WHY),
    Headline("noise_limit_tau2_Nm.sosmc", "actuator noise band tolerated on tau2, SOSMC", 0.05, "+- N m", "4", "sweep_noise", "NOTES 9: distribution and sample rate of the noise are not given; " + _CONTROL_WHY),
    Headline("noise_limit_f5_N.sosmc", "actuator noise band tolerated on f5, SOSMC", 0.05, "+- N", "4", "sweep_noise", "NOTES 9: distribution and sample rate of the noise are not given; " + _CONTROL_WHY),
    Headline("noise_limit_tau2_Nm.lqg", "actuator noise band tolerated on tau2, LQG", 1.0, "+- N m", "4", "sweep_noise", "NOTES 9: distribution and sample rate of the noise are not given; " + _CONTROL_WHY),
    Headline("noise_limit_f5_N.lqg", "actuator noise band tolerated on f5, LQG", 1.0, "+- N", "4", "sweep_noise", "NOTES 9: distribution and sample rate of the noise are not given; " + _CONTROL_WHY),
    *(
        Headline(f"length_impulse_limit_mNm.{label}", f"length study (LQG): largest alpha impulse, {label}", value, "mN m (1 ms)", "4", "sweep_length", _IMPULSE_WHY)
        for label, value in (("L/2", 0.108), ("L", 0.146), ("2L", 0.196), ("3L", 0.295))
    ),
    *(
        Headline(f"length_max_angle_deg.{label}", f"length study (LQG): max angle at that impulse, {label}", value, "deg", "4", "sweep_length", _IMPULSE_WHY)
        for label, value in (("L/2", 16.0), ("L", 9.0), ("2L", 5.0), ("3L", 3.5))
    ),
    Headline("claim.sosmc_settles_faster", "SOSMC settles faster than LQG after an impulse", "yes", "", "4", "sweep_impulse", _CONTROL_WHY),
    Headline("claim.lqg_tolerates_larger_impulse", "LQG tolerates a larger impulse than SOSMC", "yes", "", "4", "sweep_impulse", _CONTROL_WHY),
    Headline("claim.lqg_tolerates_larger_initial_angle", "LQG recovers from larger initial angles than SOSMC", "yes", "", "4", "sweep_initial_angle", _CONTROL_WHY),
    Headline("claim.lqg_tolerates_more_noise", "LQG tolerates more actuator noise than SOSMC", "yes", "", "4", "sweep_noise", _CONTROL_WHY),
    Headline("claim.lqg_holds_longer", "LQG holds the pendulum over the long run (impulses at 15 s, 30 s)", "yes", "", "4", "sweep_long_hold", _CONTROL_WHY),
    Headline("claim.shorter_pendulum_larger_angle", "shorter pendulums recover from larger deflections", "yes", "", "4", "sweep_length", _CONTROL_WHY),
    Headline("setup.run_duration_s", "simulation length of the impulse runs", 1.0, "s", "4", "sweep_impulse"),
    Headline("setup.impulse_start_s", "impulse start", 0.2, "s", "4", "sweep_impulse"),
    Headline("setup.impulse_duration_s", "impulse duration", 1e-3, "s", "4", "sweep_impulse"),
    Headline("setup.long_hold_duration_s", "long hold: run length", 45.0, "s", "4", "sweep_long_hold"),
)
"""Every headline number of the paper (section cited), in the order of the report's table."""


# ---------------------------------------------------------------------------------------------
# Stages


@dataclass
class StageResult:
    """What a stage hands back: tables (-> CSV), figures (-> PNG), other files, headline values.

    Keys of ``tables``, ``figures`` and ``files`` are file names without (tables, figures) or with
    (files) their suffix; ``values`` must be JSON-serialisable (floats, str, lists); ``notes`` are
    one-line statements of the choices the stage made, shown in the report.
    """

    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)
    values: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Stage:
    """One step of the report.

    ``run(cfg, settings)`` does the work. ``settings(cfg, quick)`` gives the stage's own settings
    (grid steps, sweep specs ...); ``sections`` names the config sections ``run`` reads;
    ``modules`` names the package modules whose code the result depends on. All three go into the
    stage's key.
    """

    name: str
    title: str
    run: Callable[[Config, Mapping[str, Any]], StageResult]
    sections: tuple[str, ...]
    modules: tuple[str, ...]
    settings: Callable[[Config, bool], dict[str, Any]] = lambda cfg, quick: {}
    caption: str = ""


class StageRecord(NamedTuple):
    """How one stage went in this report: ``ran``, ``reused`` or ``failed``."""

    name: str
    status: str
    seconds: float  # wall time in this report (small when reused)
    compute_seconds: float  # wall time of the run that produced the files
    key: str
    error: str | None = None


# ---------------------------------------------------------------------------------------------
# Code version and stage keys


def package_version() -> str:
    try:
        return metadata.version("spatialpend")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def _module_path(module: str) -> Path | None:
    """The source file of ``spatialpend_cli.<module>`` (a package maps to its __init__.py)."""
    base = PACKAGE_DIR.joinpath(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _in_package_imports(path: Path) -> set[str]:
    """Modules of this package that the file imports (relative or absolute, also inside functions)."""
    package = path.relative_to(PACKAGE_DIR).with_suffix("").parts[:-1]
    if path.name == "__init__.py":
        package = path.relative_to(PACKAGE_DIR).parts[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(package[: len(package) - node.level + 1])
                stem = base + (node.module.split(".") if node.module else [])
            elif node.module and node.module.startswith(PACKAGE_DIR.name):
                stem = node.module.split(".")[1:]
            else:
                continue
            found.add(".".join(stem))
            found.update(".".join([*stem, alias.name]) for alias in node.names)
        elif isinstance(node, ast.Import):
            found.update(".".join(a.name.split(".")[1:]) for a in node.names if a.name.startswith(PACKAGE_DIR.name + "."))
    return {name for name in found if name and _module_path(name) is not None}


def _package_files(path: Path) -> list[Path]:
    """A package's __init__ brings every module in its folder (registries import by name)."""
    if path.name == "__init__.py":
        return sorted(path.parent.glob("*.py"))
    return [path]


def source_closure(modules: Sequence[str]) -> list[Path]:
    """The source files of ``modules`` and of every in-package module they import, transitively.

    report.py itself is always included and never followed (it imports every stage's modules).
    """
    report_file = Path(__file__).resolve()
    seen: set[Path] = {report_file}
    todo = [p for m in modules if (p := _module_path(m)) is not None]
    while todo:
        for path in _package_files(todo.pop()):
            if path in seen:
                continue
            seen.add(path)
            todo.extend(_module_path(m) for m in _in_package_imports(path))
    return sorted(seen)


def code_version(modules: Sequence[str]) -> str:
    """Package version + a hash of the source the stage depends on."""
    digest = hashlib.sha256()
    for path in source_closure(modules):
        digest.update(path.relative_to(PACKAGE_DIR).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{package_version()}+{digest.hexdigest()[:12]}"


def stage_key(stage: Stage, cfg: Config, settings: Mapping[str, Any]) -> str:
    """Content hash of what the stage reads: its settings, config sections and code version."""
    content = {
        "stage": stage.name,
        "settings": settings,
        "config": {name: getattr(cfg, name).model_dump(mode="json") for name in stage.sections},
        "code": code_version(stage.modules),
    }
    return hashlib.sha256(json.dumps(content, sort_keys=True, default=str).encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------------------------
# Running the stages


def _manifest_path(folder: RunFolder, name: str) -> Path:
    return folder.path / CACHE_DIR / f"{name}.json"


def read_manifest(folder: RunFolder, name: str) -> dict[str, Any] | None:
    path = _manifest_path(folder, name)
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _reusable(manifest: dict[str, Any] | None, key: str, folder: RunFolder) -> bool:
    return bool(manifest) and manifest.get("key") == key and all(folder.has(name) for name in manifest["files"])


def _write_stage_result(folder: RunFolder, result: StageResult) -> list[str]:
    """Write a stage's tables, figures and files; the names written, in order."""
    written = []
    for stem, table in result.tables.items():
        written.append(folder.write_csv(f"{stem}.csv", table).name)
    for stem, figure in result.figures.items():
        written.append(folder.save_figure(f"{stem}.png", figure).name)
    for name, data in result.files.items():
        written.append(atomic_write_bytes(folder.file(name), data).name)
    return written


def run_stage(stage: Stage, cfg: Config, folder: RunFolder, quick: bool, force: bool = False) -> StageRecord:
    """Run one stage, or reuse its files when its key is unchanged; never raises for a stage error."""
    started = time.perf_counter()
    settings = stage.settings(cfg, quick)
    key = stage_key(stage, cfg, settings)
    manifest = read_manifest(folder, stage.name)
    if not force and _reusable(manifest, key, folder):
        return StageRecord(stage.name, "reused", time.perf_counter() - started, manifest["seconds"], key)
    try:
        result = stage.run(cfg, settings)
        files = _write_stage_result(folder, result)
    except Exception as exc:  # a stage's failure is reported, the other stages still run
        seconds = time.perf_counter() - started
        error = f"{type(exc).__name__}: {exc}".splitlines()[0]
        folder.write_json(f"{CACHE_DIR}/{stage.name}.json", {
            "key": None, "files": [], "values": {}, "notes": [], "seconds": seconds,
            "error": error, "traceback": traceback.format_exc(),
        })
        return StageRecord(stage.name, "failed", seconds, seconds, key, error)
    seconds = time.perf_counter() - started
    folder.write_json(f"{CACHE_DIR}/{stage.name}.json", {
        "key": key, "files": files, "values": json.loads(to_json(result.values)),
        "notes": list(result.notes), "seconds": seconds, "error": None,
    })
    return StageRecord(stage.name, "ran", seconds, seconds, key)


class ReportOutcome(NamedTuple):
    folder: RunFolder
    records: list[StageRecord]
    wall_time: float


def run_report(
    cfg: Config,
    folder: RunFolder,
    quick: bool = False,
    stages: Sequence[Stage] | None = None,
    force: bool = False,
    on_start: Callable[[int, int, Stage], None] = lambda i, n, s: None,
    on_done: Callable[[int, int, StageRecord], None] = lambda i, n, r: None,
) -> ReportOutcome:
    """Run (or reuse) every stage, then write report.md, report.html and provenance.json."""
    stages = STAGES if stages is None else stages
    started = time.perf_counter()
    records = []
    for index, stage in enumerate(stages, start=1):
        on_start(index, len(stages), stage)
        record = run_stage(stage, cfg, folder, quick, force)
        records.append(record)
        on_done(index, len(stages), record)
    manifests = {stage.name: read_manifest(folder, stage.name) or {} for stage in stages}
    table = headline_table(collect_values(manifests.values()), {r.name: r for r in records})
    folder.write_csv("headline_numbers.csv", table)
    folder.write_text("report.md", render_markdown(stages, manifests, records, table, quick))
    folder.write_text("report.html", render_html(stages, manifests, records, table, quick, folder))
    wall_time = time.perf_counter() - started
    folder.write_json("provenance.json", provenance(cfg, records, quick, wall_time))
    return ReportOutcome(folder, records, wall_time)


# ---------------------------------------------------------------------------------------------
# Headline table


def collect_values(manifests: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for manifest in manifests:
        values.update(manifest.get("values", {}))
    return values


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _format(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return "nan" if not math.isfinite(value) else f"{value:.4g}"
    return str(value)


def compare(headline: Headline, ours: Any) -> tuple[float | None, str]:
    """The ratio ours / paper (numbers only) and the comment for the table."""
    if ours is None:
        return None, ""
    if isinstance(headline.paper, str):
        verdict = str(ours).split(" ", 1)[0]
        return None, "agrees" if verdict == headline.paper else (headline.why or "differs")
    if not _is_number(ours):
        return None, headline.why or "no value"
    if headline.paper == 0:
        agrees = abs(ours) <= 1e-9 + headline.tolerance * 0.01
        return None, "agrees" if agrees else (headline.why or "differs")
    ratio = ours / headline.paper
    agrees = abs(ratio - 1) <= headline.tolerance
    return ratio, "agrees" if agrees else (headline.why or "differs")


def headline_table(values: Mapping[str, Any], records: Mapping[str, StageRecord]) -> pd.DataFrame:
    """One row per :data:`PAPER_HEADLINES` entry: paper, ours (from the run), ratio, comment."""
    rows = []
    for h in PAPER_HEADLINES:
        ours = values.get(h.key)
        ratio, comment = compare(h, ours)
        if ours is None:
            record = records.get(h.stage)
            if record is None:
                comment = f"stage {h.stage} not in this report"
            elif record.status == "failed":
                comment = f"stage {h.stage} failed: {record.error}"
            else:
                comment = f"stage {h.stage} gave no value"
        rows.append({
            "key": h.key, "quantity": h.quantity, "section": h.section, "unit": h.unit,
            "paper": h.paper, "ours": ours, "ratio": ratio, "comment": comment,
        })
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------------
# report.md and report.html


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
        "<h2>The paper's headline numbers beside ours</h2>",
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


# ---------------------------------------------------------------------------------------------
# Provenance


def git_commit(repo: Path = PACKAGE_DIR.parent) -> tuple[str | None, bool | None]:
    """(commit, working tree has changes) of the source checkout, or (None, None) outside git."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, timeout=10)
        if commit.returncode != 0:
            return None, None
        dirty = subprocess.run(["git", "status", "--porcelain", "--", PACKAGE_DIR.name], cwd=repo,
                               capture_output=True, text=True, timeout=10)
        return commit.stdout.strip(), bool(dirty.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


def provenance(cfg: Config, records: Sequence[StageRecord], quick: bool, wall_time: float) -> dict[str, Any]:
    commit, dirty = git_commit()
    return {
        "package": "spatialpend",
        "version": package_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "config_hash": cfg.content_hash(),
        "seeds": {"synthesis": cfg.synthesis.seed, "disturbance": cfg.disturbance.seed},
        "quick": quick,
        "wall_time_s": wall_time,
        "stages": [r._asdict() for r in records],
    }


# ---------------------------------------------------------------------------------------------
# Figure 5: the LQG loop's structure, from the design itself


def _spectral_abscissa(matrix: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvals(matrix).real))


def lqg_structure(A: np.ndarray, B: np.ndarray, C: np.ndarray, K_r: np.ndarray, K_f: np.ndarray,
                  noise_model: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Blocks and signals of the LQG loop (eqs 17, 22-24, 28-30), sized from the design matrices.

    The plant is the nonlinear one (eq 8) the simulator integrates; A, B, C are its linearisation,
    used by the filter. Returns (blocks, signals) for :func:`figures.lqg_block_diagram`.
    """
    n_x, n_u, n_y = A.shape[0], B.shape[1], C.shape[0]
    blocks = pd.DataFrame([
        ("gain", f"LQR gain\nu = -K_r x_hat\nK_r: {K_r.shape[0]}x{K_r.shape[1]}"),
        ("sum_u", "+"),
        ("plant", f"nonlinear plant (eq 8)\n{n_x} states, inputs tau2, f5\n"
                  f"max Re eig(A) = {_spectral_abscissa(A):+.2f} 1/s"),
        ("sum_y", "+"),
        ("kalman", f"Kalman filter (eqs 22-24)\nx_hat' = A x_hat + B u + K_f (y - C x_hat)\n"
                   f"K_f: {K_f.shape[0]}x{K_f.shape[1]}, noise model '{noise_model}'\n"
                   f"max Re eig(A - K_f C) = {_spectral_abscissa(A - K_f @ C):+.2f} 1/s"),
        ("w_d", f"w_d\nactuator noise on tau2, f5"),
        ("impulse", "impulse\n1 ms torque on alpha or beta"),
        ("w_n", f"w_n\nmeasurement noise on y"),
    ], columns=["block", "label"])
    signals = pd.DataFrame([
        ("gain", "sum_u", f"u [{n_u}]"),
        ("w_d", "sum_u", f"w_d [{n_u}]"),
        ("sum_u", "plant", "u + w_d"),
        ("impulse", "plant", "[1]"),
        ("plant", "sum_y", f"y = C x [{n_y}]"),
        ("w_n", "sum_y", f"w_n [{n_y}]"),
        ("sum_y", "kalman", f"y + w_n [{n_y}]"),
        ("gain", "kalman", "u"),
        ("kalman", "gain", f"x_hat [{n_x}]"),
    ], columns=["source", "target", "label"])
    return blocks, signals


# ---------------------------------------------------------------------------------------------
# The stages of the paper

STAGES: tuple[Stage, ...] = ()
"""The report's stages, in order (each reproduces one part of the paper)."""
