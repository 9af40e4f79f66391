"""The report's stage engine, on toy stages: reuse by content hash, failures, stages side by side on
forked processes (the same records and files as one process), and what becomes of those processes
when a stage dies, the report is interrupted or it is killed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from hostile import ctrl_c_reaches_it

from spatialpend_cli import report
from spatialpend_cli.output import RunFolder
from spatialpend_cli.report import Stage, StageResult, run_report

# ---------------------------------------------------------------------------------------------
# The stage framework, on toy stages


def counting_stage(name: str, calls: list[str], value: float = 1.0, fail: bool = False) -> Stage:
    def run(cfg, settings, workers):
        calls.append(name)
        if fail:
            raise RuntimeError("boom\nsecond line")
        return StageResult(tables={f"{name}_table": pd.DataFrame({"v": [settings["value"]]})},
                           values={f"{name}.value": settings["value"]}, notes=[f"{name} ran"])

    return Stage(name, f"toy stage {name}", run, ("lqr",), ("model.kinematics",), lambda cfg, quick: {"value": value})


def test_second_report_reuses_every_unchanged_stage(tmp_path: Path, default_config):
    folder = RunFolder.create(tmp_path, "report", command="report")
    calls: list[str] = []
    stages = [counting_stage("a", calls), counting_stage("b", calls)]
    first = run_report(default_config, folder, stages=stages)
    assert [r.status for r in first.records] == ["ran", "ran"] and calls == ["a", "b"]
    second = run_report(default_config, folder, stages=stages)
    assert [r.status for r in second.records] == ["reused", "reused"] and calls == ["a", "b"]
    provenance = json.loads(folder.file("provenance.json").read_text())
    assert [s["status"] for s in provenance["stages"]] == ["reused", "reused"]


def test_changing_one_stage_reruns_that_stage_alone(tmp_path: Path, default_config):
    folder = RunFolder.create(tmp_path, "report", command="report")
    calls: list[str] = []
    run_report(default_config, folder, stages=[counting_stage("a", calls), counting_stage("b", calls)])
    changed = run_report(default_config, folder, stages=[counting_stage("a", calls), counting_stage("b", calls, 2.0)])
    assert [r.status for r in changed.records] == ["reused", "ran"] and calls == ["a", "b", "b"]
    assert pd.read_csv(folder.file("b_table.csv"))["v"].tolist() == [2.0]


def test_a_config_section_the_stage_reads_is_in_its_key(tmp_path: Path, default_config):
    stage = counting_stage("a", [])
    other_lqr = default_config.model_copy(update={"lqr": default_config.lqr.model_copy(update={"rho": 0.5})})
    other_output = default_config.model_copy(update={"output": default_config.output.model_copy(update={"results_dir": "x"})})
    key = report.stage_key(stage, default_config, {"value": 1.0})
    assert report.stage_key(stage, other_lqr, {"value": 1.0}) != key
    assert report.stage_key(stage, other_output, {"value": 1.0}) == key  # a section it does not read


def test_a_deleted_output_file_makes_the_stage_run_again(tmp_path: Path, default_config):
    folder = RunFolder.create(tmp_path, "report", command="report")
    calls: list[str] = []
    run_report(default_config, folder, stages=[counting_stage("a", calls)])
    folder.file("a_table.csv").unlink()
    again = run_report(default_config, folder, stages=[counting_stage("a", calls)])
    assert again.records[0].status == "ran" and folder.has("a_table.csv")


def test_a_failing_stage_is_recorded_and_the_others_still_run(tmp_path: Path, default_config):
    folder = RunFolder.create(tmp_path, "report", command="report")
    calls: list[str] = []
    outcome = run_report(default_config, folder, stages=[counting_stage("bad", calls, fail=True), counting_stage("b", calls)])
    assert [r.status for r in outcome.records] == ["failed", "ran"]
    assert outcome.records[0].error == "RuntimeError: boom / second line"
    assert "failed after" in folder.file("report.md").read_text()


def _dying_stage(name: str) -> Stage:
    def run(cfg, settings, workers):
        os._exit(3)     # the stage's process dies (as if killed): no exception reaches run_stage

    return Stage(name, f"toy stage {name}", run, ("lqr",), ("model.kinematics",))


def test_stages_side_by_side_give_the_records_and_files_of_one_process(tmp_path: Path, default_config):
    stages = [counting_stage(name, [], value) for name, value in (("a", 1.0), ("b", 2.0), ("c", 3.0))]
    one, two = (RunFolder.create(tmp_path, name, command="report") for name in ("one", "two"))
    serial = run_report(default_config, one, stages=stages)
    done: list[str] = []
    parallel = run_report(default_config, two, stages=stages, workers=2, on_done=lambda i, n, record: done.append(record.name))
    assert [(r.name, r.status, r.key) for r in parallel.records] == [(r.name, r.status, r.key) for r in serial.records]
    assert sorted(done) == ["a", "b", "c"]
    for name in ("a_table.csv", "b_table.csv", "c_table.csv", "headline_numbers.csv"):
        assert two.file(name).read_bytes() == one.file(name).read_bytes()
    again = run_report(default_config, two, stages=stages, workers=2)
    assert [r.status for r in again.records] == ["reused"] * 3


def test_a_stage_whose_process_dies_is_failed_and_the_next_report_runs_what_did_not_finish(tmp_path: Path,
                                                                                           default_config):
    folder = RunFolder.create(tmp_path, "report", command="report")
    stages = [_dying_stage("dies"), counting_stage("b", [])]
    outcome = run_report(default_config, folder, stages=stages, workers=2)
    statuses = dict((r.name, r.status) for r in outcome.records)
    assert statuses["dies"] == "failed" and "BrokenProcessPool" in outcome.records[0].error
    assert statuses["b"] in ("ran", "failed")        # finished before the pool broke, or not
    assert "failed after" in outcome.folder.file("report.md").read_text()
    again = run_report(default_config, folder, stages=[counting_stage("b", [])], workers=2)
    assert [r.status for r in again.records] == ["reused" if statuses["b"] == "ran" else "ran"]


def test_code_version_follows_in_package_imports():
    from spatialpend_cli.output.provenance import PACKAGE_DIR, source_closure

    closure = {p.relative_to(PACKAGE_DIR).as_posix() for p in source_closure(["report.mechanism_stages"])}
    assert {"report/mechanism_stages.py", "model/kinematics.py", "model/synthesis.py", "config/loading.py"} <= closure
    assert not [name for name in closure if name.startswith(("sweeps/", "report/render", "report/html_page"))]
    # a stage's key never covers the report's rendering
    stages = {p.relative_to(PACKAGE_DIR).as_posix() for s in report.report_stages() for p in source_closure(s.modules)}
    assert "report/render.py" not in stages and "report/engine.py" in stages


# ---------------------------------------------------------------------------------------------
# The stages' processes: interrupted, killed


_SLOW_REPORT = """
import sys, time
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.report import Stage, StageResult, run_report
from spatialpend_cli.output import RunFolder

def slow(cfg, settings, workers):
    time.sleep(60)
    return StageResult()

stages = [Stage(name, name, slow, ("lqr",), ("model.kinematics",)) for name in ("a", "b", "c", "d")]
folder = RunFolder.create(sys.argv[1], "report", command="report")
print("started", flush=True)
run_report(load_config(DEFAULT_CONFIG), folder, stages=stages, workers=2)
"""


def _children(pid: int) -> list[int]:
    """The live child processes of pid (from /proc: field 4 of /proc/<child>/stat is the parent)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def test_ctrl_c_stops_stages_side_by_side_at_once(tmp_path: Path):
    process = subprocess.Popen([sys.executable, "-c", _SLOW_REPORT, str(tmp_path)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=ctrl_c_reaches_it)
    assert process.stdout.readline().strip() == "started"
    deadline = time.monotonic() + 30                 # the report loads its imports and the kernel, then forks
    while len(children := _children(process.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(children) == 2
    time.sleep(0.5)                                  # the two stage processes are sleeping in their stages
    os.killpg(process.pid, signal.SIGINT)            # what Ctrl-C sends: the whole process group
    process.wait(timeout=40)                         # not the 60 s of the stages, nor the two stages still queued
    assert process.returncode != 0 and "KeyboardInterrupt" in process.stderr.read()
    for pid in children:                             # ended with it, not left sleeping as orphans
        status = Path(f"/proc/{pid}/status")
        assert not status.exists() or "zombie" in status.read_text().lower(), status.read_text()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="the stage processes' parent-death signal is Linux's")
def test_stage_processes_end_when_the_report_is_killed(tmp_path: Path):
    process = subprocess.Popen([sys.executable, "-c", _SLOW_REPORT, str(tmp_path)], stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    assert process.stdout.readline().strip() == "started"
    deadline = time.monotonic() + 30
    while len(children := _children(process.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert len(children) == 2
    process.kill()                                   # SIGKILL: no clean-up of its own can run
    process.wait(timeout=5)
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{pid}").exists() for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = [pid for pid in children if Path(f"/proc/{pid}/status").exists()
             and "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()]
    assert alive == []
