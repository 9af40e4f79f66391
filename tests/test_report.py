"""The report: stage reuse by content hash, the headline table, and a whole quick report through the CLI."""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from spatialpend_cli import report
from spatialpend_cli.cli import app
from spatialpend_cli.report import PAPER_HEADLINES, Stage, StageResult, run_report
from spatialpend_cli.results import RunFolder
from spatialpend_cli.sweeps import SWEEPS

# ---------------------------------------------------------------------------------------------
# The stage framework, on toy stages


def counting_stage(name: str, calls: list[str], value: float = 1.0, fail: bool = False) -> Stage:
    def run(cfg, settings, workers):
        calls.append(name)
        if fail:
            raise RuntimeError("boom\nsecond line")
        return StageResult(tables={f"{name}_table": pd.DataFrame({"v": [settings["value"]]})},
                           values={f"{name}.value": settings["value"]}, notes=[f"{name} ran"])

    return Stage(name, f"toy stage {name}", run, ("lqr",), ("kinematics",), lambda cfg, quick: {"value": value})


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


def test_code_version_follows_in_package_imports():
    from spatialpend_cli.provenance import PACKAGE_DIR, source_closure

    closure = {p.relative_to(PACKAGE_DIR).as_posix() for p in source_closure(["mechanism"])}
    assert {"mechanism.py", "kinematics.py", "synthesis.py", "config.py"} <= closure
    assert not [name for name in closure if name.startswith(("sweeps/", "report/"))]
    # a stage's key never covers the report's rendering
    stages = {p.relative_to(PACKAGE_DIR).as_posix() for s in report.report_stages() for p in source_closure(s.modules)}
    assert "report/render.py" not in stages and "report/engine.py" in stages


# ---------------------------------------------------------------------------------------------
# The headline table


def test_every_headline_has_a_row_and_missing_values_say_why():
    table = report.headline_table({"L1_mm": 300.0, "L2_mm": 150.0}, {})
    assert len(table) == len(PAPER_HEADLINES) and table["key"].is_unique
    rows = table.set_index("key")
    assert rows.loc["L1_mm", "ratio"] == 1.0 and rows.loc["L1_mm", "comment"] == "agrees"
    assert rows.loc["L2_mm", "ratio"] == 1.5 and rows.loc["L2_mm", "comment"].startswith("NOTES 8")
    assert rows.loc["A[6,2]", "comment"] == "stage linearize not in this report"


def test_headlines_cover_the_papers_list():
    keys = {h.key for h in PAPER_HEADLINES}
    expected = {"L1_mm", "L2_mm", "L3_mm", "L4_mm", "joint_space_reachable_fraction",
                "impulse_limit_alpha_mNm.sosmc", "impulse_limit_alpha_mNm.lqg",
                "initial_limit_beta_deg.lqg", "noise_limit_f5_N.sosmc", "length_max_angle_deg.3L",
                "claim.sosmc_settles_faster", "claim.lqg_holds_longer"}
    assert expected <= keys
    assert sum(k.startswith("A[") for k in keys) == 8 and sum(k.startswith("B[") for k in keys) == 8
    assert sum(k.startswith("K_r[") for k in keys) == 16
    assert sum(k.startswith("length_") for k in keys) == 8


def test_claims_compare_by_their_first_word():
    claim = next(h for h in PAPER_HEADLINES if h.key == "claim.lqg_holds_longer")
    assert report.headlines.compare(claim, "yes (lqg: stabilised)") == (None, "agrees")
    assert report.headlines.compare(claim, "no (lqg: fell)")[1] == claim.why


@pytest.mark.parametrize("kind", list(SWEEPS))
def test_quick_sweeps_are_valid_smaller_specs_that_keep_the_papers_checks(kind, default_config):
    from spatialpend_cli import sweeps

    full = report.find_spec(report.DEFAULT_SWEEPS_DIR, kind)
    quick_data = report.sweep_stages.sweep_settings(report.DEFAULT_SWEEPS_DIR, kind)(default_config, True)["spec"]
    quick = type(full).model_validate(quick_data)
    assert sweeps.sweep_size(quick) <= sweeps.sweep_size(full)
    if kind == "impulse":
        assert {3.5, 7.5} <= set(quick.magnitudes_mNm)
    if kind == "length":
        assert quick.length_factors == full.length_factors  # every paper length keeps its row


# ---------------------------------------------------------------------------------------------
# A whole quick report through the CLI (test-sized: coarse grids, tiny sweeps, dt = 0.5 ms)

TINY_SPECS = {
    "impulse.yaml": """kind: impulse
duration_s: 0.4
magnitudes_mNm: [50.0]
bisection: {low: 0.0, high: 1000.0, tolerance: 250.0, points_per_round: 2}
""",
    "initial_angle.yaml": """kind: initial_angle
duration_s: 0.4
angles_deg: [3.0]
bisection: {low: 0.0, high: 30.0, tolerance: 10.0, points_per_round: 2}
roa: {points_per_axis: 2}
""",
    "noise.yaml": """kind: noise
duration_s: 0.4
bands: [0.0, 0.5]
seeds_per_value: 1
""",
    "length.yaml": """kind: length
duration_s: 0.4
length_factors: [0.5, 1.0, 2.0, 3.0]
bisection: {low: 0.0, high: 200.0, tolerance: 60.0, points_per_round: 2}
""",
    "long_hold.yaml": """kind: long_hold
duration_s: 0.8
impulse_starts_s: [0.2, 0.4]
impulse_mNm: 50.0
series_step_s: 0.01
""",
    "validate.yaml": """kind: validate
duration_s: 0.1
cases: 2
controllers: [lqr]
""",
}
TINY_SETTINGS = [
    "mechanism.theta2_step_deg=10", "mechanism.s5_step_mm=10",
    "synthesis.grid_theta2_step_deg=20", "synthesis.grid_s5_step_mm=20", "synthesis.generations=2",
    "simulation.dt_s=5e-4", "simulation.control_period_s=5e-4",
]
EXPECTED_FILES = [
    *(f"{stem}.{ext}" for stem in ("fig03_workspace", "fig04_jointspace", "fig05_lqg_diagram", "fig06_impulse_alpha",
                                   "fig07_impulse_beta", "fig08_initial_angle", "fig09_long_hold", "fig10_length")
      for ext in ("png", "csv")),
    "report.html", "report.md", "animation.gif", "provenance.json", "headline_numbers.csv",
    "readme_section.md", "thumbnails/fig03_workspace.png", "thumbnails/fig06_impulse_alpha.png",
]


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    """Two quick reports into the same folder.

    Returns (folder, first result, second result, argv, stage files): the last maps every file the
    first report's stages wrote to its modification time, taken before the second report.
    """
    root = tmp_path_factory.mktemp("report")
    specs = root / "sweeps"
    specs.mkdir()
    for name, text in TINY_SPECS.items():
        (specs / name).write_text(text)
    argv = ["report", "--quick", "--sweeps", str(specs), "--set", f"output.results_dir={root / 'results'}"]
    for assignment in TINY_SETTINGS:
        argv += ["--set", assignment]
    runner = CliRunner()
    folder = root / "results" / "report"
    first = runner.invoke(app, argv)
    stage_files = {name: (folder / name).stat().st_mtime_ns for manifest in (folder / ".cache").glob("*.json")
                   for name in json.loads(manifest.read_text())["files"]}
    second = runner.invoke(app, argv)
    return folder, first, second, argv, stage_files


def test_quick_report_writes_every_listed_file(quick_report):
    folder, first, _, _, _ = quick_report
    assert first.exit_code == 0, first.output
    missing = [name for name in EXPECTED_FILES if not (folder / name).is_file()]
    assert not missing
    assert (folder / "animation.gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")


class _References(HTMLParser):
    def __init__(self):
        super().__init__()
        self.references: list[str] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.references += [value for key, value in attrs if key in ("src", "href") and value]


def test_html_parses_and_references_only_existing_files(quick_report):
    folder, _, _, _, _ = quick_report
    parser = _References()
    parser.feed((folder / "report.html").read_text())
    parser.close()
    assert parser.tags.count("img") >= 9 and "table" in parser.tags
    local = [r for r in parser.references if not r.startswith(("data:", "http:", "https:", "#"))]
    assert local and all((folder / r).is_file() for r in local), [r for r in local if not (folder / r).is_file()]


def test_markdown_links_exist(quick_report):
    import re

    folder, _, _, _, _ = quick_report
    links = re.findall(r"\]\(([^)]+)\)", (folder / "report.md").read_text())
    assert links and all((folder / link).is_file() for link in links)


def test_table_has_our_value_for_every_headline(quick_report):
    folder, _, _, _, _ = quick_report
    table = pd.read_csv(folder / "headline_numbers.csv", keep_default_na=False)
    assert table["key"].tolist() == [h.key for h in PAPER_HEADLINES]
    missing = table["ours"].isin(["", "nan"])
    assert not missing.any(), table.loc[missing, ["key", "comment"]].to_string()


def test_second_quick_report_reuses_every_stage(quick_report):
    folder, first, second, _, stage_files = quick_report
    assert second.exit_code == 0, second.output
    stages = json.loads((folder / "provenance.json").read_text())["stages"]
    assert stages and all(s["status"] == "reused" for s in stages)
    assert stage_files and {name: (folder / name).stat().st_mtime_ns for name in stage_files} == stage_files


def test_provenance_names_version_config_seed_and_times(quick_report):
    folder, _, _, _, _ = quick_report
    provenance = json.loads((folder / "provenance.json").read_text())
    assert provenance["version"] and len(provenance["config_hash"]) == 16 and provenance["quick"] is True
    assert {"synthesis", "disturbance"} <= set(provenance["seeds"])
    assert all(s["compute_seconds"] > 0 for s in provenance["stages"])


def test_changing_one_sweep_spec_reruns_that_sweep_alone(quick_report):
    # Runs last among the quick-report tests: it changes the noise spec in place.
    folder, _, _, argv, _ = quick_report
    spec = Path(argv[argv.index("--sweeps") + 1]) / "noise.yaml"
    spec.write_text(spec.read_text().replace("bands: [0.0, 0.5]", "bands: [0.0, 0.25]"))
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 0, result.output
    stages = json.loads((folder / "provenance.json").read_text())["stages"]
    assert [s["name"] for s in stages if s["status"] == "ran"] == ["sweep_noise"]
    assert pd.read_csv(folder / "noise_success_rate.csv")["band"].max() == 0.25


def test_bad_workers_is_one_line(runner):
    result = runner.invoke(app, ["report", "--workers", "0"])
    assert result.exit_code == 2 and "--workers" in result.output
