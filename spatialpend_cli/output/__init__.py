"""The output of a run: its folder (here) and where its results come from (provenance.py).

Run folders: one folder per run, built aside and swapped in whole, locked while in use.

- ``--out NAME`` names a folder under ``output.results_dir`` (``a/b`` nests); absolute paths,
  ``..``, names starting with ``.``, control characters and names too long for a file system are
  refused, and so is a symbolic link or a file on the way, or a run folder (runs never nest).
- A run holds an exclusive OS lock (``fcntl.flock``) on ``.NAME.lock`` beside its folder for its
  whole life; a second writer of the same folder fails at once, naming the holder's pid. The holder
  removes the lock file before it lets go; a writer that locked a file since removed tries again,
  so two writers never hold locks on two different files.
- A new run is built in ``.NAME.partial`` and renamed to ``NAME`` when it succeeds, so readers
  only ever see complete runs; a run that fails leaves nothing. An interrupted resumable run
  (a sweep, the report) keeps its ``.partial`` folder, which ``--resume`` continues (and which
  only ``--force`` discards).
- Continuing an existing folder (``--resume``, the report) works in place, under the lock alone.
- Every file is written to a temporary ``.part`` name and renamed into place; ``.part`` files left
  by a killed run are removed when the folder is next opened.
- A folder is marked as a spatialpend run and records the command that made it; ``force``
  replaces only folders carrying that mark, checked up front to be removable (nothing a user made
  is deleted), and another command may not continue it. A ``.NAME.partial`` or ``.NAME.old``
  without the mark is refused, never removed or renamed.
- A folder continued in place is never written through a symbolic link inside it, and a failure
  leaves it as it was; a failed new run also removes the parent folders it made.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path, PurePath
from typing import Any

from ..config.safe_yaml import excerpt

MARKER = ".spatialpend-run"          # its first line: the command that made the folder


class RunFolderError(ValueError):
    """A run folder cannot be used as asked (exists, in use, made by another command, not a run folder)."""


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


def figure_png(figure, dpi: int = 120) -> bytes:
    """A matplotlib figure as the PNG bytes every run folder stores (then closed)."""
    import io

    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(figure)
    return buffer.getvalue()


def atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def _json_default(value: Any) -> Any:
    # numpy scalars and arrays, Paths: the things library results hold.
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def _strict(value: Any) -> Any:
    """``value`` with every NaN and infinity as None (null): strict JSON, which every parser reads."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _strict(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(item) for item in value]
    if hasattr(value, "tolist"):
        return _strict(value.tolist())
    return value


def to_json(obj: Any) -> str:
    """``obj`` as strict JSON text (null for NaN and infinities; numpy values as plain numbers)."""
    return json.dumps(_strict(obj), indent=2, default=_json_default, allow_nan=False) + "\n"


def columns_csv(columns: Mapping[str, Any]) -> str:
    """Equal-length columns (name -> 1-D float64, int or bool array) as CSV text, byte for byte what pandas'
    ``DataFrame(columns).to_csv(index=False)`` writes for them (each value as Python's shortest round-trip
    repr, NaN as an empty field), without loading pandas: a single run's 10 001-row table is written
    by the process that ran it. The names are plain identifiers (no comma or quote to escape)."""
    rows = zip(*(column.tolist() for column in columns.values()))
    lines = [",".join(map(repr, row)) for row in rows]
    if any("nan" in line for line in lines):
        lines = [",".join("" if value != value else repr(value) for value in row) or '""'   # a blank row is quoted
                 for row in zip(*(column.tolist() for column in columns.values()))]
    return "".join(f"{line}\n" for line in [",".join(columns), *lines])


# The longest run folder name: NAME.partial and NAME.lock with a leading dot must fit a file name.
MAX_NAME_BYTES = 255 - len(".partial") - 1


def _check_part(part: str, shown: str) -> None:
    if any(ord(c) < 32 or ord(c) == 127 for c in part):
        raise RunFolderError(f"{shown}: holds a control character (a newline, a tab, a NUL); give a plain name")
    if len(os.fsencode(part)) > MAX_NAME_BYTES:
        raise RunFolderError(f"{shown}: a name of {len(os.fsencode(part))} bytes; at most {MAX_NAME_BYTES} per folder")


def run_path(root: Path | str, name: str) -> Path:
    """Where ``--out name`` puts a run: ``root/name``; RunFolderError for a name that would leave root, a
    name no file system takes, a file or link on the way, or a folder inside another run's folder."""
    parts = PurePath(name).parts
    if not parts or PurePath(name).is_absolute() or any(p == ".." or p.startswith(".") for p in parts):
        raise RunFolderError(f"--out {excerpt(name)}: give a folder name under {root} (no absolute path, no '..', "
                             "no leading '.'); set output.results_dir to write elsewhere")
    for part in parts:
        _check_part(part, f"--out {excerpt(name)}")
    path = Path(root)
    if path.exists() and not path.is_dir():
        raise RunFolderError(f"output.results_dir {excerpt(str(root))}: is a file, not a folder")
    for index, part in enumerate(parts):
        path = path / part
        if path.is_symlink():
            raise RunFolderError(f"{path}: is a symbolic link; spatialpend does not write through links, "
                                 "choose another --out")
        if index < len(parts) - 1:
            if path.exists() and not path.is_dir():
                raise RunFolderError(f"{path}: is a file, not a folder; choose another --out")
            if made_by(path) is not None:
                raise RunFolderError(f"{path}: is a run folder; a run folder cannot hold another, choose another --out")
    return path


def made_by(path: Path) -> str | None:
    """The command recorded in a run folder's marker, or None if ``path`` is not a run folder."""
    try:
        return (path / MARKER).read_text().split("\n", 1)[0].strip() or "unknown"
    except (FileNotFoundError, NotADirectoryError):
        return None


def _remove(path: Path) -> None:
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.exists():
        shutil.rmtree(path)


def _remove_run(path: Path) -> None:
    """Remove a folder spatialpend made (RunFolderError, naming what is in the way, if it cannot)."""
    try:
        _remove(path)
    except OSError as exc:
        raise RunFolderError(f"{exc.filename or path}: cannot be removed ({exc.strerror}); make it writable "
                             "or choose another --out") from None


def _refuse_links(folder: Path) -> None:
    """A folder continued in place is never written through a link inside it."""
    for inside, folders, files in os.walk(folder):
        for name in folders + files:
            if os.path.islink(os.path.join(inside, name)):
                raise RunFolderError(f"{os.path.join(inside, name)}: is a symbolic link; spatialpend does not write "
                                     "through links (remove it, or start afresh with --force)")


def _check_replaceable(path: Path) -> None:
    """A run folder ``--force`` replaces: no other run inside, and every folder in it writable (so it can
    be removed once the new run is in place; found now, before any work)."""
    for inside, folders, _ in os.walk(path):
        if Path(inside) != path and (Path(inside) / MARKER).exists():
            raise RunFolderError(f"{path}: holds another run folder ({inside}); move that first or choose another --out")
        if not os.access(inside, os.W_OK | os.X_OK, effective_ids=os.access in os.supports_effective_ids):
            raise RunFolderError(f"{inside}: is read-only, so {path} cannot be replaced; make it writable "
                                 "(chmod u+w) or choose another --out")


def _remove_part_files(folder: Path) -> None:
    for stale in folder.rglob(".*.part"):   # under the lock every .part is a killed run's leftover
        stale.unlink(missing_ok=True)


def _lock_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.lock")


def _lock(path: Path) -> int:
    """An exclusive flock on ``.NAME.lock`` beside ``path`` (file descriptor); RunFolderError if held."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lock_path = _lock_path(path)
    while True:
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            raise RunFolderError(f"{lock_path}: cannot open the run's lock file ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise RunFolderError(f"{path}: in use by another spatialpend run (pid {holder}); wait for it to end "
                                 "or choose another --out") from None
        try:
            current = os.stat(lock_path, follow_symlinks=False)
        except FileNotFoundError:
            current = None
        mine = os.fstat(fd)
        if current is not None and (current.st_ino, current.st_dev) == (mine.st_ino, mine.st_dev):
            break
        os.close(fd)                   # the previous holder removed this file as we locked it
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def _holder(fd: int) -> str:
    # The holder writes its pid right after it takes the lock: give it a moment to do so.
    for _ in range(50):
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
        if text:
            return text
        time.sleep(0.01)
    return "unknown"


def _refuse_other_command(path: Path, maker: str, command: str) -> None:
    if maker != command:
        raise RunFolderError(f"{path}: a run folder made by `{maker}`, not `{command}`; pass --force to "
                             "replace it or choose another --out")


class RunFolder:
    """The folder one run writes into; every write is atomic. Use it as a context manager.

    ``path`` is where the run lives once complete; ``file(name)`` is where to write now (inside
    the ``.partial`` folder until the run is committed).
    """

    def __init__(self, path: Path, work: Path | None = None, lock_fd: int | None = None, resumable: bool = False):
        self.path = Path(path)
        self.work = Path(work) if work is not None else self.path
        self.resumable = resumable
        self._lock_fd = lock_fd
        self._created: list[Path] = []
        self.continued = False         # an existing folder continued in place (--resume): a failure keeps it

    @classmethod
    def create(
        cls,
        root: Path | str,
        name: str | None = None,
        command: str = "run",
        force: bool = False,
        resume: bool = False,
        resumable: bool | None = None,
    ) -> "RunFolder":
        """Lock and open the run folder ``root/name`` (``name`` defaults to command + time).

        An existing folder is an error unless ``resume`` (continue it in place; only one made by
        ``command``) or ``force`` (build a new run beside it that replaces it on commit; only a run
        folder). ``resumable`` (default: ``resume``) says whether ``--resume`` exists for this
        command: messages offer it, and an interrupted run keeps its partial folder for it.
        """
        resumable = resume if resumable is None else resumable
        if name is None:
            name = f"{command}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
        path = run_path(root, name)
        created = [p for p in (path.parent, *path.parent.parents) if not p.exists()]   # deepest first
        lock_fd = _lock(path)
        folder = cls(path, path, lock_fd, resumable)
        folder._created = created
        try:
            folder.work, folder.continued = cls._prepare(path, command, force, resume, resumable)
        except BaseException:
            folder.release()
            folder._remove_created()
            raise
        return folder

    @staticmethod
    def _prepare(path: Path, command: str, force: bool, resume: bool, resumable: bool) -> tuple[Path, bool]:
        """Under the lock: check the existing folder, clear leftovers; the folder to write into, and
        whether it is an existing one continued in place.

        Only what carries spatialpend's marker is ever removed or renamed: a user's own ``.NAME.old`` or
        ``.NAME.partial`` (or a link of that name) is refused before anything is touched."""
        partial = path.with_name(f".{path.name}.partial")
        old = path.with_name(f".{path.name}.old")
        for leftover in (old, partial):
            if leftover.is_symlink() or (leftover.exists() and made_by(leftover) is None):
                raise RunFolderError(f"{leftover}: not made by spatialpend; move it away or choose another --out")
        if old.exists() and not path.exists():             # a swap killed half-way: the old run stays
            os.replace(old, path)
        _remove_run(old)
        existing = path.exists()
        if existing and (path.is_file() or (made_by(path) is None and any(path.iterdir()))):
            raise RunFolderError(f"{path}: exists and is not a spatialpend run folder; choose another --out")
        maker = made_by(path) if existing else None
        if resume and not force:
            # continue the complete folder in place, else an interrupted or killed run's partial one
            target = path if maker is not None else partial
            maker = maker or made_by(partial)
            if maker is not None:
                _refuse_other_command(path, maker, command)
                _refuse_links(target)
                if target == path:
                    _remove_run(partial)
                _remove_part_files(target)
                return target, True
        elif maker is not None and not force:
            _refuse_other_command(path, maker, command)
            hint = " or --resume to continue it" if resumable else ""
            raise RunFolderError(f"{path}: a run folder already exists; pass --force to replace it{hint}")
        elif resumable and not force and made_by(partial) == command:   # never discard resumable work unasked
            raise RunFolderError(f"{path}: an interrupted run is kept in {partial.name}; pass --resume to continue "
                                 "it or --force to start afresh")
        if maker is not None:
            _check_replaceable(path)
        _remove_run(partial)
        partial.mkdir()
        (partial / MARKER).write_text(f"{command}\n")
        return partial, False

    # -- the life of a run ------------------------------------------------------------------

    def __enter__(self) -> "RunFolder":
        return self

    def __exit__(self, kind, value, traceback) -> None:
        kept = kind is None or (self.resumable and issubclass(kind, KeyboardInterrupt))
        try:
            if kind is None:
                self.commit()
            elif not kept:
                self.discard()
        finally:
            self.release()
            if not kept:
                self._remove_created()

    def _remove_created(self) -> None:
        """The parent folders this run made, where they are still empty (a failed run leaves nothing)."""
        for parent in self._created:
            try:
                parent.rmdir()
            except OSError:
                return

    def commit(self) -> None:
        """Swap the finished run into place (readers see the old run, nothing, or the new one)."""
        if self.work == self.path:
            return
        if self.path.exists():
            old = self.path.with_name(f".{self.path.name}.old")
            os.replace(self.path, old)
            os.replace(self.work, self.path)
            _remove_run(old)
        else:
            os.replace(self.work, self.path)
        self.work = self.path

    def discard(self) -> None:
        """Remove what this run built (a folder it continued in place is left as it was)."""
        if self.work != self.path and not self.continued:
            _remove(self.work)

    def release(self) -> None:
        """Remove the lock file and let go of the lock (in that order: see the module docstring)."""
        if self._lock_fd is not None:
            _lock_path(self.path).unlink(missing_ok=True)
            os.close(self._lock_fd)
            self._lock_fd = None

    # -- writing --------------------------------------------------------------------------

    def file(self, name: str) -> Path:
        return self.work / name

    def has(self, name: str) -> bool:
        return self.file(name).exists()

    def write_text(self, name: str, text: str) -> Path:
        return atomic_write_text(self.file(name), text)

    def write_json(self, name: str, obj: Any) -> Path:
        return self.write_text(name, to_json(obj))

    def write_csv(self, name: str, frame) -> Path:
        """Write a pandas DataFrame (no index column)."""
        return self.write_text(name, frame.to_csv(index=False))

    def write_bytes(self, name: str, data: bytes) -> Path:
        return atomic_write_bytes(self.file(name), data)

    def save_figure(self, name: str, figure, dpi: int = 120) -> Path:
        """Save a matplotlib figure as PNG and close it."""
        return self.write_bytes(name, figure_png(figure, dpi))

    def write_config(self, config, name: str = "config.yaml") -> Path:
        from ..config import dump_config

        return self.write_text(name, dump_config(config, header="resolved configuration of this run"))
