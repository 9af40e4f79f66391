"""The stage engine: a stage, its cache key, its manifest, running or reusing it.

A *stage* is a function from the resolved config and its own settings to tables, figures, files,
headline values and notes. Reuse: a stage's key is the hash of its settings, the config sections
it reads and its *code version* (provenance.code_version of the modules it names, which include
the module defining the stage). When the manifest ``.cache/<stage>.json`` holds the same key and
every file it lists exists, the stage is not called again. The manifest also keeps each figure's
caption (``plots.Plot.caption``) for the report's pages.
"""

from __future__ import annotations

import hashlib
import json
import resource
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, NamedTuple

import pandas as pd

from .. import sim
from ..config import Config
from ..output import RunFolder, atomic_write_bytes, to_json
from ..output.provenance import code_version

CACHE_DIR = ".cache"


@dataclass
class StageResult:
    """What a stage hands back: tables (-> CSV), figures (-> PNG), other files, headline values.

    Keys of ``tables``, ``figures`` and ``files`` are file names without (tables, figures) or with
    (files) their suffix; ``figures`` are plots.Plot (drawn when written); ``values`` must be
    JSON-serialisable (floats, str, lists); ``notes`` are one-line statements of the choices the
    stage made, shown in the report. ``summary`` and ``details`` (more tables) are what a
    command running the same study writes beside them; the report leaves them out.
    """

    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)
    values: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    details: dict[str, pd.DataFrame] = field(default_factory=dict)


@dataclass(frozen=True)
class Stage:
    """One step of the report.

    ``run(cfg, settings, workers)`` does the work (``workers``: processes it may use; results do
    not depend on it). ``settings(cfg, quick)`` gives the stage's own settings (sweep specs ...);
    ``sections`` names the config sections ``run`` reads; ``modules`` names the package modules
    whose code the result depends on. All three go into the stage's key. ``cost(cfg, settings)``
    estimates the run-steps ``run`` will take from its sizes alone (a cost.Cost; None: it runs no
    closed loop): the report's up-front estimate is their sum.
    """

    name: str
    title: str
    run: Callable[[Config, Mapping[str, Any], int], StageResult]
    sections: tuple[str, ...]
    modules: tuple[str, ...]
    settings: Callable[[Config, bool], dict[str, Any]] = lambda cfg, quick: {}
    caption: str = ""
    table: Callable[[Mapping[str, Any]], pd.DataFrame] | None = None   # shown in the section, from all stages' values
    cost: Callable[[Config, Mapping[str, Any]], Any] | None = None


class StageRecord(NamedTuple):
    """How one stage went in this report: ``ran``, ``reused`` or ``failed``."""

    name: str
    status: str
    seconds: float  # wall time in this report (small when reused)
    compute_seconds: float  # wall time of the run that produced the files
    key: str
    error: str | None = None


def stage_key(stage: Stage, cfg: Config, settings: Mapping[str, Any]) -> str:
    """Content hash of what the stage reads: its settings, config sections and code version."""
    content = {
        "stage": stage.name,
        "settings": settings,
        "config": {name: getattr(cfg, name).model_dump(mode="json") for name in stage.sections
                   if hasattr(cfg, name)},    # a section of a controller from outside is where a config uses it
        "code": code_version(stage.modules),
    }
    return hashlib.sha256(json.dumps(content, sort_keys=True, default=str).encode()).hexdigest()[:16]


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



def finished_since(stage: Stage, cfg: Config, folder: RunFolder, quick: bool, since: float) -> StageRecord | None:
    """The record of a stage that wrote its files and manifest at or after `since` (time.time()), its key
    current, else None. For a stage whose process died after finishing: its record never arrived."""
    try:
        written = folder.file(_manifest_name(stage.name)).stat().st_mtime
        key = stage_key(stage, cfg, stage.settings(cfg, quick))
    except Exception:           # no manifest, or the settings cannot be computed: not finished
        return None
    manifest = read_manifest(folder, stage.name)
    if written < since or not _reusable(manifest, key, folder):
        return None
    return StageRecord(stage.name, "ran", manifest["seconds"], manifest["seconds"], key)


def write_stage_result(folder: RunFolder, result: StageResult) -> list[str]:
    """Write a stage's tables, figures (drawn here) and files; the names written, in order."""
    written = []
    for stem, table in result.tables.items():
        written.append(folder.write_csv(f"{stem}.csv", table).name)
    for stem, plot in result.figures.items():
        written.append(folder.save_figure(f"{stem}.png", plot.figure()).name)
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


def cpu_time() -> float:
    """CPU seconds of this process (its threads) and of its children that have ended (a stage's own pools)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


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
        steps_before, cpu_before = sim.steps_taken(), cpu_time()
        result = stage.run(cfg, settings, workers)
        run_steps = sim.steps_taken() - steps_before
        files = write_stage_result(folder, result)
        cpu_seconds = cpu_time() - cpu_before
    except Exception as exc:  # one stage's failure must not lose the others' results
        return _failed(folder, stage, started, key, exc)
    seconds = time.perf_counter() - started
    captions = {f"{stem}.png": plot.caption for stem, plot in result.figures.items() if plot.caption}
    folder.write_json(_manifest_name(stage.name), {
        "key": key, "files": files, "values": json.loads(to_json(result.values)),
        "notes": list(result.notes), "captions": captions, "seconds": seconds, "error": None,
        "run_steps": run_steps, "cpu_seconds": cpu_seconds,
    })
    return StageRecord(stage.name, "ran", seconds, seconds, key)

