"""Sweeps: bisection, spec expansion, every sweep through the CLI, determinism (workers, Dask, resume).

The simulations are the real batched simulator on tiny sweeps (0.3 s runs at dt = 0.5 ms, a handful
of values) so the whole file stays well under two minutes on two cores.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from spatialpend_cli import sweeps
from spatialpend_cli.config import DEFAULT_CONFIG, DEFAULT_SWEEPS_DIR, ConfigError
from spatialpend_cli.output import RunFolder
from spatialpend_cli.sweeps import (
    bisection,
    cases as sweep_cases,
    chunks as sweep_chunks,
    impulse,
    initial_angle,
    length,
    noise,
    specs,
)

# The default specs' step (0.5 ms; LQG's estimator needs it) on short runs.
FAST = ["simulation.dt_s=5.0e-4", "simulation.control_period_s=5.0e-4", "simulation.record_interval_s=1.0e-3",
        "disturbance.impulse_start_s=0.05"]

TINY = {
    "impulse": {"controllers": ["sosmc", "lqg"], "axes": ["alpha"], "magnitudes_mNm": [0.0, 100.0, 300.0],
                "bisection": {"high": 4000.0, "tolerance": 100.0, "points_per_round": 8}},
    "initial_angle": {"controllers": ["lqg"], "angles_deg": [2.0],
                      "bisection": {"high": 20.0, "tolerance": 5.0, "points_per_round": 4},
                      "criteria": {"stabilised": ["stabilised"]},
                      "roa": {"alpha0_range_deg": [-4.0, 4.0], "beta0_range_deg": [-4.0, 4.0], "points_per_axis": 3}},
    "noise": {"controllers": ["lqg"], "bands": [0.01, 0.1], "seeds_per_value": 2},
    "length": {"length_factors": [1.0, 2.0], "bisection": {"high": 4000.0, "tolerance": 500.0, "points_per_round": 8},
               "criteria": {"survived": ["stabilised", "unsettled"]}},
    "long_hold": {"duration_s": 0.6, "impulse_starts_s": [0.1, 0.3], "impulse_mNm": 50.0, "series_step_s": 0.01},
    "validate": {"controllers": ["lqr"], "cases": 2, "duration_s": 0.1},
    "control_period": {"controllers": ["lqr"], "designs": ["discrete"], "delays_samples": [0],
                       "recovery": [{"alpha0_deg": 2.0}], "period_range_ms": [0.5, 5.0], "tolerance_decades": 0.5,
                       "points_per_round": 2},
    "delay": {"controllers": ["lqr"], "designs": ["delay_aware"], "max_delay_samples": 4, "points_per_round": 2,
              "recovery": [{"alpha0_deg": 2.0}]},
    "quantisation": {"controllers": ["lqr"], "counts_per_rev": [1024, 65536], "velocity_sources": ["true"],
                     "recovery": [{"alpha0_deg": 2.0}], "seeds_per_value": 1, "error_from_s": 0.1},
    "rig_hold": {"controllers": ["lqg"]},
    "benchmark": {"controllers": ["lqr"], "model_parameters": {"parameters": ["L3"], "levels": 2},
                  "measurement_noise": {"max_angle_std_deg": 1.0, "max_s5_std_mm": 1.0, "levels": 2, "seeds": 1},
                  "actuator_noise": {"max_tau2_std_Nm": 1.0, "max_f5_std_N": 1.0, "levels": 2, "seeds": 1},
                  "actuator_lag": {"levels": 2}, "delay": {"levels": 2},
                  "random_pushes": {"runs": 2, "max_torque_mNm": 300.0, "start_window_s": [0.1, 0.2]}},
}


def write_spec(folder: Path, kind: str, **changes) -> Path:
    """A tiny spec of ``kind`` (0.3 s runs at dt = 0.5 ms unless changed) written to ``folder``."""
    data = {"kind": kind, "base_config": str(DEFAULT_CONFIG), "config_overrides": FAST, "duration_s": 0.3,
            **TINY[kind], **changes}
    path = folder / f"{kind}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def read(results_dir: Path, out: str, table: str) -> pd.DataFrame:
    return pd.read_csv(results_dir / out / f"{table}.csv")


# ---------------------------------------------------------------------------------------------
# Bisection


@pytest.mark.parametrize("points_per_round", [1, 3, 8])
def test_bisection_finds_a_known_threshold_to_tolerance(points_per_round):
    threshold, tolerance = 3.7, 0.01
    calls = []

    def stable(problems, values):
        calls.append(len(values))
        return values <= threshold

    (found,) = bisection.bisect_threshold(stable, 0.0, 10.0, tolerance, points_per_round)
    assert found.bracketed
    assert threshold - tolerance <= found.limit <= threshold < found.first_failure
    assert found.first_failure - found.limit <= tolerance * (1 + 1e-9)
    assert len(calls) <= bisection.bisection_rounds(0.0, 10.0, tolerance, points_per_round)
    assert all(n == points_per_round for n in calls)


def test_bisection_solves_several_problems_in_one_batch_and_flags_unbracketed():
    thresholds = np.array([1.0, 5.5, 20.0])          # the last one is above the bracket

    def stable(problems, values):
        return values <= thresholds[problems]

    found = bisection.bisect_threshold(stable, 0.0, np.full(3, 10.0), 0.05, points_per_round=4)
    for result, true in zip(found[:2], thresholds[:2]):
        assert result.bracketed and true - 0.05 <= result.limit <= true < result.first_failure
    assert not found[2].bracketed and found[2].limit == 10.0 and found[2].first_failure == np.inf


def test_bisection_spec_rejects_a_bracket_narrower_than_its_tolerance():
    with pytest.raises(ValueError, match="wider than tolerance"):
        specs.BisectionSpec(low=0.0, high=1.0, tolerance=2.0)


# ---------------------------------------------------------------------------------------------
# Expansion and chunking


def test_impulse_responses_expand_to_one_validated_config_per_value_and_seed(default_config):
    spec = impulse.ImpulseSweepSpec(controllers=["sosmc", "lqg"], axes=["alpha", "beta"], magnitudes_mNm=[1.0, 2.0, 3.0],
                                   seeds_per_value=2, duration_s=0.5, bisection={"high": 10, "tolerance": 1})
    cases = sweep_cases.case_grid(spec, (
        ({"controller": c, "axis": a, "magnitude_mNm": m},
         sweep_cases.merge_updates(sweep_cases.controller_update(c), sweep_cases.impulse_update(a, m)))
        for c in spec.controllers for a in spec.axes for m in spec.magnitudes_mNm))
    assert len(cases) == 2 * 2 * 3 * 2
    configs = [sweep_cases.build_config(default_config, case.update) for case in cases]
    for case, cfg in zip(cases, configs):
        assert cfg.simulation.controller == case.labels["controller"]
        assert cfg.disturbance.impulse_axis == case.labels["axis"]
        assert cfg.disturbance.impulse_mNm == case.labels["magnitude_mNm"]
        assert cfg.simulation.duration_s == 0.5
        assert cfg.plant == default_config.plant
    # common random numbers: replicate r has the same seed for every value, replicates differ
    seeds = {(c.labels["replicate"], cfg.disturbance.seed) for c, cfg in zip(cases, configs)}
    assert len(seeds) == 2 and len({s for _, s in seeds}) == 2
    chunks = sweep_chunks.plan_chunks("responses", cases, default_config, chunk_size=5)
    assert [len(c.cases) for c in chunks] == [5, 5, 2, 5, 5, 2]      # per controller: 12 runs in 5 + 5 + 2
    assert all(len({cfg.simulation.controller for cfg in c.configs}) == 1 for c in chunks)
    assert sorted(i for c in chunks for i in c.cases) == list(range(len(cases)))


def test_a_case_with_a_bad_value_is_a_one_line_config_error(default_config):
    with pytest.raises(ConfigError, match="impulse_axis"):
        sweep_cases.build_config(default_config, sweep_cases.impulse_update("gamma", 1.0))


def test_load_spec_names_file_and_key(tmp_path):
    path = write_spec(tmp_path, "noise", bands="many")
    with pytest.raises(ConfigError, match=r"noise.yaml: bands"):
        sweeps.load_spec(path, "noise")
    with pytest.raises(ConfigError, match="this command runs 'impulse'"):
        sweeps.load_spec(write_spec(tmp_path, "noise"), "impulse")


def test_the_default_specs_load(tmp_path):
    for kind in sweeps.SWEEPS:
        path = DEFAULT_SWEEPS_DIR / f"{kind}.yaml"
        spec = sweeps.load_spec(path, kind)
        assert sweeps.sweep_size(spec) > 0
        sweeps.load_base_config(path, spec)


# ---------------------------------------------------------------------------------------------
# Every sweep through the CLI


@pytest.mark.parametrize("kind", list(sweeps.SWEEPS))
def test_each_sweep_writes_its_tables_figures_and_summary(kind, tmp_path, run_cli, results_dir):
    assert kind in TINY, f"registered sweep kind {kind!r} has no tiny spec in TINY"
    spec = write_spec(tmp_path, kind)
    result = run_cli("sweep", sweeps.SWEEPS[kind].command, "--spec", str(spec), "--out", kind)
    assert result.exit_code == 0, result.output
    folder = results_dir / kind
    summary = yaml.safe_load((folder / "summary.json").read_text())
    pngs = [name for name in summary["files"] if name.endswith(".png")]
    assert pngs
    for name in summary["files"]:
        assert (folder / name).stat().st_size > 0
        if name.endswith(".csv"):
            assert len(pd.read_csv(folder / name)) > 0
    for png in pngs:   # each figure beside the data it shows
        assert png.replace(".png", ".csv") in summary["files"]
    assert summary["paper_comparison"] or not sweeps.SWEEPS[kind].headlines   # empty where the paper has no numbers
    assert (folder / "config.yaml").exists() and (folder / "spec.yaml").exists()


def test_impulse_deviation_never_shrinks_with_a_larger_impulse(tmp_path, run_cli, results_dir):
    spec = write_spec(tmp_path, "impulse")
    assert run_cli("sweep", "impulse", "--spec", str(spec), "--out", "mono").exit_code == 0
    runs = pd.concat([read(results_dir, "mono", "impulse_cases"), read(results_dir, "mono", "impulse_bisection")])
    # Among recovered runs. Beyond them the fact fails on the nonlinear plant: runs that end early
    # (fell, left the workspace) stop integrating, and close to failure the alpha impulse pumps
    # energy into beta, so the maximum of alpha itself can drop while beta grows.
    recovered = runs[runs.status == "stabilised"]
    for _, group in recovered.groupby(["controller", "axis", "replicate"]):
        ordered = group.drop_duplicates("magnitude_mNm").sort_values("magnitude_mNm")
        assert len(ordered) >= 4
        assert np.all(np.diff(ordered.max_deviation_deg.to_numpy()) >= -1e-12)
    limits = read(results_dir, "mono", "impulse_limits")
    assert np.allclose(limits.limit_angular_impulse_Nms, limits.limit_Nm * 1e-3)


def test_bad_options_are_one_line_errors(tmp_path, run_cli):
    spec = write_spec(tmp_path, "noise")
    result = run_cli("sweep", "noise", "--spec", str(spec), "--workers", "0")
    assert result.exit_code == 2 and "--workers" in result.output
    result = run_cli("sweep", "noise", "--spec", str(tmp_path / "missing.yaml"))
    assert result.exit_code == 2 and "sweep spec not found" in result.output
    result = run_cli("sweep", "noise", "--spec", str(spec), "--scheduler", "tcp://127.0.0.1:9")
    assert result.exit_code == 2 and "no Dask scheduler answers" in result.output
    # a linkage that cannot close at x_e: no controller can be designed, and the sweep says so
    result = run_cli("sweep", "noise", "--spec", str(spec), "--set", "mechanism.L4_mm=10")
    assert result.exit_code == 2 and result.stderr.strip().splitlines() == [
        "error: mechanism.L1_mm, L2_mm, L3_mm, L4_mm = 300, 100, 350, 10 (positive branch) at equilibrium.theta2_deg = 90, "
        "equilibrium.s5_mm = 0: the linkage cannot close (or is at its tangent assembly) at the equilibrium; choose "
        "another equilibrium or link lengths"]


# ---------------------------------------------------------------------------------------------
# Determinism: workers, Dask, resume


@pytest.fixture(scope="module")
def noise_spec(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("spec")
    return write_spec(folder, "noise", controllers=["sosmc", "lqg"], chunk_size=2)


@pytest.fixture(scope="module")
def reference_noise_csv(noise_spec, tmp_path_factory) -> str:
    """The noise sweep run in this process, one chunk after the other."""
    root = tmp_path_factory.mktemp("reference")
    spec = sweeps.load_spec(noise_spec, "noise")
    folder = RunFolder.create(root, "ref")
    sweeps.run_sweep(spec, sweeps.load_base_config(noise_spec, spec), folder)
    return folder.file("noise_cases.csv").read_text()


def test_results_do_not_depend_on_the_number_of_workers(noise_spec, reference_noise_csv, run_cli, results_dir):
    assert run_cli("sweep", "noise", "--spec", str(noise_spec), "--out", "two", "--workers", "2").exit_code == 0
    assert (results_dir / "two" / "noise_cases.csv").read_text() == reference_noise_csv


def test_results_do_not_depend_on_the_chunking_beyond_round_off(noise_spec, reference_noise_csv, tmp_path):
    spec = sweeps.load_spec(noise_spec, "noise").model_copy(update={"chunk_size": 64})   # one chunk per controller
    folder = RunFolder.create(tmp_path, "one-chunk")
    sweeps.run_sweep(spec, sweeps.load_base_config(noise_spec, spec), folder)
    # Same seeds, same statuses; batched linear algebra may round differently for another batch size.
    reference = pd.read_csv(io.StringIO(reference_noise_csv))
    pd.testing.assert_frame_equal(pd.read_csv(folder.file("noise_cases.csv")), reference, check_exact=False, rtol=1e-12)


def test_a_dask_cluster_gives_the_same_csv(noise_spec, reference_noise_csv, run_cli, results_dir):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        result = run_cli("sweep", "noise", "--spec", str(noise_spec), "--out", "dask",
                         "--scheduler", cluster.scheduler_address)
    assert result.exit_code == 0, result.output
    assert (results_dir / "dask" / "noise_cases.csv").read_text() == reference_noise_csv


def test_an_interrupted_sweep_resumes_to_the_same_csv(noise_spec, reference_noise_csv, run_cli, results_dir,
                                                      monkeypatch):
    from spatialpend_cli.sim import simulate_configs

    calls = []

    def counted(configs, record=True):
        calls.append(len(configs))
        return simulate_configs(configs, record=record)

    monkeypatch.setattr(sweep_chunks, "default_batch_function", lambda: counted)
    advance = sweeps.ChunkRunner.advance

    def ctrl_c_after_the_first_chunk(self, n_cases):
        advance(self, n_cases)
        if n_cases:
            raise KeyboardInterrupt

    folder = results_dir / "resumed"
    with monkeypatch.context() as patch:
        patch.setattr(sweeps.ChunkRunner, "advance", ctrl_c_after_the_first_chunk)
        result = run_cli("sweep", "noise", "--spec", str(noise_spec), "--out", "resumed")
    assert result.exit_code == 130 and "--resume" in result.output
    partial = results_dir / ".resumed.partial"       # kept aside: readers never see an unfinished run
    assert len(calls) == 1 and not folder.exists()
    assert len(list((partial / "chunks").glob("*.csv"))) == 1

    result = run_cli("sweep", "noise", "--spec", str(noise_spec), "--out", "resumed")
    assert result.exit_code == 2 and "--resume" in result.output          # no silent overwrite
    result = run_cli("sweep", "noise", "--spec", str(noise_spec), "--out", "resumed", "--resume")
    assert result.exit_code == 0, result.output
    assert len(calls) == len(list((folder / "chunks").glob("*.csv")))    # the first chunk was not rerun
    assert (folder / "noise_cases.csv").read_text() == reference_noise_csv


def test_chunk_names_change_with_the_simulators_code(default_config, monkeypatch):
    """A resumed sweep must not reuse chunks computed by other code."""
    cases = sweep_cases.case_grid(noise.NoiseSweepSpec(bands=[0.1]), [({"band": 0.1}, sweep_cases.noise_update(0.1))])
    before = [c.name for c in sweep_chunks.plan_chunks("bands", cases, default_config, chunk_size=4)]
    monkeypatch.setattr(sweep_chunks, "simulation_code_version", lambda: "0+edited")
    after = [c.name for c in sweep_chunks.plan_chunks("bands", cases, default_config, chunk_size=4)]
    assert len(before) == len(after) == 1 and before != after


def test_a_chunks_code_version_covers_the_simulator_and_never_the_report():
    from spatialpend_cli.output.provenance import PACKAGE_DIR, source_closure

    closure = {p.relative_to(PACKAGE_DIR).as_posix() for p in source_closure(("sim", "sweeps.chunks"))}
    assert {"sim/numpy_engine.py", "sim/kernel.py", "sim/rig.py", "model/dynamics.py", "control/lqg.py",
            "control/sosmc.py", "sweeps/chunks.py"} <= closure
    assert not [n for n in closure if n.startswith("report/") or n == "figures/paper.py"]


def test_length_update_scales_the_pendulum_as_a_uniform_rod_or_keeps_it(default_config):
    plant = default_config.plant
    rod = sweep_cases.build_config(default_config, length.length_update(default_config, 2.0, "uniform_rod")).plant
    assert rod.pendulum_length_mm == pytest.approx(2 * plant.pendulum_length_mm)
    assert rod.pendulum_mass_kg == pytest.approx(2 * plant.pendulum_mass_kg)
    assert rod.pendulum_Ix_kgm2 == pytest.approx(8 * plant.pendulum_Ix_kgm2)
    assert rod.pendulum_Iz_kgm2 == pytest.approx(2 * plant.pendulum_Iz_kgm2)
    same = sweep_cases.build_config(default_config, length.length_update(default_config, 0.5, "constant")).plant
    assert same.pendulum_length_mm == pytest.approx(0.5 * plant.pendulum_length_mm)
    assert (same.pendulum_mass_kg, same.pendulum_Ix_kgm2) == (plant.pendulum_mass_kg, plant.pendulum_Ix_kgm2)


def test_progress_reaches_the_announced_total(tmp_path):
    path = write_spec(tmp_path, "impulse", controllers=["lqg"])
    spec = sweeps.load_spec(path, "impulse")
    done = []
    sweeps.run_sweep(spec, sweeps.load_base_config(path, spec), RunFolder.create(tmp_path, "progress"),
                     progress=done.append)
    assert sum(done) == sweeps.sweep_size(spec)


def test_quick_runs_a_thinner_spec(tmp_path, run_cli, results_dir):
    spec = write_spec(tmp_path, "noise", bands=[0.01, 0.02, 0.05, 0.1, 0.2], seeds_per_value=3)
    assert run_cli("sweep", "noise", "--spec", str(spec), "--out", "quick", "--quick").exit_code == 0
    ran = yaml.safe_load((results_dir / "quick" / "spec.yaml").read_text())
    assert ran["seeds_per_value"] == 2 and len(ran["bands"]) < 5


def test_lowest_lci_by_outcome_separates_ended_from_surviving_runs():
    table = pd.DataFrame({"case": [0, 1, 2], "status": ["fell", "stabilised", "unsettled"]})
    series = pd.DataFrame({"case": [0, 0, 1, 1, 2, 2], "lci": [0.2, 0.001, 0.17, 0.15, 0.12, np.nan]})
    summary = initial_angle.lowest_lci_by_outcome(table, series)
    assert summary["ended"] == {"runs": 1, "lowest_lci_min": 0.001, "lowest_lci_max": 0.001}
    assert summary["survived"] == {"runs": 2, "lowest_lci_min": 0.12, "lowest_lci_max": 0.15}
