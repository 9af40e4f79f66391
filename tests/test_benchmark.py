"""The robustness scorecard and the Monte Carlo study: scores, tables, determinism, bad input."""
import numpy as np
import pandas as pd
import pytest
import yaml

from spatialpend_cli.config import DEFAULT_CONFIG, DEFAULT_SWEEPS_DIR, ConfigError, load_config
from spatialpend_cli.sweeps import ChunkRunner
from spatialpend_cli.sweeps.benchmark import (
    CATEGORIES,
    BenchmarkSpec,
    category_cases,
    level_table,
    quick_spec,
    run_benchmark,
    with_options,
)

SHIPPED_SPEC = DEFAULT_SWEEPS_DIR / "benchmark.yaml"

# A small benchmark: 1 s holds, 3 levels, 2 seeds, 3 pushes, two parameters.
SMALL = {
    "controllers": ["none", "lqr"], "duration_s": 1.0, "chunk_size": 512,
    "config_overrides": ["simulation.dt_s=5.0e-4", "simulation.control_period_s=5.0e-4"],
    "model_parameters": {"parameters": ["pendulum_mass", "L3"], "levels": 3},
    "measurement_noise": {"max_angle_std_deg": 2.0, "max_s5_std_mm": 2.0, "levels": 3, "seeds": 2},
    "actuator_noise": {"max_tau2_std_Nm": 2.0, "max_f5_std_N": 2.0, "levels": 3, "seeds": 2},
    "actuator_lag": {"levels": 3}, "delay": {"levels": 3},
    "random_pushes": {"runs": 3, "max_torque_mNm": 1000.0, "start_window_s": [0.3, 0.5]},
}


def small_spec(**changes) -> BenchmarkSpec:
    return BenchmarkSpec.model_validate({**SMALL, **changes})


def base_config(spec: BenchmarkSpec):
    return load_config(DEFAULT_CONFIG, spec.config_overrides)


@pytest.fixture(scope="module")
def small_run():
    spec = small_spec()
    return spec, run_benchmark(spec, base_config(spec), ChunkRunner())


def test_the_shipped_spec_validates_and_has_the_issue_s_sizes():
    spec = BenchmarkSpec.model_validate(yaml.safe_load(SHIPPED_SPEC.read_text()))
    assert spec.model_parameters.levels == 21 and spec.model_parameters.factor_range == (0.75, 1.25)
    assert len(spec.model_parameters.parameters) == 15
    assert (spec.measurement_noise.levels, spec.measurement_noise.seeds) == (21, 10)
    assert (spec.actuator_noise.levels, spec.actuator_noise.seeds) == (21, 10)
    assert (spec.random_pushes.runs, spec.random_pushes.pulses_per_run) == (50, 3)
    quick = quick_spec(spec)
    assert quick.model_parameters.levels == 5 and quick.random_pushes.runs == 10 and quick.delay.levels == 5
    assert (spec.actuator_lag.levels, spec.delay.levels, spec.delay.max_delay_ms) == (21, 21, 20.0)


def test_the_none_controller_scores_zero_everywhere_and_scores_lie_in_0_1(small_run):
    spec, output = small_run
    scorecard = output.figures["scorecard"].data.set_index("controller")
    assert list(scorecard.columns) == [*CATEGORIES, "overall"]
    assert (scorecard.loc["none"] == 0.0).all()
    assert ((scorecard >= 0) & (scorecard <= 1)).all().all()
    assert scorecard.loc["lqr", "overall"] > 0     # the nominal design holds somewhere
    np.testing.assert_allclose(scorecard["overall"], scorecard[list(CATEGORIES)].mean(axis=1))


def test_a_level_succeeds_when_more_than_half_its_seeds_do():
    runs = pd.DataFrame({"controller": "lqr", "category": "actuator_noise", "parameter": "tau2_std_Nm",
                         "level": [0, 0, 1, 1, 1], "level_value": [0.0, 0.0, 1.0, 1.0, 1.0],
                         "status": ["stabilised", "fell", "stabilised", "stabilised", "unsettled"]})
    assert level_table(runs)["success"].tolist() == [False, True]


def test_the_sensitivity_table_has_one_row_per_parameter_and_level(small_run):
    spec, output = small_run
    sensitivity = output.figures["sensitivity"].data
    assert len(sensitivity) == len(spec.controllers) * 2 * 3
    assert not sensitivity.duplicated(["controller", "parameter", "level"]).any()
    np.testing.assert_allclose(sorted(sensitivity.factor.unique()), [0.75, 1.0, 1.25])
    assert sensitivity.assembles.all() and sensitivity.success.notna().all()


def test_the_factor_one_level_is_the_nominal_run(small_run):
    """The 1.0x level of every parameter is the nominal design's run, bit for bit."""
    spec, output = small_run
    runs = output.tables["benchmark_runs"]
    unit = runs[(runs.category == "model_parameters") & (runs.level_value == 1.0) & (runs.controller == "lqr")]
    assert len(unit) == 2
    measured = ["status", "max_abs_alpha_deg", "max_abs_beta_deg", "settling_time_s", "rms_tau2_Nm", "rms_f5_N"]
    quiet = runs[(runs.category == "measurement_noise") & (runs.level == 0) & (runs.controller == "lqr")]
    for frame in (unit.iloc[1:], quiet):     # the zero-noise level is the nominal run too
        pd.testing.assert_frame_equal(frame[measured].reset_index(drop=True),
                                      unit.iloc[[0] * len(frame)][measured].reset_index(drop=True))


def test_the_benchmark_is_deterministic(small_run, tmp_path):
    spec, output = small_run
    again = run_benchmark(spec, base_config(spec), ChunkRunner())
    first = output.tables["benchmark_runs"].to_csv(index=False)
    assert again.tables["benchmark_runs"].to_csv(index=False) == first


def test_pushes_and_noise_seeds_come_from_the_spec_seed():
    spec = small_spec()
    pushes = category_cases(spec, base_config(spec), "random_pushes")
    again = category_cases(spec, base_config(spec), "random_pushes")
    other = category_cases(small_spec(seed=1), base_config(spec), "random_pushes")
    assert [c.update for c in pushes] == [c.update for c in again] != [c.update for c in other]
    starts = [p["start_s"] for p in pushes[0].update["disturbance"]["pushes"]]
    assert len(starts) == 3 and all(0.3 <= t <= 0.5 for t in starts)
    torques = [abs(p[k]) for c in pushes for p in c.update["disturbance"]["pushes"] for k in ("alpha_mNm", "beta_mNm")]
    assert max(torques) <= 1000.0


def test_delay_levels_are_whole_control_periods_and_lag_levels_time_constants():
    spec = small_spec(delay={"levels": 5, "max_delay_ms": 2.0}, actuator_lag={"levels": 3, "max_time_constant_ms": 4.0})
    base = base_config(spec)                       # control period 0.5 ms
    delays = [c.update["sensors"]["delay_samples"] for c in category_cases(spec, base, "delay") if c.labels["controller"] == "lqr"]
    assert delays == [0, 1, 2, 3, 4]
    lags = [c.update["actuators"]["time_constant_s"] for c in category_cases(spec, base, "actuator_lag")][:3]
    np.testing.assert_allclose(lags, [0.0, 2e-3, 4e-3])


def test_link_lengths_that_cannot_close_the_loop_are_not_run():
    # L3 at 2.5x: |L3 - L4| = 675 mm exceeds |D - B| = 316 mm at x_e, the loop cannot close
    spec = small_spec(model_parameters={"parameters": ["L3"], "levels": 2, "factor_range": [1.0, 2.5]})
    cases = category_cases(spec, base_config(spec), "model_parameters")
    factors = sorted({c.labels["level_value"] for c in cases})
    assert factors == [1.0]


def test_monte_carlo_rates_intervals_and_correlations():
    spec = small_spec(controllers=["lqr"], monte_carlo={"runs": 6, "spreads": [0.0, 0.3]})
    output = run_benchmark(spec, base_config(spec), ChunkRunner())
    rates = output.figures["monte_carlo"].data
    assert len(rates) == 2 and (rates.runs == 6).all()
    assert ((rates.ci_low <= rates.success_rate) & (rates.success_rate <= rates.ci_high)).all()
    assert rates.set_index("spread").loc[0.0, "success_rate"] == 1.0     # spread 0: the nominal plant
    correlations = output.tables["monte_carlo_correlations"]
    assert len(correlations) == 2 * 15
    assert correlations[correlations.spread == 0.0].rank_correlation_with_failure.isna().all()
    runs = output.tables["monte_carlo_runs"]
    factors = runs[runs.spread == 0.3].filter(like="_factor")
    assert factors.shape[1] == 15 and (factors.min() >= 0.7).all() and (factors.max() <= 1.3).all()


@pytest.mark.parametrize("options, key", [
    ({"spreads": [-0.1]}, "--spread"), ({"spreads": [0.95]}, "--spread"), ({"monte_carlo_runs": 0}, "--monte-carlo"),
    ({"categories": ["delay_ms"]}, "--categories"), ({"controllers": ["pid"]}, "--controllers"),
])
def test_bad_options_are_refused_in_one_line_naming_the_option(options, key):
    with pytest.raises(ConfigError) as error:
        with_options(small_spec(), **options)
    message = str(error.value)
    assert key in message and "\n" not in message


def test_an_unknown_parameter_is_refused():
    with pytest.raises(ValueError, match="parameters"):
        small_spec(model_parameters={"parameters": ["pendulum_colour"]})


# ---------------------------------------------------------------------------------------------
# Through the CLI


def tiny_spec_file(folder, **changes):
    path = folder / "benchmark.yaml"
    path.write_text(yaml.safe_dump({"kind": "benchmark", "base_config": str(DEFAULT_CONFIG), **SMALL,
                                    "controllers": ["lqr"], "duration_s": 0.6, **changes}))
    return path


@pytest.mark.parametrize("args, key", [
    (["--spread", "-0.1"], "--spread"), (["--spread", "0.95"], "--spread"), (["--monte-carlo", "0"], "--monte-carlo"),
    (["--spread", "0.1,x"], "--spread"), (["--categories", "model_parameters,latency"], "--categories"),
    (["--controllers", "lqr,pid"], "--controllers"),
    (["--monte-carlo", "1000000000000000000000000000000"], "--monte-carlo 1000000000000000000000000000000 asks for"),
])
def test_cli_bad_options_get_one_line_and_exit_2(tmp_path, run_cli, args, key):
    result = run_cli("benchmark", "--spec", str(tiny_spec_file(tmp_path)), *args)
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in result.output


def test_cli_unknown_parameter_in_the_spec_exits_2(tmp_path, run_cli):
    spec = tiny_spec_file(tmp_path, model_parameters={"parameters": ["pendulum_colour"]})
    result = run_cli("benchmark", "--spec", str(spec))
    assert result.exit_code == 2 and "parameters" in result.output and len(result.output.strip().splitlines()) == 1


def test_cli_writes_the_scorecard_and_resumes_with_the_same_csv(tmp_path, run_cli, results_dir):
    spec = str(tiny_spec_file(tmp_path, random_pushes={"runs": 2, "max_torque_mNm": 300.0, "start_window_s": [0.2, 0.3]}))
    first = run_cli("benchmark", "--spec", spec, "--out", "bench", "--controllers", "lqr,none")
    assert first.exit_code == 0, first.output
    assert "none: overall 0.000" in first.output
    folder = results_dir / "bench"
    for name in ("scorecard.csv", "scorecard.png", "sensitivity.csv", "sensitivity.png", "benchmark_runs.csv",
                 "summary.json"):
        assert (folder / name).stat().st_size > 0
    runs = (folder / "benchmark_runs.csv").read_text()
    chunks = sorted((folder / "chunks").glob("*.csv"))
    chunks[-1].unlink()                          # as if interrupted before the last chunk was written
    again = run_cli("benchmark", "--spec", spec, "--out", "bench", "--controllers", "lqr,none", "--resume", "--workers", "2")
    assert again.exit_code == 0, again.output
    assert (folder / "benchmark_runs.csv").read_text() == runs


def test_a_dask_cluster_gives_the_same_csv(tmp_path, run_cli, results_dir):
    distributed = pytest.importorskip("distributed")
    spec = str(tiny_spec_file(tmp_path))
    assert run_cli("benchmark", "--spec", spec, "--out", "local").exit_code == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        result = run_cli("benchmark", "--spec", spec, "--out", "dask", "--scheduler", cluster.scheduler_address)
    assert result.exit_code == 0, result.output
    local, dask = ((results_dir / out / "benchmark_runs.csv").read_text() for out in ("local", "dask"))
    assert dask == local


def test_cli_monte_carlo_writes_its_tables_and_figure(tmp_path, run_cli, results_dir):
    result = run_cli("benchmark", "--spec", str(tiny_spec_file(tmp_path)), "--monte-carlo", "4", "--spread", "0.1,0.3",
                     "--out", "mc")
    assert result.exit_code == 0, result.output
    folder = results_dir / "mc"
    rates = pd.read_csv(folder / "monte_carlo.csv")
    assert sorted(rates.spread) == [0.1, 0.3] and set(rates.controller) == {"lqr"}
    assert ((rates.ci_low <= rates.success_rate) & (rates.success_rate <= rates.ci_high)).all()
    runs = pd.read_csv(folder / "monte_carlo_runs.csv")
    assert len(runs) == 2 * 4 and set(runs.category) == {"monte_carlo"}
    assert len(pd.read_csv(folder / "monte_carlo_correlations.csv")) > 0
    assert (folder / "monte_carlo.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
