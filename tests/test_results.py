"""Run folders: atomic writes, locked while in use, swapped in whole, nothing a user made deleted."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
import pytest

from spatialpend_cli.output import MARKER, RunFolder, RunFolderError, atomic_write_text, made_by


def test_writes_are_complete_and_leave_no_temporaries(tmp_path: Path):
    with RunFolder.create(tmp_path, "run1", command="test") as folder:
        folder.write_csv("t.csv", pd.DataFrame({"a": [1, 2]}))
        folder.write_json("summary.json", {"x": 1.5})
        assert not folder.path.exists()          # built aside until it is complete
    assert pd.read_csv(folder.path / "t.csv")["a"].tolist() == [1, 2]
    assert sorted(p.name for p in folder.path.iterdir()) == sorted([MARKER, "t.csv", "summary.json"])
    assert [p.name for p in tmp_path.iterdir()] == ["run1"]   # no lock file, no partial folder left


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


def make_run(root: Path, name: str, command: str = "a", text: str = "1", **options) -> RunFolder:
    with RunFolder.create(root, name, command=command, **options) as folder:
        folder.write_text("keep.txt", text)
    return folder


def test_existing_run_needs_force_or_resume(tmp_path: Path):
    make_run(tmp_path, "run")
    with pytest.raises(RunFolderError, match="--force to replace it or --resume"):
        RunFolder.create(tmp_path, "run", command="a", resumable=True)
    with pytest.raises(RunFolderError, match="--force to replace it$"):   # no --resume where there is none
        RunFolder.create(tmp_path, "run", command="a")
    with RunFolder.create(tmp_path, "run", command="a", resume=True) as resumed:
        assert resumed.has("keep.txt") and resumed.file("keep.txt").parent == resumed.path   # in place
    with RunFolder.create(tmp_path, "run", command="a", force=True) as replaced:
        assert not replaced.has("keep.txt")
        assert (tmp_path / "run" / "keep.txt").exists()    # the old run stays readable until the swap
    assert not (tmp_path / "run" / "keep.txt").exists()


def test_a_failed_run_leaves_nothing_and_keeps_the_old_one(tmp_path: Path):
    with pytest.raises(RuntimeError):
        with RunFolder.create(tmp_path, "new", command="a") as folder:
            folder.write_text("half.txt", "x")
            raise RuntimeError
    assert list(tmp_path.iterdir()) == []
    make_run(tmp_path, "old", text="old")
    with pytest.raises(RuntimeError):
        with RunFolder.create(tmp_path, "old", command="a", force=True) as folder:
            folder.write_text("keep.txt", "new")
            raise RuntimeError
    assert (tmp_path / "old" / "keep.txt").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["old"]


def test_an_interrupted_resumable_run_is_continued_by_resume(tmp_path: Path):
    with pytest.raises(KeyboardInterrupt):
        with RunFolder.create(tmp_path, "sweep", command="s", resumable=True) as folder:
            folder.write_text("chunk-0.csv", "done")
            raise KeyboardInterrupt
    assert not (tmp_path / "sweep").exists()              # readers never see the unfinished run
    with RunFolder.create(tmp_path, "sweep", command="s", resume=True) as resumed:
        assert resumed.has("chunk-0.csv")
    assert (tmp_path / "sweep" / "chunk-0.csv").read_text() == "done"
    with pytest.raises(KeyboardInterrupt):
        with RunFolder.create(tmp_path, "other", command="s", resumable=True) as folder:
            folder.write_text("chunk-0.csv", "done")
            raise KeyboardInterrupt
    with pytest.raises(RunFolderError, match="an interrupted run is kept in .other.partial; pass --resume"):
        RunFolder.create(tmp_path, "other", command="s", resumable=True)    # resumable work is not dropped unasked
    with RunFolder.create(tmp_path, "other", command="s", resumable=True, force=True) as fresh:
        assert not fresh.has("chunk-0.csv")


def test_what_a_killed_run_leaves_is_cleared_by_the_next_run(tmp_path: Path):
    killed = tmp_path / ".run.partial"                    # SIGKILL: no cleanup ran, the OS dropped the lock
    killed.mkdir()
    (killed / MARKER).write_text("simulate\n")
    (killed / "timeseries.csv").write_text("half")
    with RunFolder.create(tmp_path, "run", command="simulate") as folder:   # nothing to resume: no --force needed
        assert not folder.has("timeseries.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_second_writer_fails_at_once_naming_the_holder(tmp_path: Path):
    with RunFolder.create(tmp_path, "busy", command="a"):
        for options in ({}, {"force": True}, {"resume": True}):
            with pytest.raises(RunFolderError, match=rf"in use by another spatialpend run \(pid {os.getpid()}\)"):
                RunFolder.create(tmp_path, "busy", command="a", **options)
    make_run(tmp_path, "busy", force=True)                 # free again once the holder is done


def test_the_folder_records_its_command_and_another_command_refuses_it(tmp_path: Path):
    make_run(tmp_path, "run", command="simulate")
    assert made_by(tmp_path / "run") == "simulate"
    with pytest.raises(RunFolderError, match="made by `simulate`, not `sweep-impulse`; pass --force"):
        RunFolder.create(tmp_path, "run", command="sweep-impulse", resume=True)
    make_run(tmp_path, "run", command="sweep-impulse", force=True)
    assert made_by(tmp_path / "run") == "sweep-impulse"


def test_stale_part_files_are_removed_when_the_folder_is_next_opened(tmp_path: Path):
    make_run(tmp_path, "run")
    stale = tmp_path / "run" / ".chunk.csv.abc123.part"     # what a SIGKILL during a write leaves
    stale.write_text("half")
    with RunFolder.create(tmp_path, "run", command="a", resume=True):
        assert not stale.exists()


def test_force_never_deletes_a_folder_that_is_not_a_run(tmp_path: Path):
    mine = tmp_path / "my-notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(RunFolderError, match="not a spatialpend run folder"):
        RunFolder.create(tmp_path, "my-notes", force=True)
    assert (mine / "thesis.tex").read_text() == "precious"


@pytest.mark.parametrize("name", ["../escape", "a/../../b", "/tmp/abs", ".hidden", "", "a/.b"])
def test_out_names_stay_under_the_results_folder(tmp_path: Path, name: str):
    with pytest.raises(RunFolderError, match="give a folder name under"):
        RunFolder.create(tmp_path / "results", name, command="a")
    assert not (tmp_path / "escape").exists() and not (tmp_path / "b").exists()


def test_nested_names_and_symbolic_links(tmp_path: Path):
    make_run(tmp_path, "paper/fig3")
    assert (tmp_path / "paper" / "fig3" / "keep.txt").exists()
    (tmp_path / "link").symlink_to(tmp_path / "paper" / "fig3")
    (tmp_path / "via").symlink_to(tmp_path / "paper")
    for name in ("link", "via/fig3"):
        with pytest.raises(RunFolderError, match="is a symbolic link"):
            RunFolder.create(tmp_path, name, command="a", force=True)
    assert (tmp_path / "paper" / "fig3" / "keep.txt").exists()


def test_default_name_comes_from_command(tmp_path: Path):
    with RunFolder.create(tmp_path, None, command="workspace") as folder:
        pass
    assert folder.path.parent == tmp_path and folder.path.name.startswith("workspace-") and folder.path.is_dir()


def test_written_files_follow_the_umask(tmp_path: Path):
    mask = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o644


def test_columns_csv_is_byte_for_byte_what_pandas_writes():
    """simulate's timeseries.csv is written without pandas; a real run's columns (noise, an impulse, the
    estimate) and the values that format differently anywhere (NaN, infinities, -0.0, exponents, ints,
    booleans) come out exactly as DataFrame.to_csv writes them."""
    import numpy as np

    from spatialpend_cli.config import DEFAULT_CONFIG, load_config
    from spatialpend_cli.output import columns_csv
    from spatialpend_cli.sim import simulate_configs, simulated_plant, time_series_columns

    cfg = load_config(DEFAULT_CONFIG, ["simulation.duration_s=0.3", "disturbance.impulse_mNm=20",
                                       "disturbance.noise_tau2_Nm=0.01", "disturbance.seed=3"])
    run = time_series_columns(simulate_configs([cfg]), 0, simulated_plant(cfg), cfg.actuators.time_constant_s)
    edge = {"x": np.array([np.nan, np.inf, -np.inf, -0.0, 1e-5, 1.5e16, 1e16, 9.999999999999999e15, 0.1, 1 / 3]),
            "count": np.arange(10), "flag": np.arange(10) % 3 == 0}
    for columns in (run, edge, {"only": np.array([np.nan, np.nan])}, {"empty": np.array([])}):
        assert columns_csv(columns) == pd.DataFrame(columns).to_csv(index=False)
