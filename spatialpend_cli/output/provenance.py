"""Where a result comes from: the package version, the source it depends on, the git commit.

:func:`code_version` hashes the *source closure* of some modules: their files and every in-package
module they import (relative or absolute, also inside functions), transitively. A sweep chunk's
digest uses the closure of the simulator and the chunk runner, a report stage's key the closure
of the stage's own modules; neither covers the report's rendering, so editing the report's CSS
reruns nothing.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import platform
import subprocess
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Sequence

PACKAGE_DIR = Path(__file__).resolve().parent.parent   # spatialpend_cli/


def package_version() -> str:
    try:
        return metadata.version("spatialpend")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def module_path(module: str) -> Path | None:
    """The source file of ``spatialpend_cli.<module>`` (a package maps to its __init__.py)."""
    base = PACKAGE_DIR.joinpath(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def in_package_imports(path: Path) -> set[str]:
    """Modules of this package that the file imports (relative or absolute, also inside functions)."""
    stat = path.stat()
    return set(_imports_of_version(path, stat.st_mtime_ns, stat.st_size))


@functools.lru_cache(maxsize=None)
def _imports_of_version(path: Path, mtime_ns: int, size: int) -> frozenset[str]:
    """in_package_imports of one version of a file (keyed by its modification time and size: the
    report asks for the same closures once per stage, and parsing is the cost)."""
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
    return frozenset(name for name in found if name and module_path(name) is not None)


def preload_imports() -> None:
    """Parse the imports of every module of the package now (before forking processes: they then share
    the parsed result instead of each parsing every file again)."""
    for path in PACKAGE_DIR.rglob("*.py"):
        in_package_imports(path)


def _package_files(path: Path) -> list[Path]:
    """A package's __init__ brings every module in its folder (registries import by name)."""
    if path.name == "__init__.py":
        return sorted(path.parent.glob("*.py"))
    return [path]


def source_closure(modules: Sequence[str]) -> list[Path]:
    """The source files of ``modules`` and of every in-package module they import, transitively."""
    seen: set[Path] = set()
    todo = [module_path(m) for m in modules]
    if None in todo:             # a renamed module left behind would silently drop out of every key
        raise ValueError(f"no module spatialpend_cli.{modules[todo.index(None)]}")
    while todo:
        for path in _package_files(todo.pop()):
            if path in seen:
                continue
            seen.add(path)
            todo.extend(module_path(m) for m in in_package_imports(path))
    return sorted(seen)


def code_version(modules: Sequence[str]) -> str:
    """Package version + a hash of the source ``modules`` depend on."""
    digest = hashlib.sha256()
    for path in source_closure(modules):
        digest.update(path.relative_to(PACKAGE_DIR).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{package_version()}+{digest.hexdigest()[:12]}"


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


def run_provenance(config_hash: str, seeds: dict[str, int], quick: bool, wall_time: float,
                   stages: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """provenance.json of a report: versions, commit, config hash, seeds, wall time per stage."""
    commit, dirty = git_commit()
    return {
        "package": "spatialpend",
        "version": package_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "config_hash": config_hash,
        "seeds": seeds,
        "quick": quick,
        "wall_time_s": wall_time,
        "stages": list(stages),
    }
