"""Run folders: atomic writes, no silent overwrite, nothing a user made deleted."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from spatialpend_cli.results import MARKER, RunFolder, RunFolderError, atomic_write_text


def test_writes_are_complete_and_leave_no_temporaries(tmp_path: Path):
    folder = RunFolder.create(tmp_path, "run1", command="test")
    folder.write_csv("t.csv", pd.DataFrame({"a": [1, 2]}))
    folder.write_json("summary.json", {"x": 1.5})
    assert pd.read_csv(folder.file("t.csv"))["a"].tolist() == [1, 2]
    assert sorted(p.name for p in folder.path.iterdir()) == sorted([MARKER, "t.csv", "summary.json"])


def test_interrupted_write_keeps_previous_file(tmp_path: Path):
    target = tmp_path / "data.txt"
    atomic_write_text(target, "complete")

    class Boom(Exception):
        pass

    class Exploding(str):
        def encode(self, *args):
            raise Boom

    with pytest.raises(Boom):
        atomic_write_text(target, Exploding("partial"))
    assert target.read_text() == "complete"
    assert [p.name for p in tmp_path.iterdir()] == ["data.txt"]


def test_existing_run_needs_force_or_resume(tmp_path: Path):
    first = RunFolder.create(tmp_path, "run", command="a")
    first.write_text("keep.txt", "1")
    with pytest.raises(RunFolderError, match="--force"):
        RunFolder.create(tmp_path, "run", command="a")
    resumed = RunFolder.create(tmp_path, "run", command="a", resume=True)
    assert resumed.has("keep.txt")
    replaced = RunFolder.create(tmp_path, "run", command="a", force=True)
    assert not replaced.has("keep.txt")


def test_force_never_deletes_a_folder_that_is_not_a_run(tmp_path: Path):
    mine = tmp_path / "my-notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(RunFolderError, match="not a spatialpend run folder"):
        RunFolder.create(tmp_path, "my-notes", force=True)
    assert (mine / "thesis.tex").read_text() == "precious"


def test_default_name_comes_from_command(tmp_path: Path):
    folder = RunFolder.create(tmp_path, None, command="workspace")
    assert folder.path.parent == tmp_path and folder.path.name.startswith("workspace-")


def test_written_files_follow_the_umask(tmp_path: Path):
    import os

    mask = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o644
