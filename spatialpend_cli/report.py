"""The reproduction report: every stage of the paper, reused by content hash, set beside the paper.

A *stage* (synthesis, workspace, joint space, linearisation, LQG design, the example recovery, each
sweep) is a function from the resolved config and its own settings to tables, figures and
headline values. :func:`run_report` runs the stages in order and writes everything into one
folder (``results/report`` by default):

- one CSV per table and one PNG per figure, named by the stage (``fig03_workspace.png`` ...);
- ``.cache/<stage>.json``, the stage's manifest: its key, the files it wrote and its values;
- ``report.md`` and ``report.html`` (every figure, the notes of each stage and the headline table:
  each number of :data:`PAPER_HEADLINES` beside ours, the ratio and a comment where they differ);
- ``provenance.json`` (package version, git commit, config hash, seeds, wall time per stage);
- ``thumbnails/`` and ``readme_section.md``: the README's "Reproducing the paper" as of this run.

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
import os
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

from .config import DEFAULT_CALIBRATED_CONFIG, DEFAULT_SWEEPS_DIR, Config, with_overrides, with_sections
from .linearize import PAPER_A, PAPER_B, matrix_records
from .mechanism import PAPER_LENGTHS_MM
from .results import RunFolder, atomic_write_bytes, to_json
from .sweeps import (
    PAPER_IMPULSE_DEVIATION_deg,
    PAPER_IMPULSE_LIMIT_mNm,
    PAPER_INITIAL_ANGLE_LIMIT_deg,
    PAPER_LENGTH_LIMIT_mNm,
    PAPER_LENGTH_MAX_ANGLE_deg,
    PAPER_NOISE_BAND,
    PAPER_IMPULSE_CHECKS,
    deviation_at,
    quick_sweep_update,
)

PACKAGE_DIR = Path(__file__).resolve().parent
CACHE_DIR = ".cache"

# ---------------------------------------------------------------------------------------------
# The paper's headline numbers (data, not code): NOTES.md "The paper's headline numbers". Each is
# transcribed once, beside the code that compares with it (linearize, mechanism, sweeps); K_r only here.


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
        Headline(f"{name}[{i},{j}]", f"{name}[{i + 1},{j + 1}]", float(value), "SI", "3.2", stage, why)
        for i, row in enumerate(values, start=first_row)
        for j, value in enumerate(row)
        if not (skip_zeros and value == 0)
    ]


LENGTH_LABELS = {0.5: "L/2", 1.0: "L", 2.0: "2L", 3.0: "3L"}  # length factor -> the paper's label
_NOISE_WHY = "NOTES 9: distribution and sample rate of the noise are not given; " + _CONTROL_WHY
_PAPER_K_R = [
    [2.27, 0, 0, 1.44, 21.71, 0, 0, 7.07],
    [0, -6.83, 1.43, 0, 0, -60.07, 7.07, 0],
]


PAPER_HEADLINES: tuple[Headline, ...] = (
    *(Headline(f"{name}_mm", f"GA link length {name}", value, "mm", "2.2", "synth",
               "NOTES 8: GA bounds, region and W are not given; ours are stated in the config")
      for name, value in zip(("L1", "L2", "L3", "L4"), PAPER_LENGTHS_MM)),
    Headline("joint_space_reachable_fraction", "joint space reachable, theta2 in [0, 360) deg, s5 in [-300, 300] mm", 1.0, "fraction (1 = complete)", "2.2", "jointspace", "", 1e-9),
    # zeros of A and B are structural (the sign pattern agrees, NOTES 1); K_r's zeros are claims
    *_matrix_headlines("A", PAPER_A[4:], 4, "linearize", _A_WHY, skip_zeros=True),
    *_matrix_headlines("B", PAPER_B[4:], 4, "linearize", _A_WHY, skip_zeros=True),
    *_matrix_headlines("K_r", _PAPER_K_R, 0, "lqg", _K_WHY, skip_zeros=False),
    *(Headline(f"impulse_limit_alpha_mNm.{c}", f"largest alpha impulse recovered, {c.upper()}",
               PAPER_IMPULSE_LIMIT_mNm[(c, "alpha")], "mN m (1 ms)", "4", "sweep_impulse", _IMPULSE_WHY)
      for c in ("sosmc", "lqg")),
    *(Headline(f"max_{a}_deg_at_{m:g}mNm.{c}", f"max |{a}| at a {m:g} mN m {a} impulse, {c.upper()}", value,
               "deg", "4", "sweep_impulse", _IMPULSE_WHY)
      for (c, a, m), value in PAPER_IMPULSE_DEVIATION_deg.items()),
    *(Headline(f"initial_limit_{a}_deg.{c}",
               f"largest {'initial alpha' if a == 'alpha' else 'negative initial beta'} recovered, {c.upper()}",
               value, "deg", "4", "sweep_initial_angle", _CONTROL_WHY)
      for (c, a), value in PAPER_INITIAL_ANGLE_LIMIT_deg.items()),
    *(Headline(f"noise_limit_{key}.{c}", f"actuator noise band tolerated on {actuator}, {c.upper()}", band, unit,
               "4", "sweep_noise", _NOISE_WHY)
      for c, band in PAPER_NOISE_BAND.items()
      for key, actuator, unit in (("tau2_Nm", "tau2", "+- N m"), ("f5_N", "f5", "+- N"))),
    *(
        Headline(f"length_impulse_limit_mNm.{LENGTH_LABELS[f]}", f"length study (LQG): largest alpha impulse, {LENGTH_LABELS[f]}", value, "mN m (1 ms)", "4", "sweep_length", _IMPULSE_WHY)
        for f, value in PAPER_LENGTH_LIMIT_mNm.items()
    ),
    *(
        Headline(f"length_max_angle_deg.{LENGTH_LABELS[f]}", f"length study (LQG): max angle at that impulse, {LENGTH_LABELS[f]}", value, "deg", "4", "sweep_length", _IMPULSE_WHY)
        for f, value in PAPER_LENGTH_MAX_ANGLE_deg.items()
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

    ``run(cfg, settings, workers)`` does the work (``workers``: processes it may use; results do
    not depend on it). ``settings(cfg, quick)`` gives the stage's own settings (sweep specs ...);
    ``sections`` names the config sections ``run`` reads; ``modules`` names the package modules
    whose code the result depends on. All three go into the stage's key.
    """

    name: str
    title: str
    run: Callable[[Config, Mapping[str, Any], int], StageResult]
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


def _manifest_name(stage_name: str) -> str:
    return f"{CACHE_DIR}/{stage_name}.json"


def read_manifest(folder: RunFolder, stage_name: str) -> dict[str, Any] | None:
    """The stage's manifest from the last report into ``folder`` (None if there is none)."""
    try:
        return json.loads(folder.file(_manifest_name(stage_name)).read_text())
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


def _one_line(exc: BaseException, limit: int = 300) -> str:
    """The exception's type and the first lines of its message, on one line."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()][:3]
    return f"{type(exc).__name__}: {' / '.join(lines)}"[:limit]


def _failed(folder: RunFolder, stage: Stage, started: float, key: str | None, exc: BaseException) -> StageRecord:
    """Record ``exc`` as the stage's failure (its traceback kept in the manifest)."""
    seconds = time.perf_counter() - started
    error = _one_line(exc)
    folder.write_json(_manifest_name(stage.name), {
        "key": None, "files": [], "values": {}, "notes": [], "seconds": seconds,
        "error": error, "traceback": traceback.format_exc(),
    })
    return StageRecord(stage.name, "failed", seconds, seconds, key or "", error)


def run_stage(stage: Stage, cfg: Config, folder: RunFolder, quick: bool, force: bool = False,
              workers: int = 1) -> StageRecord:
    """Run one stage, or reuse its files when its key is unchanged; a stage's error is recorded, not raised."""
    started = time.perf_counter()
    key = None
    try:
        settings = stage.settings(cfg, quick)
        key = stage_key(stage, cfg, settings)
        manifest = read_manifest(folder, stage.name)
        if not force and _reusable(manifest, key, folder):
            return StageRecord(stage.name, "reused", time.perf_counter() - started, manifest["seconds"], key)
        result = stage.run(cfg, settings, workers)
        files = _write_stage_result(folder, result)
    except Exception as exc:  # one stage's failure must not lose the others' results
        return _failed(folder, stage, started, key, exc)
    seconds = time.perf_counter() - started
    folder.write_json(_manifest_name(stage.name), {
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
    workers: int = 1,
    on_start: Callable[[int, int, Stage], None] = lambda i, n, s: None,
    on_done: Callable[[int, int, StageRecord], None] = lambda i, n, r: None,
) -> ReportOutcome:
    """Run (or reuse) every stage, then write report.md, report.html and provenance.json."""
    stages = STAGES if stages is None else stages
    started = time.perf_counter()
    records = []
    for index, stage in enumerate(stages, start=1):
        on_start(index, len(stages), stage)
        record = run_stage(stage, cfg, folder, quick, force, workers)
        records.append(record)
        on_done(index, len(stages), record)
    manifests = {stage.name: read_manifest(folder, stage.name) or {} for stage in stages}
    table = headline_table(collect_values(manifests.values()), {r.name: r for r in records})
    folder.write_csv("headline_numbers.csv", table)
    folder.write_text("report.md", render_markdown(stages, manifests, records, table, quick))
    folder.write_text("report.html", render_html(stages, manifests, records, table, quick, folder))
    wall_time = time.perf_counter() - started
    folder.write_json("provenance.json", provenance(cfg, records, quick, wall_time))
    for name in README_FIGURES:
        if folder.has(name):
            atomic_write_bytes(folder.file(f"thumbnails/{name}"), thumbnail(folder.file(name)))
    folder.write_text("readme_section.md", readme_section(records, table, quick, wall_time))
    return ReportOutcome(folder, records, wall_time)


# ---------------------------------------------------------------------------------------------
# Material for the README's "Reproducing the paper" section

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
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return f"{value:.4g}"
    return str(value)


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
                comment = f"stage {h.stage} failed (its section says why)"
            else:
                comment = f"stage {h.stage} gave no value (its notes say why)"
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
                  noise_model: str, impulse_duration_s: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Blocks and signals of the LQG loop (eqs 17, 22-24, 28-30), sized from the design matrices.

    The plant is the nonlinear one (eq 8) the simulator integrates; A, B, C are its linearisation,
    used by the filter. Returns (blocks, signals) for :func:`figures.lqg_block_diagram`.
    """
    n_x, n_u, n_y = A.shape[0], B.shape[1], C.shape[0]
    blocks = pd.DataFrame([
        ("gain", f"LQR gain (eq 20)\nu = -K_r x_hat\nK_r: {K_r.shape[0]}x{K_r.shape[1]}\n"
                 f"Re eig(A-BK_r) <= {_spectral_abscissa(A - B @ K_r):.2f}"),
        ("sum_u", "+"),
        ("plant", f"nonlinear plant (eq 8)\n{n_x} states, inputs tau2, f5\n"
                  f"max Re eig(A) = {_spectral_abscissa(A):+.2f} 1/s"),
        ("sum_y", "+"),
        ("kalman", f"Kalman filter (eqs 22-24)\nx_hat' = A x_hat + B u + K_f (y - C x_hat)\n"
                   f"K_f: {K_f.shape[0]}x{K_f.shape[1]}, noise model '{noise_model}'\n"
                   f"max Re eig(A - K_f C) = {_spectral_abscissa(A - K_f @ C):+.2f} 1/s"),
        ("w_d", "w_d\nactuator noise on tau2, f5"),
        ("impulse", f"impulse\n{impulse_duration_s * 1e3:g} ms torque on alpha or beta"),
        ("w_n", "w_n\nmeasurement noise on y"),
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
# Configs the stages derive from the report's


# ---------------------------------------------------------------------------------------------
# The stages of the paper: section 2 (mechanism)


def _mm_text(values: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ") mm"


def stage_synth(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Section 2.2: GA link synthesis with eq 5, beside the paper's lengths under the same fitness."""
    from . import figures
    from .mechanism import synth_tables

    tables = synth_tables(cfg)
    s = tables.summary
    best = s["best_lengths_mm"]
    return StageResult(
        tables={"ga_convergence": tables.history},
        figures={"ga_convergence": figures.figure_ga_convergence(tables.history, s["paper"]["fitness"])},
        values={f"{name}_mm": value for name, value in best.items()},
        notes=[f"GA best L = {_mm_text(best.values())}; {s['comparison']}",
               f"{s['population']} individuals x {s['generations']} generations, seed {s['seed']}, "
               f"fitness grid of {s['fitness']['grid_points']} inputs (configs: synthesis section)"],
    )


def stage_workspace(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Figure 3: density and LCI of the pivot points over the input grid."""
    from . import figures
    from .mechanism import workspace_tables

    tables = workspace_tables(cfg)
    s = tables.summary
    lengths = _mm_text(s["link_lengths_mm"])
    return StageResult(
        tables={"fig03_workspace": tables.density},
        figures={"fig03_workspace": figures.figure_workspace(tables.density, f" (L = {lengths})", s["equilibrium_pivot_mm"])},
        notes=[f"L = {lengths}, {s['branch']} branch: {s['reachable_points']} reachable pivot points over "
               f"{s['grid']['theta2_points']} x {s['grid']['s5_points']} inputs, {s['occupied_area_mm2']:.0f} mm^2 "
               f"covered in {s['density_bin_mm']:g} mm bins; LCI from {s['lci_min']:.3g} to {s['lci_max']:.3g} "
               f"(mean {s['lci_mean']:.3g})"],
    )


def stage_jointspace(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Figure 4: reachable / unreachable / near-singular inputs; is the joint space complete?"""
    from . import figures
    from .mechanism import jointspace_tables

    tables = jointspace_tables(cfg)
    s = tables.summary
    return StageResult(
        tables={"fig04_jointspace": tables.joint},
        figures={"fig04_jointspace": figures.figure_jointspace(tables.joint, f" (L = {_mm_text(s['link_lengths_mm'])})")},
        values={"joint_space_reachable_fraction": s["reachable_fraction"]},
        notes=[s["statement"], f"near-singular ({s['near_singular_rule']}): {100 * s['near_singular_fraction']:.2f} % "
               f"of the inputs (NOTES item 7)"],
    )


# ---------------------------------------------------------------------------------------------
# Section 3.2: linearisation and the LQG design (Figure 5)


def _matrix_table(matrix: np.ndarray, rows: Sequence[str], columns: Sequence[str]) -> pd.DataFrame:
    return pd.DataFrame(matrix_records(matrix, rows, columns))


def _entries(name: str, matrix: np.ndarray) -> dict[str, float]:
    return {f"{name}[{i},{j}]": float(v) for (i, j), v in np.ndenumerate(matrix)}


def stage_linearize(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Section 3.2: A, B of the nonlinear plant about x_e, derived from Table 1."""
    from . import dynamics

    q_eq = np.asarray(cfg.equilibrium_q())
    A, B = (np.asarray(m, dtype=float) for m in dynamics.linearize(cfg.plant_params(), q_eq))
    eigenvalues = np.linalg.eigvals(A)
    unstable = np.sort(eigenvalues.real[eigenvalues.real > 1e-9])[::-1]
    return StageResult(
        tables={"linearization_A": _matrix_table(A, dynamics.STATE_NAMES, dynamics.STATE_NAMES),
                "linearization_B": _matrix_table(B, dynamics.STATE_NAMES, dynamics.INPUT_NAMES)},
        values={**_entries("A", A), **_entries("B", B)},
        notes=[f"x_e: theta2 = {cfg.equilibrium.theta2_deg:g} deg, s5 = {cfg.equilibrium.s5_mm:g} mm, pendulum upright "
               "(NOTES reading); A, B from the derived dynamics with Table 1, not tuned to the paper (NOTES item 1)",
               "open-loop unstable eigenvalues of A: " + ", ".join(f"{v:.3f}" for v in unstable) + " 1/s"],
    )


def _calibrated_settings(path: Path) -> Callable[[Config, bool], dict[str, Any]]:
    """The calibrated config's plant keys (``spatialpend calibrate --write-config`` writes them)."""
    def settings(cfg: Config, quick: bool) -> dict[str, Any]:
        import yaml

        return {"file": Path(path).name, "plant": (yaml.safe_load(Path(path).read_text()) or {}).get("plant", {})}
    return settings


def stage_calibrated(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Section 3.2, NOTES item 1: A, B from Table 1 and from the calibrated parameters, beside the paper's."""
    from . import linearize as lin

    calibrated = with_sections(cfg, {"plant": settings["plant"]}, "report stage settings")
    q_eq = np.asarray(cfg.equilibrium_q())
    models = {"table1": lin.linear_model(cfg.plant_params(), q_eq), "calibrated": lin.linear_model(calibrated.plant_params(), q_eq)}
    rows = []
    for name, model in models.items():
        for row in lin.comparison_rows(model.A, model.B):
            rows.append({"parameters": name, **row})
    table = pd.DataFrame(rows)
    rms = {name: float(np.sqrt(np.mean(np.square(lin.relative_differences(m.A, m.B))))) for name, m in models.items()}
    stiffness = {name: lin.gravity_stiffness_from_matrices(m.A, m.B) for name, m in models.items()}
    fitted = ", ".join(f"{key} = {value:.4g}" for key, value in settings["plant"].items())
    return StageResult(
        tables={"calibration_A_B": table},
        notes=[f"Table 1: A, B entries differ from the paper's by {100 * rms['table1']:.1f} % (rms); gravity stiffness "
               f"m g l = {stiffness['table1']:.3f} N m/rad",
               f"calibrated parameters ({settings['file']}: {fitted}): {100 * rms['calibrated']:.2f} % (rms), "
               f"m g l = {stiffness['calibrated']:.3f} N m/rad; the paper's matrices imply "
               f"{lin.gravity_stiffness_from_matrices(lin.PAPER_A, lin.PAPER_B):.3f} N m/rad",
               "every figure of this report uses the configured (Table 1) parameters, not the calibrated ones"],
    )


def stage_lqg(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Section 3.2, Figure 5: K_r (eqs 18-21), the Kalman gain (eqs 22-27) and the loop's block diagram."""
    from . import dynamics, figures
    from .control import lqg

    design = lqg.LQG.from_config(cfg)  # the controller the simulations run
    A, B, K_r, K_f, C = design.A, design.B, design.K_r, design.K_f, lqg.OUTPUT_MATRIX
    blocks, signals = lqg_structure(A, B, C, K_r, K_f, cfg.kalman.noise_model, cfg.disturbance.impulse_duration_s)
    diagram = pd.concat([blocks.assign(kind="block"), signals.assign(kind="signal")], ignore_index=True)
    return StageResult(
        tables={"fig05_lqg_diagram": diagram[["kind", "block", "source", "target", "label"]],
                "lqg_K_r": _matrix_table(K_r, dynamics.INPUT_NAMES, dynamics.STATE_NAMES),
                "lqg_K_f": _matrix_table(K_f, dynamics.STATE_NAMES, dynamics.OUTPUT_NAMES)},
        figures={"fig05_lqg_diagram": figures.lqg_block_diagram(blocks, signals)},
        values=_entries("K_r", K_r),
        notes=[f"Q = diag(1, 1, 1, 1, 1, 1, rho, rho), rho = {cfg.lqr.rho:g}; R = gamma I, gamma = {cfg.lqr.gamma:g} "
               "(symmetric reading of the printed Q, NOTES item 3)",
               f"closed loop: max Re eig(A - B K_r) = {_spectral_abscissa(A - B @ K_r):.3f} 1/s, "
               f"max Re eig(A - K_f C) = {_spectral_abscissa(A - K_f @ C):.3f} 1/s; "
               f"Kalman noise model '{cfg.kalman.noise_model}' (NOTES item 11)"],
    )


# ---------------------------------------------------------------------------------------------
# Section 4: an example LQG recovery, animated (the paper's Online Resource 1)


def mechanism_frames(x: np.ndarray, params, tilt_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Linkage polylines A-B-C-D (n, 4, 3) and pendulum pivot-tip segments (n, 2, 3), in m, from states (n, 8).

    ``tilt_scale`` multiplies alpha and beta of the drawn pendulum (a recovery's tilt is a fraction
    of a degree, invisible at true scale); the linkage is always drawn as it is.
    """
    from . import dynamics

    q = x[:, : dynamics.N_Q] * np.array([1.0, 1.0, tilt_scale, tilt_scale])
    poses = dynamics.body_poses(q, params)
    a = np.broadcast_to([params.links.L1, 0.0, 0.0], poses["link2"].position.shape)
    b = 2 * poses["link2"].position - a  # link centres are at mid-length
    c = 2 * poses["link3"].position - b
    d = poses["slider"].position
    pivot = poses["link3"].position
    tip = pivot + params.pendulum_length * poses["pendulum"].rotation[..., :, 2]
    return np.stack([a, b, c, d], axis=1), np.stack([pivot, tip], axis=1)


def recovery_config(cfg: Config, settings: Mapping[str, Any]) -> Config:
    """The configured plant under LQG, hit by the stage's impulse, without noise."""
    return with_sections(cfg, {
        "simulation": {"controller": "lqg", "duration_s": settings["duration_s"]},
        "disturbance": {"impulse_mNm": settings["impulse_mNm"], "impulse_axis": settings["axis"],
                        "alpha0_deg": 0.0, "beta0_deg": 0.0, "noise_tau2_Nm": 0.0, "noise_f5_N": 0.0,
                        "measurement_noise_angle_deg": 0.0, "measurement_noise_s5_mm": 0.0,
                        "impulse_repeat_starts_s": []},
    }, "report stage settings")


def _recovery_settings(cfg: Config, quick: bool) -> dict[str, Any]:
    # Large enough to see the recovery (the tolerable alpha impulse is a few hundred mN m for 1 ms,
    # NOTES item 5), small enough to be recovered.
    return {"impulse_mNm": 400.0, "axis": "alpha", "duration_s": 2.0, "frames": 40 if quick else 100, "fps": 20,
            "tilt_scale": 20.0}


def stage_recovery(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """One LQG recovery from an alpha impulse on the nonlinear plant: time series and animation.gif."""
    import tempfile

    from . import figures, simulate

    run_cfg = recovery_config(cfg, settings)
    result = simulate.simulate_configs([run_cfg], record=True)
    params = run_cfg.plant_params()
    x, u = result.x[0], result.u[0]
    keep = np.isfinite(x).all(axis=1)  # samples after a run ended are NaN
    linkage, pendulum = mechanism_frames(x[keep], params, settings["tilt_scale"])
    drawable = np.isfinite(linkage).all(axis=(1, 2)) & np.isfinite(pendulum).all(axis=(1, 2))
    keep[keep] = drawable  # the loop may fail to close on the last samples of a run that left the workspace
    linkage, pendulum = linkage[drawable], pendulum[drawable]
    angles = np.degrees(x[keep][:, 2:4])
    series = pd.DataFrame({
        "t_s": result.t[keep], "theta2_deg": np.degrees(x[keep, 0]), "s5_mm": 1e3 * x[keep, 1],
        "alpha_deg": angles[:, 0], "beta_deg": angles[:, 1], "tau2_Nm": u[keep, 0], "f5_N": u[keep, 1],
        "pivot_x_mm": 1e3 * pendulum[:, 0, 0], "pivot_y_mm": 1e3 * pendulum[:, 0, 1],
    })
    frames = np.unique(np.linspace(0, len(series) - 1, settings["frames"]).round().astype(int))
    lo, hi = (v / 1e3 for v in cfg.mechanism.s5_range_mm)
    rail = np.array([[0.0, lo, 0.0], [0.0, hi, 0.0]])
    status = str(result.status[0])
    title = (f"LQG recovery from a {settings['impulse_mNm']:g} mN m, "
             f"{cfg.disturbance.impulse_duration_s * 1e3:g} ms {settings['axis']} impulse at "
             f"{cfg.disturbance.impulse_start_s:g} s ({status})")
    from matplotlib import animation as mpl_animation

    names = ["animation.gif"] + (["animation.mp4"] if mpl_animation.writers.is_available("ffmpeg") else [])
    files = {}
    with tempfile.TemporaryDirectory() as scratch:
        for name in names:
            figures.mechanism_animation(series["t_s"].to_numpy(), linkage, pendulum, angles, rail, Path(scratch) / name,
                                        frames, fps=settings["fps"], title=title, tilt_scale=settings["tilt_scale"])
            files[name] = (Path(scratch) / name).read_bytes()
    return StageResult(
        tables={"animation": series},
        files=files,
        notes=[f"{title}: max |alpha| = {np.degrees(result.max_abs_alpha[0]):.2f} deg, "
               f"max |beta| = {np.degrees(result.max_abs_beta[0]):.2f} deg, settling time "
               f"{result.settling_time[0]:.3g} s; the drawn tilt is {settings['tilt_scale']:g} x the true one, "
               f"the linkage true scale; {len(frames)} frames at {settings['fps']} fps "
               f"({settings['duration_s']:g} s simulated play in {len(frames) / settings['fps']:.1f} s); "
               "animation.csv holds every sample"],
    )


# ---------------------------------------------------------------------------------------------
# Section 4: the sweeps (Figures 6-10), run through sweeps.py on the report's config

SWEEP_FIGURE_NAMES = {  # sweeps.py figure name -> the report's file stem (two-digit figure numbers)
    "fig6_impulse_alpha": "fig06_impulse_alpha",
    "fig7_impulse_beta": "fig07_impulse_beta",
    "fig8_initial_angle": "fig08_initial_angle",
    "fig9_long_hold": "fig09_long_hold",
    "fig10_length": "fig10_length",
}
"""(mN m, axis) where the paper quotes a deviation."""


def find_spec(sweeps_dir: Path, kind: str):
    """The sweep spec of ``kind`` in ``sweeps_dir`` (the first YAML file whose kind matches)."""
    from .sweeps import load_spec

    for path in sorted(Path(sweeps_dir).glob("*.yaml")):
        spec = load_spec(path)
        if spec.kind == kind:
            return spec
    raise FileNotFoundError(f"{sweeps_dir}: no sweep spec of kind {kind!r}")


def _sweep_settings(sweeps_dir: Path, kind: str) -> Callable[[Config, bool], dict[str, Any]]:
    def settings(cfg: Config, quick: bool) -> dict[str, Any]:
        spec = find_spec(sweeps_dir, kind)
        data = spec.model_dump(mode="json")
        if kind == "impulse":  # the paper quotes deviations at these magnitudes: always simulate them
            data["magnitudes_mNm"] = sorted({*data["magnitudes_mNm"], *(m for m, _ in PAPER_IMPULSE_CHECKS)})
        if quick:
            data.update(quick_sweep_update(type(spec).model_validate(data)))
        return {"spec": data}
    return settings


def _yes_no(flag: bool) -> str:
    """The verdict word a claim's value starts with (compare() reads it)."""
    return "yes" if flag else "no"


def _limit(limits: pd.DataFrame, column: str, **labels) -> float | None:
    rows = limits
    for key, value in labels.items():
        rows = rows[rows[key] == value]
    return float(rows[column].iloc[0]) if len(rows) else None


def _bracket_notes(limits: pd.DataFrame, column: str, unit: str) -> list[str]:
    return [f"{r['controller']} {r.get('axis', '')} ({r['criterion']}): limit {r[column]:g} {unit} is the bracket's top "
            "(never failed below it); raise the spec's bisection.high" for r in limits.to_dict("records") if not r["bracketed"]]


def _primary(limits: pd.DataFrame, spec) -> pd.DataFrame:
    """The limits under the spec's first criterion ("stabilised": back upright by the end, the paper's reading)."""
    return limits[limits["criterion"] == spec.primary_criterion]


def _other_criteria_notes(limits: pd.DataFrame, spec, column: str, unit: str, labels: Sequence[str]) -> list[str]:
    """One line per limit under the spec's other criteria (e.g. "survived": no fall, maybe unsettled)."""
    others = limits[limits["criterion"] != spec.primary_criterion]
    return [f"under the '{r['criterion']}' criterion (statuses {', '.join(spec.criteria[r['criterion']])}): "
            f"{' '.join(str(r[k]) for k in labels)}: limit {r[column]:.4g} {unit}" for r in others.to_dict("records")]


def impulse_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    """Headline values of the impulse sweep: limits, the paper's deviation checks, settling, set-up."""
    all_limits, cases = output.tables["impulse_limits"], output.tables["impulse_cases"]
    limits = _primary(all_limits, spec)
    values: dict[str, Any] = {}
    for controller in spec.controllers:
        values[f"impulse_limit_alpha_mNm.{controller}"] = _limit(limits, "limit_mNm", controller=controller, axis="alpha")
        for magnitude, axis in PAPER_IMPULSE_CHECKS:
            values[f"max_{axis}_deg_at_{magnitude:g}mNm.{controller}"] = deviation_at(cases, controller, axis, magnitude)
    # settling is compared where both controllers recover and the impulse moves the pendulum out of
    # the settle band (otherwise the settling time is 0 for both)
    recovered = cases[(cases.status == "stabilised") & (cases.replicate == 0) & (cases.settling_time_s > 0)]
    settle = recovered.groupby(["axis", "magnitude_mNm", "controller"])["settling_time_s"].first().unstack("controller")
    notes = []
    both = settle.reindex(columns=["sosmc", "lqg"]).dropna()
    if len(both):
        faster = float((both.sosmc < both.lqg).mean())
        values["claim.sosmc_settles_faster"] = (
            f"{_yes_no(faster > 0.5)} (SOSMC faster in {100 * faster:.0f} % of the {len(both)} swept impulse(s) "
            "both recover from; "
            f"median settling SOSMC {both.sosmc.median():.3g} s, LQG {both.lqg.median():.3g} s)")
    else:
        values["claim.sosmc_settles_faster"] = "undecided (no swept impulse took both controllers out of the settle band and back)"
    lim = {c: _limit(limits, "limit_mNm", controller=c, axis="alpha") for c in ("sosmc", "lqg")}
    if None not in lim.values():
        values["claim.lqg_tolerates_larger_impulse"] = (
            f"{_yes_no(lim['lqg'] > lim['sosmc'])} (alpha: LQG {lim['lqg']:.4g}, SOSMC {lim['sosmc']:.4g} mN m)")
    values["setup.run_duration_s"] = spec.duration_s
    values["setup.impulse_start_s"] = cfg.disturbance.impulse_start_s
    values["setup.impulse_duration_s"] = cfg.disturbance.impulse_duration_s
    for r in limits.to_dict("records"):
        notes.append(f"{r['controller']}, {r['axis']}: largest recovered impulse {r['limit_mNm']:.4g} mN m "
                     f"= {r['limit_angular_impulse_Nms']:.3g} N m s (first failure {r['first_failure_mNm']:.4g} mN m), "
                     f"max deviation there {r['max_deviation_at_limit_deg']:.3g} deg")
    notes += _other_criteria_notes(all_limits, spec, "limit_mNm", "mN m", ("controller", "axis"))
    return values, notes + _bracket_notes(all_limits, "limit_mNm", "mN m")


def initial_angle_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    all_limits = output.tables["initial_angle_limits"]
    limits = _primary(all_limits, spec)
    values = {f"initial_limit_{r['axis']}_deg.{r['controller']}": r["limit_deg"] for r in limits.to_dict("records")}
    both = {c: [abs(values.get(f"initial_limit_{a}_deg.{c}") or 0.0) for a in ("alpha", "beta")] for c in ("sosmc", "lqg")}
    if all(f"initial_limit_{a}_deg.{c}" in values for a in ("alpha", "beta") for c in ("sosmc", "lqg")):
        larger = all(l > s for l, s in zip(both["lqg"], both["sosmc"]))
        values["claim.lqg_tolerates_larger_initial_angle"] = (
            f"{_yes_no(larger)} (|alpha0|, |beta0| limits: LQG {both['lqg'][0]:.3g}, {both['lqg'][1]:.3g} deg; "
            f"SOSMC {both['sosmc'][0]:.3g}, {both['sosmc'][1]:.3g} deg)")
    fractions = output.summary.get("roa_recovered_fraction", {})
    notes = [f"{r['controller']}, {r['axis']}: largest recovered initial tilt {r['limit_deg']:.3g} deg "
             f"(first failure {r['first_failure_deg']:.3g} deg)" for r in limits.to_dict("records")]
    notes += [f"region of attraction map: {c} recovers {100 * f:.0f} % of the (alpha0, beta0) grid" for c, f in fractions.items()]
    lowest = output.summary.get("lowest_lci_by_outcome", {})
    if {"ended", "survived"} <= lowest.keys():
        ended, survived = lowest["ended"], lowest["survived"]
        separated = ended["lowest_lci_max"] < survived["lowest_lci_min"]
        notes.append(
            f"smallest pivot LCI along the Figure 8 runs: {ended['lowest_lci_min']:.3g}..{ended['lowest_lci_max']:.3g} "
            f"for the {ended['runs']} that fell or left the workspace, {survived['lowest_lci_min']:.3g}.."
            f"{survived['lowest_lci_max']:.3g} for the {survived['runs']} that stayed up"
            + (": every failure went through a near-singular pose, i.e. the recovery drove the linkage onto a "
               "singular curve of its joint space (NOTES item 7), which the linear designs do not see" if separated else ""))
    notes += _other_criteria_notes(all_limits, spec, "limit_deg", "deg", ("controller", "axis"))
    return values, notes + _bracket_notes(all_limits, "limit_deg", "deg")


def noise_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    tolerated = output.summary["largest_band_tolerated"]
    values: dict[str, Any] = {}
    for controller, band in tolerated.items():
        values[f"noise_limit_tau2_Nm.{controller}"] = band
        values[f"noise_limit_f5_N.{controller}"] = band
    if {"sosmc", "lqg"} <= set(tolerated):
        values["claim.lqg_tolerates_more_noise"] = (
            f"{_yes_no(tolerated['lqg'] > tolerated['sosmc'])} (LQG +-{tolerated['lqg']:g}, SOSMC +-{tolerated['sosmc']:g})")
    top = max(spec.bands)
    notes = [output.summary["noise"],
             f"one band for both actuators (+- band N m on tau2 and +- band N on f5), as the paper's numbers pair them; "
             f"tolerated = every band up to it has success rate >= {spec.required_success_rate:g}"]
    notes += [f"{c}: tolerated the largest band swept (+-{top:g}); the true limit is higher" for c, b in tolerated.items() if b >= top]
    return values, notes


def length_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    all_limits = output.tables["length_limits"]
    limits = _primary(all_limits, spec)
    values: dict[str, Any] = {}
    for r in limits.to_dict("records"):
        label = LENGTH_LABELS.get(r["length_factor"], f"{r['length_factor']:g}L")
        values[f"length_impulse_limit_mNm.{label}"] = r["limit_mNm"]
        values[f"length_max_angle_deg.{label}"] = r["max_deviation_at_limit_deg"]
    ordered = limits.sort_values("length_factor")
    angles = ordered["max_deviation_at_limit_deg"].to_numpy()
    values["claim.shorter_pendulum_larger_angle"] = (
        f"{_yes_no(bool(np.all(np.diff(angles) < 0)))} (max angle at the limit: "
        + ", ".join(f"{LENGTH_LABELS.get(f, f'{f:g}L')} {a:.3g} deg" for f, a in zip(ordered.length_factor, angles)) + ")")
    notes = [output.summary["length_scaling"]]
    notes += _other_criteria_notes(all_limits, spec, "limit_mNm", "mN m", ("controller", "length_factor"))
    return values, notes + _bracket_notes(all_limits, "limit_mNm", "mN m")


def long_hold_values(output, spec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    runs = output.tables["long_hold_runs"]
    status = {r["controller"]: r["status"] for r in runs[runs.replicate == 0].to_dict("records")}
    values: dict[str, Any] = {"setup.long_hold_duration_s": spec.duration_s}
    if "lqg" in status:
        values["claim.lqg_holds_longer"] = (
            f"{_yes_no(status['lqg'] == 'stabilised')} (" + ", ".join(f"{c}: {s}" for c, s in status.items()) + ")")
    notes = [output.summary["disturbance"], "dexterous region: " + output.summary["dexterous_region"]]
    notes += [f"{r['controller']}: {r['status']}, pivot drift up to {r['max_pivot_drift_mm']:.3g} mm, min LCI {r['min_lci']:.3g}, "
              f"{'inside' if r['inside_dexterous_region'] else 'outside'} the dexterous region" for r in runs.to_dict("records")]
    return values, notes


SWEEP_VALUES = {
    "impulse": impulse_values,
    "initial_angle": initial_angle_values,
    "noise": noise_values,
    "length": length_values,
    "long_hold": long_hold_values,
}


def _sweep_runner(kind: str) -> Callable[[Config, Mapping[str, Any], int], StageResult]:
    def run(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
        from pydantic import TypeAdapter

        from . import sweeps

        spec = TypeAdapter(sweeps.AnySpec).validate_python(settings["spec"])
        base = with_overrides(cfg, spec.config_overrides, "sweep spec config_overrides")
        output = sweeps.SWEEPS[kind][1](spec, base, sweeps.ChunkRunner(workers=workers))
        values, notes = SWEEP_VALUES[kind](output, spec, base)
        figures_, tables = {}, dict(output.tables)
        for name, (figure, data) in output.figures.items():
            stem = SWEEP_FIGURE_NAMES.get(name, name)
            tables[stem] = data
            if figure is not None:
                figures_[stem] = figure
        notes.append("stabilised means: " + output.summary["stabilised_means"])
        notes.append(f"runs on the report's config (not the spec's base_config) with the spec's overrides "
                     f"{spec.config_overrides or 'none'}; {spec.seeds_per_value} seed(s) per value")
        return StageResult(tables=tables, figures=figures_, values=values, notes=notes)
    return run


def quick_overrides(cfg: Config) -> list[str]:
    """``--set`` overrides of ``report --quick``: coarser grids, a shorter GA and a longer time step.

    Each is only ever coarser than what ``cfg`` asks for, so a test can make a quick report coarser
    still. The sweeps get fewer values and seeds from :func:`quick_sweep_update`.
    """
    m, s, sim = cfg.mechanism, cfg.synthesis, cfg.simulation
    dt = max(sim.dt_s, 2e-4)
    return [
        f"mechanism.theta2_step_deg={max(m.theta2_step_deg, 2.0)}",
        f"mechanism.s5_step_mm={max(m.s5_step_mm, 2.0)}",
        f"synthesis.grid_theta2_step_deg={max(s.grid_theta2_step_deg, 4.0)}",
        f"synthesis.grid_s5_step_mm={max(s.grid_s5_step_mm, 4.0)}",
        f"synthesis.generations={min(s.generations, 15)}",
        f"simulation.dt_s={dt}",
        f"simulation.control_period_s={max(sim.control_period_s, dt)}",
    ]


PLANT = ("mechanism", "plant", "equilibrium")
CLOSED_LOOP = (*PLANT, "lqr", "kalman", "sosmc", "simulation", "disturbance")

SWEEP_STAGES = (  # (sweep kind, title)
    ("impulse", "Figures 6 and 7: impulse responses and the largest recoverable impulse"),
    ("initial_angle", "Figure 8: initial angles, their limits and the region of attraction"),
    ("noise", "Actuator noise bands"),
    ("long_hold", "Figure 9: the long hold with repeated impulses"),
    ("length", "Figure 10: pendulum length"),
)


def report_stages(sweeps_dir: Path = DEFAULT_SWEEPS_DIR,
                  calibrated_config: Path = DEFAULT_CALIBRATED_CONFIG) -> tuple[Stage, ...]:
    """The report's stages, in order; the sweeps read their specs from ``sweeps_dir``, the calibrated
    stage its parameters from ``calibrated_config``."""
    return (
        Stage("synth", "Section 2.2: GA link synthesis (eq 5)", stage_synth, ("mechanism", "synthesis"), ("mechanism", "figures")),
        Stage("workspace", "Figure 3: dexterous workspace", stage_workspace, ("mechanism", "workspace", "equilibrium"), ("mechanism", "figures")),
        Stage("jointspace", "Figure 4: joint space", stage_jointspace, ("mechanism", "workspace"), ("mechanism", "figures")),
        Stage("linearize", "Section 3.2: linearisation about the upright equilibrium", stage_linearize, PLANT, ("dynamics",)),
        Stage("calibrated", "Section 3.2: a parameter set calibrated to the paper's A and B", stage_calibrated,
              PLANT, ("linearize",), _calibrated_settings(calibrated_config)),
        Stage("lqg", "Figure 5: the LQG loop and its gains", stage_lqg, (*PLANT, "lqr", "kalman", "disturbance"),
              ("control.lqg", "figures")),
        Stage("recovery", "An LQG recovery from an impulse, animated (Online Resource 1)", stage_recovery,
              CLOSED_LOOP, ("simulate", "figures"), _recovery_settings),
        *(Stage(f"sweep_{kind}", title, _sweep_runner(kind), CLOSED_LOOP, ("sweeps", "simulate", "figures"),
                _sweep_settings(sweeps_dir, kind)) for kind, title in SWEEP_STAGES),
    )


STAGES: tuple[Stage, ...] = report_stages()
"""The report's stages, in order (each reproduces one part of the paper)."""
