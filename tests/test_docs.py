"""The documentation as a tested promise: every `$ spatialpend ...` line in a code block of the
README and of docs/*.md runs as a user would copy it, from a scratch folder (a process each, forked from
one that has imported spatialpend: tests/forked_cli.py), and the site builds
with `mkdocs build --strict`.

The convention (docs/contributing.md, "Commands in the docs"):
- commands go in ```console blocks, one `$ spatialpend ...` per line, sample output below it;
- each page runs in its own scratch folder holding copies of the checkout's configs/ and
  examples/, its commands in the order they appear (a later command may use an earlier one's results);
- a command exits 0, unless its block is marked `<!-- docs-test: error -->` on the line just
  before it: then it exits 2 and prints the `error: ...` line shown under it;
- `<!-- docs-test: quick ARGS -->` marks a slow block: ARGS (e.g. `--quick`) is appended to each
  of its commands. Nothing is skipped.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from forked_cli import ForkedCli

REPO = Path(__file__).resolve().parent.parent
DOC_FILES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
README_MAX_LINES = 200

FENCE = re.compile(r"^\s*(```+|~~~+)\s*([\w+-]*)")   # indented too (in a list item)
MARKER = re.compile(r"^<!--\s*docs-test:\s*(\w+)\s*(.*?)\s*-->$")
MARKERS = ("error", "quick")


@dataclass(frozen=True)
class DocCommand:
    page: str            # file name, e.g. "getting-started.md"
    line: int            # 1-based line of the `$ spatialpend` line
    argv: tuple[str, ...]
    expected_error: str | None    # the `error: ...` line the command must print (error blocks)

    def __str__(self) -> str:
        return f"{self.page}:{self.line}"


def fenced_blocks(text: str):
    """(language, marker line or '', first line number, lines) of every fenced block, lines unindented."""
    lines = [line.strip() for line in text.splitlines()]
    i = 0
    while i < len(lines):
        opened = FENCE.match(lines[i])
        if not opened:
            i += 1
            continue
        fence, language = opened.groups()
        marker = lines[i - 1].strip() if i > 0 else ""
        start, i = i + 1, i + 1
        while i < len(lines) and not lines[i].startswith(fence[:3]):
            i += 1
        yield language, marker, start + 1, lines[start:i]
        i += 1


def page_commands(path: Path) -> list[DocCommand]:
    """The page's commands; ValueError where the page breaks the convention."""
    commands = []
    for language, marker, first_line, lines in fenced_blocks(path.read_text()):
        kind, extra = "", ""
        if marker.startswith("<!--") and "docs-test" in marker:
            found = MARKER.match(marker)
            if not found or found.group(1) not in MARKERS:
                raise ValueError(f"{path.name}:{first_line - 1}: unknown docs-test marker {marker!r} (one of {MARKERS})")
            kind, extra = found.groups()
        shown = [(n, line) for n, line in enumerate(lines, first_line) if line.startswith("$ spatialpend")]
        if shown and language != "console":
            raise ValueError(f"{path.name}:{shown[0][0]}: `$ spatialpend` lines go in a ```console block")
        if language == "console":
            bare = [n for n, line in enumerate(lines, first_line) if line.startswith("spatialpend ")]
            if bare:
                raise ValueError(f"{path.name}:{bare[0]}: a command line starts with `$ `")
        if kind and not shown:
            raise ValueError(f"{path.name}:{first_line - 1}: a docs-test marker on a block without commands")
        for index, (n, line) in enumerate(shown):
            argv = shlex.split(line[2:], comments=True)[1:]
            if kind == "quick":
                argv += shlex.split(extra)
            expected = None
            if kind == "error":
                end = shown[index + 1][0] if index + 1 < len(shown) else first_line + len(lines)
                errors = [out for m, out in enumerate(lines, first_line) if n < m < end and out.startswith("error: ")]
                if not errors:
                    raise ValueError(f"{path.name}:{n}: an error block shows no `error: ...` line under its command")
                expected = errors[0].strip()
            commands.append(DocCommand(path.name, n, tuple(argv), expected))
    return commands


def all_commands() -> list[DocCommand]:
    return [command for path in DOC_FILES for command in page_commands(path)]


COMMAND_ENV = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "100", "NO_COLOR": "1"}


@pytest.fixture(scope="module")
def forked_cli(tmp_path_factory):
    """The installed spatialpend's `main` in a process of its own per command, forked from one that has imported
    it (tests/forked_cli.py: the imports' second saved each time)."""
    cli = ForkedCli(sys.executable, COMMAND_ENV, tmp_path_factory.mktemp("forked_cli"))
    yield cli
    cli.close()


@pytest.fixture(scope="module")
def scratch_folders(tmp_path_factory):
    """One scratch folder per page, made when its first command runs: copies of configs/ and examples/."""
    folders: dict[str, Path] = {}

    def folder(page: str) -> Path:
        if page not in folders:
            path = tmp_path_factory.mktemp(page.replace(".", "_"))
            for name in ("configs", "examples"):
                if (REPO / name).is_dir():
                    shutil.copytree(REPO / name, path / name, symlinks=False)
            folders[page] = path
        return folders[page]

    return folder


def test_every_page_follows_the_convention_and_shows_commands():
    commands = all_commands()
    pages = {command.page for command in commands}
    assert "README.md" in pages and "getting-started.md" in pages
    assert any(command.expected_error for command in commands)


# A page's commands run in order in its scratch folder (a later one may read what an earlier one wrote): under
# pytest-xdist, on one worker; the pages are spread over the workers.
@pytest.mark.parametrize("command", [pytest.param(c, marks=pytest.mark.xdist_group(f"docs:{c.page}"))
                                     for c in all_commands()], ids=str)
def test_documented_command_runs_as_shown(command: DocCommand, scratch_folders, forked_cli):
    done = forked_cli.run(command.argv, scratch_folders(command.page), COMMAND_ENV, timeout=600)
    shown = f"{command}: spatialpend {shlex.join(command.argv)}\n{done.stdout[-3000:]}{done.stderr[-3000:]}"
    if command.expected_error is None:
        assert done.returncode == 0, shown
    else:
        assert done.returncode == 2, shown
        printed = [line.strip() for line in (done.stdout + done.stderr).splitlines()]
        assert command.expected_error in printed, shown


def test_the_readme_is_a_front_door():
    assert len((REPO / "README.md").read_text().splitlines()) <= README_MAX_LINES


def test_the_site_builds_strictly(tmp_path):
    built = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(REPO / "mkdocs.yml"),
                            "--site-dir", str(tmp_path / "site")], capture_output=True, text=True, timeout=600,
                           env={**os.environ, "MPLBACKEND": "Agg"})
    assert built.returncode == 0, built.stderr[-5000:]
    for page in ("index.html", "getting-started/index.html", "cli/index.html", "api/index.html"):
        assert (tmp_path / "site" / page).is_file(), page
