"""A new sweep kind is one module and one registry line: this test is that module.

It defines a small kind (a held initial tilt, no paper numbers, its own report section title),
registers it in sweeps.SWEEPS and runs it through ``spatialpend sweep`` and through the report,
without touching any other module of the package.
"""

from __future__ import annotations

from typing import Literal

import pandas as pd
import pytest
import yaml

from spatialpend_cli import sweeps
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.figures.plots import Plot
from spatialpend_cli.output import RunFolder
from spatialpend_cli.report import read_manifest, report_stages, run_report
from spatialpend_cli.sweeps.base import Sweep, SweepOutput
from spatialpend_cli.sweeps.cases import case_grid, controller_update, initial_angle_update, merge_updates
from spatialpend_cli.sweeps.chunks import run_stage
from spatialpend_cli.sweeps.specs import SweepSpec

FAST = ["simulation.dt_s=5.0e-4", "simulation.control_period_s=5.0e-4", "simulation.record_interval_s=1.0e-3"]


class TiltHoldSpec(SweepSpec):
    """Initial alpha tilts, each simulated once per controller."""

    kind: Literal["tilt_hold"] = "tilt_hold"
    tilts_deg: list[float]


def figure_tilt_hold(data: pd.DataFrame):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for controller, group in data.groupby("controller", sort=False):
        ax.plot(group.tilt_deg, group.max_abs_alpha_deg, marker="o", label=controller)
    ax.set_xlabel("initial alpha (deg)")
    ax.set_ylabel("max |alpha| (deg)")
    ax.legend()
    return fig


def run_tilt_hold(spec: TiltHoldSpec, base, runner) -> SweepOutput:
    cases = case_grid(spec, (({"controller": c, "tilt_deg": t}, merge_updates(controller_update(c), initial_angle_update(t, 0.0)))
                             for c in spec.controllers for t in spec.tilts_deg))
    table, _ = run_stage(runner, "tilts", cases, base, spec)
    plotted = table[["controller", "tilt_deg", "status", "max_abs_alpha_deg"]]
    return SweepOutput({"tilt_hold_runs": table}, {"paper_comparison": []},
                       {"tilt_hold_alpha": Plot(plotted, figure_tilt_hold)})


def tilt_hold_values(output: SweepOutput, spec: TiltHoldSpec, cfg):
    runs = output.tables["tilt_hold_runs"]
    fraction = float((runs.status == "stabilised").mean())
    return {"tilt_hold.stabilised_fraction": fraction}, [f"{100 * fraction:.0f} % of the held tilts stabilised"]


TILT_HOLD = Sweep(
    kind="tilt_hold", spec=TiltHoldSpec, title="Robustness: a held initial tilt",
    help="Initial alpha tilts, one run per controller and tilt.",
    size=lambda spec: len(spec.controllers) * len(spec.tilts_deg) * spec.seeds_per_value,
    run=run_tilt_hold, values=tilt_hold_values,
)


@pytest.fixture()
def registered(monkeypatch, tmp_path):
    """The kind registered (one registry line) and its spec in a sweeps folder."""
    monkeypatch.setitem(sweeps.SWEEPS, TILT_HOLD.kind, TILT_HOLD)
    specs = tmp_path / "sweeps"
    specs.mkdir()
    spec = {"kind": "tilt_hold", "base_config": str(DEFAULT_CONFIG), "config_overrides": FAST, "duration_s": 0.3,
            "controllers": ["lqg"], "tilts_deg": [1.0, 3.0]}
    (specs / "tilt_hold.yaml").write_text(yaml.safe_dump(spec))
    return specs


def test_a_registered_kind_runs_through_spatialpend_sweep(registered, run_cli, results_dir):
    result = run_cli("sweep", "tilt-hold", "--spec", str(registered / "tilt_hold.yaml"), "--out", "tilts")
    assert result.exit_code == 0, result.output
    folder = results_dir / "tilts"
    runs = pd.read_csv(folder / "tilt_hold_runs.csv")
    assert list(runs.tilt_deg) == [1.0, 3.0] and set(runs.status) <= {"stabilised", "unsettled", "fell", "left_workspace"}
    assert (folder / "tilt_hold_alpha.png").stat().st_size > 0 and (folder / "tilt_hold_alpha.csv").exists()
    assert "tilt-hold" in run_cli("sweep", "--help", redirect=False).output


def test_a_registered_kind_gets_its_report_stage(registered, tmp_path):
    cfg = load_config(DEFAULT_CONFIG, FAST)
    stages = [stage for stage in report_stages(registered) if stage.name == "sweep_tilt_hold"]
    assert [s.title for s in stages] == ["Robustness: a held initial tilt"]
    folder = RunFolder.create(tmp_path / "results", "report", command="report")
    outcome = run_report(cfg, folder, stages=stages)
    assert [r.status for r in outcome.records] == ["ran"], outcome.records
    manifest = read_manifest(folder, "sweep_tilt_hold")
    assert {"tilt_hold_runs.csv", "tilt_hold_alpha.csv", "tilt_hold_alpha.png"} <= set(manifest["files"])
    assert 0.0 <= manifest["values"]["tilt_hold.stabilised_fraction"] <= 1.0
    report_md = folder.file("report.md").read_text()
    assert "## Robustness: a held initial tilt" in report_md and "held tilts stabilised" in report_md
