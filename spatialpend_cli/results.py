"""Run folders: one folder per run, atomic writes, and resume bookkeeping.

Every file is written to a temporary name in the same folder and renamed into place, so a run that
is interrupted never leaves a file that looks complete. A folder is marked as a spatialpend run;
``force`` replaces only folders carrying that mark, so nothing a user made is ever deleted.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from datetime import datetime
from pathlib import Path
from typing import Any

MARKER = ".spatialpend-run"


class RunFolderError(ValueError):
    """A run folder cannot be used as asked (exists without --force, or is not a run folder)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        # mkstemp makes the file private (0600); results are ordinary files (0666 less the umask).
        os.fchmod(handle, 0o666 & ~_umask())
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def _json_default(value: Any) -> Any:
    # numpy scalars and arrays, Paths: the things library results hold.
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def to_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, default=_json_default, allow_nan=True) + "\n"


class RunFolder:
    """The folder one run writes into; every write is atomic."""

    def __init__(self, path: Path):
        self.path = Path(path)

    @classmethod
    def create(
        cls,
        root: Path | str,
        name: str | None = None,
        command: str = "run",
        force: bool = False,
        resume: bool = False,
    ) -> "RunFolder":
        """Make the run folder ``root/name`` (``name`` defaults to command + time).

        A ``name`` with a path separator is used as a path of its own. An existing folder is an
        error unless ``resume`` (keep its files) or ``force`` (replace it; only a run folder).
        """
        if name is None:
            name = f"{command}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
        path = Path(name) if (os.sep in name or Path(name).is_absolute()) else Path(root) / name
        if path.exists():
            is_run = (path / MARKER).exists()
            if resume and is_run:
                return cls(path)
            if not is_run and (path.is_file() or any(path.iterdir())):
                raise RunFolderError(f"{path}: exists and is not a spatialpend run folder; choose another --out")
            if is_run and not force:
                raise RunFolderError(f"{path}: a run folder already exists; pass --force to replace it or --resume to continue it")
            if is_run:
                shutil.rmtree(path)
        path.mkdir(parents=True, exist_ok=True)
        (path / MARKER).write_text(f"{command}\n")
        return cls(path)

    def file(self, name: str) -> Path:
        return self.path / name

    def has(self, name: str) -> bool:
        return self.file(name).exists()

    def write_text(self, name: str, text: str) -> Path:
        return atomic_write_text(self.file(name), text)

    def write_json(self, name: str, obj: Any) -> Path:
        return self.write_text(name, to_json(obj))

    def write_csv(self, name: str, frame) -> Path:
        """Write a pandas DataFrame (no index column)."""
        return self.write_text(name, frame.to_csv(index=False))

    def save_figure(self, name: str, figure, dpi: int = 120) -> Path:
        """Save a matplotlib figure as PNG and close it."""
        import io

        import matplotlib.pyplot as plt

        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
        plt.close(figure)
        return atomic_write_bytes(self.file(name), buffer.getvalue())

    def write_config(self, config, name: str = "config.yaml") -> Path:
        from .config import dump_config

        return self.write_text(name, dump_config(config, header="resolved configuration of this run"))
