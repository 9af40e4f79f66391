"""The report: the headline table, the pages, and a whole quick report through the CLI (the stage
engine is tested in test_report_stages.py)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from spatialpend_cli import report
from spatialpend_cli.cli import app
from spatialpend_cli.figures.plots import Plot
from spatialpend_cli.output import RunFolder
from spatialpend_cli.report import PAPER_HEADLINES, Stage, StageResult, run_report
from spatialpend_cli.sweeps import SWEEPS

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
# The pages, on toy stages standing in for the linearisation, the LQG design and a later section


def _toy_figure(data):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot(data["x"], data["y"])
    return fig


def _toy_stage(name: str, values: dict, figures: dict) -> Stage:
    def run(cfg, settings, workers):
        plots = {stem: Plot(pd.DataFrame({"x": [0, 1], "y": [0, 1]}), _toy_figure, caption)
                 for stem, caption in figures.items()}
        return StageResult(tables={stem: plot.data for stem, plot in plots.items()}, figures=plots, values=values)

    return Stage(name, f"Toy {name}", run, ("lqr",), ("model.kinematics",))


@pytest.fixture(scope="module")
def toy_report(tmp_path_factory, default_config):
    """A report whose A entries all match the paper's but one (x2), with K_r[0,0] of the opposite sign."""
    from spatialpend_cli.model import paper

    matrices = {f"A[{i},{j}]": float(v) for (i, j), v in np.ndenumerate(paper.A)}
    matrices["A[6,2]"] *= 2
    matrices.update({f"B[{i},{j}]": float(v) for (i, j), v in np.ndenumerate(paper.B)})
    gains = {f"K_r[{i},{j}]": float(v) for (i, j), v in np.ndenumerate(np.asarray(paper.K_R))}
    gains["K_r[0,0]"] = -gains["K_r[0,0]"]
    stages = [_toy_stage("linearize", matrices, {"fig05_toy": "The toy's Figure 5 caption."}),
              _toy_stage("lqg", gains, {}),
              _toy_stage("robustness", {}, {"robustness_map": "A section added later, with its own figure."})]
    with RunFolder.create(tmp_path_factory.mktemp("toy"), "report", command="report") as folder:
        run_report(default_config, folder, stages=stages)
    return folder  # committed: its files are under folder.path


def test_findings_count_and_group_the_rows_by_cause(toy_report):
    from spatialpend_cli.report.findings import findings

    table = report.headline_table(report.collect_values(
        [report.read_manifest(toy_report, n) for n in ("linearize", "lqg")]), {})
    found = findings(table)
    assert found.counts["number"]["agrees"] == 8 + 8 + 15 - 1
    assert {c.why.split(":")[0]: len(c.keys) for c in found.causes} == {"NOTES 1": 1, "NOTES 2": 1}
    assert found.missing and all(m.startswith("stage ") for m in found.missing)  # the sweeps are not in it
    assert "the opposite sign" in found.key_differences[0] and "K_r[1,1]" in found.key_differences[0]


def test_the_page_leads_with_findings_then_matrices_then_the_table(toy_report):
    text = toy_report.file("report.html").read_text()
    first = text.index("id='findings'")
    assert first < text.index("id='matrices'") < text.index("id='headlines'") < text.index("id='linearize'")
    assert "reproduces 30 of" in text[first:text.index("id='matrices'")]
    # three matrices, each as ours / the paper's / the ratio
    assert text.count("<caption>") == 9 and "<caption>K_r, the paper&#x27;s</caption>" in text
    assert text.count("class='num flipped'") == 3  # K_r[0,0] in ours, the paper's and the ratio
    # the detailed table leaves the matrix entries to the matrices; sorting is inline
    body = text[text.index("<table class='sortable'>"):]
    body = body[:body.index("</table>")]
    assert "A[5,3]" not in body and "GA link length L1" in body and "<script>" in text and "<script src" not in text
    assert not page_problems(toy_report.path)


def test_gallery_and_contents_come_from_the_stages(toy_report):
    page = parse_page(toy_report.path)
    gallery = [h for h in page.hrefs if h.startswith("#figure-")]
    assert gallery == ["#figure-fig05_toy", "#figure-robustness_map"]  # the paper's figures first, then the others
    assert {"#linearize", "#lqg", "#robustness"} <= set(page.hrefs)
    text = toy_report.file("report.html").read_text()
    assert "A section added later, with its own figure. Data: <a href='robustness_map.csv'>" in text


def test_markdown_has_the_same_order(toy_report):
    text = toy_report.file("report.md").read_text()
    order = ["## Findings", "## A, B and K_r beside the paper's", "## The paper's headline numbers beside ours",
             "## Toy linearize"]
    assert [text.index(h) for h in order] == sorted(text.index(h) for h in order)
    assert "| d/dt alpha_dot | 0 (0) | 0 (0) | 97.12 (48.56, ×2) |" in text
    assert "*The toy's Figure 5 caption.* Data: [fig05_toy.csv](fig05_toy.csv)" in text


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
    "benchmark.yaml": """kind: benchmark
controllers: [lqr]
duration_s: 0.4
model_parameters: {parameters: [L3], levels: 2}
measurement_noise: {max_angle_std_deg: 1.0, max_s5_std_mm: 1.0, levels: 2, seeds: 1}
actuator_noise: {max_tau2_std_Nm: 1.0, max_f5_std_N: 1.0, levels: 2, seeds: 1}
actuator_lag: {levels: 2}
delay: {levels: 2}
random_pushes: {runs: 2, max_torque_mNm: 300.0, start_window_s: [0.1, 0.2]}
""",
    "validate.yaml": """kind: validate
duration_s: 0.1
cases: 2
controllers: [lqr]
""",
    "control_period.yaml": """kind: control_period
duration_s: 0.4
controllers: [lqr]
designs: [discrete]
delays_samples: [0]
recovery: [{alpha0_deg: 2.0}]
period_range_ms: [0.5, 2.0]
tolerance_decades: 0.5
points_per_round: 2
""",
    "delay.yaml": """kind: delay
duration_s: 0.4
controllers: [lqr]
designs: [delay_aware]
max_delay_samples: 2
points_per_round: 2
recovery: [{alpha0_deg: 2.0}]
""",
    "quantisation.yaml": """kind: quantisation
duration_s: 0.4
controllers: [lqr]
counts_per_rev: [1024, 65536]
velocity_sources: ["true"]
recovery: [{alpha0_deg: 2.0}]
error_from_s: 0.2
""",
    "rig_hold.yaml": """kind: rig_hold
duration_s: 0.4
controllers: [lqg]
""",
}
TINY_SETTINGS = [
    "mechanism.theta2_step_deg=10", "mechanism.s5_step_mm=10",
    "synthesis.grid_theta2_step_deg=20", "synthesis.grid_s5_step_mm=20", "synthesis.generations=2",
    "simulation.dt_s=5e-4", "simulation.control_period_s=5e-4",
]
EXPECTED_FILES = [
    *(f"{stem}.{ext}" for stem in ("fig03_workspace", "fig04_jointspace", "fig05_lqg_diagram", "fig06_impulse_alpha",
                                   "fig07_impulse_beta", "fig08_initial_angle", "fig09_long_hold", "fig10_length",
                                   "scorecard", "sensitivity")
      for ext in ("png", "csv")),
    "report.html", "report.md", "animation.gif", "provenance.json", "headline_numbers.csv",
    "reproducing_section.md", "thumbnails/fig03_workspace.png", "thumbnails/fig06_impulse_alpha.png",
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


class _Page(HTMLParser):
    """The ids, links, images, tags and scripts of a page."""

    def __init__(self):
        super().__init__()
        self.ids: set[str] = set()
        self.hrefs: list[str] = []
        self.images: list[str] = []
        self.tags: list[str] = []
        self.script_sources: list[str] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append(tag)
        if attrs.get("id"):
            self.ids.add(attrs["id"])
        if attrs.get("href"):
            self.hrefs.append(attrs["href"])
        if tag == "img":
            self.images.append(attrs.get("src") or "")
        if tag == "script" and attrs.get("src"):
            self.script_sources.append(attrs["src"])


def parse_page(folder: Path) -> _Page:
    page = _Page()
    page.feed((folder / "report.html").read_text())
    page.close()
    return page


def page_problems(folder: Path) -> list[str]:
    """Links that resolve to neither an anchor of the page nor a file of ``folder``, and images
    that neither decode (embedded) nor exist (linked)."""
    import base64
    import io

    from PIL import Image

    page = parse_page(folder)
    problems = [f"script from {s}" for s in page.script_sources]
    for href in page.hrefs:
        if href.startswith("#"):
            problems += [] if href[1:] in page.ids else [f"no anchor {href}"]
        elif not (folder / href).is_file():
            problems.append(f"no file {href}")
    for src in page.images:
        if src.startswith("data:image/"):
            try:
                with Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1], validate=True))) as image:
                    image.load()
            except Exception as exc:  # any decoding failure is a broken image
                problems.append(f"embedded image does not decode: {exc}")
        elif not (folder / src).is_file():
            problems.append(f"no image file {src}")
    return problems


def test_html_parses_and_every_link_and_image_resolves(quick_report):
    folder, _, _, _, _ = quick_report
    page = parse_page(folder)
    assert page.images.count("animation.gif") == 1 and sum(s.startswith("data:image/png") for s in page.images) >= 18
    assert page.tags.count("table") >= 10 and any(h.endswith(".csv") for h in page.hrefs)
    assert not page_problems(folder)


def test_html_gallery_links_every_paper_figure_to_its_section(quick_report):
    folder, _, _, _, _ = quick_report
    page = parse_page(folder)
    gallery = [h for h in page.hrefs if h.startswith("#figure-fig")]
    assert gallery[:8] == [f"#figure-{stem}" for stem in ("fig03_workspace", "fig04_jointspace", "fig05_lqg_diagram",
                                                          "fig06_impulse_alpha", "fig07_impulse_beta",
                                                          "fig08_initial_angle", "fig09_long_hold", "fig10_length")]
    text = (folder / "report.html").read_text()
    assert text.index("id='findings'") < text.index("id='matrices'") < text.index("id='headlines'") < text.index("id='synth'")
    # every figure has its caption and its data
    for stem in ("fig06_impulse_alpha", "fig10_length", "roa_map"):
        figure = text[text.index(f"<figure id='figure-{stem}'>"):]
        caption = figure[figure.index("<figcaption>"):figure.index("</figcaption>")]
        assert f"href='{stem}.csv'" in caption and len(caption) > 120, caption


@pytest.mark.skipif(shutil.which("chromium") is None,
                    reason="chromium is not installed (apt-get install -y chromium), so the page is not rendered")
def test_chromium_renders_the_page_and_sorts_the_table(quick_report, tmp_path):
    from PIL import Image, ImageStat

    folder, _, _, _, _ = quick_report

    def chromium(*args: str) -> str:
        return subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                               "--no-first-run", "--disable-sync", "--disable-component-update",
                               f"--user-data-dir={tmp_path / 'profile'}", *args],
                              check=True, capture_output=True, text=True, timeout=120).stdout

    screenshot = tmp_path / "page.png"
    chromium("--window-size=1280,900", f"--screenshot={screenshot}", (folder / "report.html").as_uri())
    with Image.open(screenshot) as image:
        grey = image.convert("L")
        dark = sum(grey.histogram()[:128]) / (grey.width * grey.height)
        assert grey.size == (1280, 900) and ImageStat.Stat(grey).stddev[0] > 20 and dark > 0.01, (dark,)
    # a click on "ours / paper" puts the rows in the order of their ratios, the rows without one last
    click = ("<script>document.querySelectorAll('table.sortable th')[5].click(); document.body.dataset.ratios = "
             "Array.prototype.map.call(document.querySelector('table.sortable').tBodies[0].rows, "
             "function (r) { return r.cells[5].dataset.v || 'none'; }).join(' ');</script></body>")
    clicked = tmp_path / "clicked.html"
    clicked.write_text((folder / "report.html").read_text().replace("</body>", click))
    ratios = re.search(r'data-ratios="([^"]*)"', chromium("--dump-dom", clicked.as_uri())).group(1).split()
    numbers = [float(r) for r in ratios if r != "none"]
    assert numbers == sorted(numbers) and len(numbers) > 20 and ratios[len(numbers):] == ["none"] * (len(ratios) - len(numbers))


def test_markdown_links_exist(quick_report):
    folder, _, _, _, _ = quick_report
    links = re.findall(r"\]\(([^)]+)\)", (folder / "report.md").read_text())
    assert links and all((folder / link).is_file() for link in links)


def test_the_docs_section_replaces_its_heading_in_the_reproducing_page(quick_report):
    folder, _, _, _, _ = quick_report
    section = (folder / "reproducing_section.md").read_text()
    page = (Path(__file__).parents[1] / "docs" / "reproducing.md").read_text()
    assert section.splitlines()[0] in page.splitlines()
    images = re.findall(r"!\[[^]]*\]\(([^)]+)\)", section)
    assert images and all((Path(__file__).parents[1] / "docs" / image).is_file() for image in images)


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


def test_the_cost_estimate_bounds_every_stage_s_run_steps_and_is_within_a_factor_of_2_of_the_report_s(quick_report):
    # sim.steps_taken counts the compiled kernel's and the numpy engine's steps (roa's shell samples). A
    # sweep's or roa's estimate is an upper bound (a bisection that stops early, a run that falls take less);
    # identify's is at a typical iteration count. The full report's ratios: benchmarks/bench_report.py.
    from spatialpend_cli.config import DEFAULT_CONFIG, load_config
    from spatialpend_cli.cost import report_cost, stage_costs

    folder, _, _, argv, _ = quick_report
    cfg = load_config(DEFAULT_CONFIG, TINY_SETTINGS)
    cfg = load_config(DEFAULT_CONFIG, [*TINY_SETTINGS, *report.quick_overrides(cfg)])     # as `report --quick`
    stages = report.report_stages(Path(argv[argv.index("--sweeps") + 1]))
    estimates = {name: c.run_steps for name, c in stage_costs(cfg, stages, quick=True).items()}
    measured = {s.name: json.loads((folder / ".cache" / f"{s.name}.json").read_text())["run_steps"] for s in stages}
    assert {"recovery", "from_logs", "roa", "sweep_impulse", "sweep_benchmark"} <= set(estimates)
    for name, steps in measured.items():
        if name == "from_logs":
            assert 0.5 <= estimates[name] / steps <= 2.0, (estimates[name], steps)
        elif name in estimates:
            assert 0 < steps <= estimates[name], (name, estimates[name], steps)
        else:
            assert steps == 0, name               # a stage without an estimate runs no closed loop
    total = report_cost(cfg, stages, quick=True).run_steps
    assert total == sum(estimates.values()) and 0.5 <= total / sum(measured.values()) <= 2.0


def test_the_headline_table_has_the_section_4_limits_on_the_calibrated_plant(quick_report):
    folder, _, _, _, _ = quick_report
    table = pd.read_csv(folder / "headline_numbers.csv").set_index("key")
    for key in ("noise_limit_tau2_Nm.lqg", "impulse_limit_alpha_mNm.lqg"):
        assert pd.notna(table.loc[key, "ours_calibrated_plant"]), key
    assert table.loc[table.index.str.startswith("A["), "ours_calibrated_plant"].isna().all()   # sweeps only
    assert (folder / "calibrated_scorecard.png").is_file() and (folder / "calibrated_fig06_impulse_alpha.png").is_file()


def test_changing_one_sweep_spec_reruns_that_sweep_alone(quick_report):
    # Runs last among the quick-report tests: it changes the noise spec in place.
    folder, _, _, argv, _ = quick_report
    spec = Path(argv[argv.index("--sweeps") + 1]) / "noise.yaml"
    spec.write_text(spec.read_text().replace("bands: [0.0, 0.5]", "bands: [0.0, 0.25]"))
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 0, result.output
    stages = json.loads((folder / "provenance.json").read_text())["stages"]
    assert [s["name"] for s in stages if s["status"] == "ran"] == ["sweep_noise", "sweep_noise_calibrated"]
    assert pd.read_csv(folder / "noise_success_rate.csv")["band"].max() == 0.25


def test_bad_workers_is_one_line(runner):
    result = runner.invoke(app, ["report", "--workers", "0"])
    assert result.exit_code == 2 and "--workers" in result.output
