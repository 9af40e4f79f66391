"""The machine's C compiler: finding it, the strict compile of an export, and the shared library the
simulator loads (the exported source as it is, plus a software-in-the-loop shim).

The compiler is ``$CC`` (which may carry flags, ``CC="gcc -m64"``), else the first of cc, gcc, clang on
the PATH. Every build works in a temporary folder that is removed afterwards: a loaded library stays
mapped after its file is gone, so nothing is left beside the user's files.
"""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

from spatialpend_cli.control.export.cform import ExportError
from spatialpend_cli.control.export.source import EXACT_FLAGS, STRICT_FLAGS

CANDIDATES = ("cc", "gcc", "clang")
LIBRARY_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", *EXACT_FLAGS)
TIMEOUT_S = 120


class CompileError(ExportError):
    """The compiler refused the code, or there is none; the message is one line."""


def compiler() -> list[str] | None:
    """The C compiler's command ($CC, else cc, gcc or clang on the PATH), or None if there is none."""
    given = os.environ.get("CC", "").strip()
    if given:
        command = shlex.split(given)
        return command if shutil.which(command[0]) else None
    for name in CANDIDATES:
        if shutil.which(name):
            return [name]
    return None


def no_compiler_reason() -> str:
    given = os.environ.get("CC", "").strip()
    if given:
        return f"CC={given}: no such compiler on this machine"
    return f"no C compiler on this machine ({', '.join(CANDIDATES)}; or set CC)"


def _first_error(output: str) -> str:
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    errors = [line for line in lines if "error" in line or "warning" in line]
    return (errors or lines or ["(no message)"])[0]


def run_compiler(arguments: Sequence[str], cwd: Path) -> None:
    """Run the compiler with `arguments` in `cwd`; CompileError (its first message) if it fails."""
    command = compiler()
    if command is None:
        raise CompileError(no_compiler_reason())
    try:
        done = subprocess.run([*command, *arguments], cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CompileError(f"{' '.join(command)} failed to run ({exc})") from None
    if done.returncode != 0:
        raise CompileError(f"{' '.join(command)} refused the code: {_first_error(done.stderr + done.stdout)}")


def write_sources(folder: Path, files: Mapping[str, str]) -> None:
    for name, text in files.items():
        (folder / name).write_text(text)


def strict_compile(files: Mapping[str, str], source: str, extra: Sequence[str] = ()) -> str:
    """Compile `source` of `files` (name -> text) with the strict flags (and `extra`) to an object file
    that is thrown away; the command line as run. CompileError where the compiler complains."""
    with tempfile.TemporaryDirectory(prefix="spatialpend-export-") as work:
        write_sources(Path(work), files)
        arguments = [*STRICT_FLAGS, *extra, "-c", source, "-o", "law.o"]
        run_compiler(arguments, Path(work))
    return " ".join([*compiler(), *STRICT_FLAGS, *extra])


def shared_library(files: Mapping[str, str], sources: Sequence[str], load):
    """`load(path)` of a shared library built from `sources` among `files` (name -> text), e.g. ctypes.CDLL;
    the library file is removed once loaded."""
    with tempfile.TemporaryDirectory(prefix="spatialpend-sil-") as work:
        write_sources(Path(work), files)
        run_compiler([*LIBRARY_FLAGS, *sources, "-o", "law.so", "-lm"], Path(work))
        return load(str(Path(work) / "law.so"))


def executable(files: Mapping[str, str], sources: Sequence[str], flags: Sequence[str], work: Path) -> Path:
    """An executable built in `work` (made if need be) from `sources` among `files` with `flags` (a test's driver,
    the benchmark's timer)."""
    work.mkdir(parents=True, exist_ok=True)
    write_sources(work, files)
    run_compiler([*flags, *sources, "-o", "driver", "-lm"], work)
    return work / "driver"
