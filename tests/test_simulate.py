"""Closed-loop simulation on the nonlinear plant: recovery, equilibrium, estimator, statuses, seeds."""
import numpy as np
import pytest

from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control import CONTROLLERS
from spatialpend_cli.sim import (
    DIVERGED,
    FELL,
    LEFT_WORKSPACE,
    STABILISED,
    STATUSES,
    classify,
    impulse_force,
    settings_from_config,
    simulate_configs,
)

# Tests not about accuracy run at dt = 0.5 ms (the LQR's fast crank-rate pole, -2.6e3 rad/s,
# needs dt <= ~0.5 ms under a zero-order hold).
FAST = ["simulation.dt_s=5e-4", "simulation.control_period_s=5e-4", "simulation.record_interval_s=5e-4"]


def config(*overrides, fast=True):
    return load_config(DEFAULT_CONFIG, (FAST if fast else []) + list(overrides))


@pytest.mark.parametrize("controller", [name for name in CONTROLLERS if name != "none"])   # every feedback law
def test_three_degree_tilts_come_back_within_half_a_degree_by_one_second(controller):
    configs = [config(f"simulation.controller={controller}", f"disturbance.{axis}0_deg=3.0")
               for axis in ("alpha", "beta")]
    result = simulate_configs(configs)
    assert list(result.status) == [STABILISED, STABILISED]
    final = np.rad2deg(np.abs(result.x[:, -1, 2:4]))
    assert np.all(final < 0.5), final
    assert np.all(np.isfinite(result.settling_time)) and np.all(result.settling_time < 1.0)


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_no_disturbance_stays_at_equilibrium(controller):
    cfg = config(f"simulation.controller={controller}", "simulation.duration_s=0.2")
    result = simulate_configs([cfg])
    x_e = np.r_[cfg.equilibrium_q(), np.zeros(4)]
    assert result.status[0] == STABILISED
    assert np.max(np.abs(result.x[0] - x_e)) < 1e-9
    assert result.settling_time[0] == 0.0


def test_sosmc_with_the_printed_gains_recovers_tilts_and_an_impulse_within_one_second():
    """flat_angle_rate with every section 3.1 gain as printed: 3 deg on alpha, on beta, 300 mN m for 1 ms on alpha."""
    printed = DEFAULT_CONFIG.parent / "sosmc_printed.yaml"
    cases = ["disturbance.alpha0_deg=3.0", "disturbance.beta0_deg=3.0", "disturbance.impulse_mNm=300"]
    result = simulate_configs([load_config(printed, FAST + [case]) for case in cases])
    assert list(result.status) == [STABILISED] * 3
    assert np.all(np.rad2deg(np.abs(result.x[:, -1, 2:4])) < 0.5)
    assert np.all(result.settling_time < 1.0)


def test_kalman_estimate_error_shrinks_with_measurement_noise():
    cfg = config("simulation.controller=lqg", "kalman.initial_estimate=equilibrium", "disturbance.alpha0_deg=2.0",
                 "disturbance.measurement_noise_angle_deg=0.05", "disturbance.measurement_noise_s5_mm=0.05",
                 "simulation.duration_s=0.6")
    result = simulate_configs([cfg])
    error = np.linalg.norm((result.x_hat[0] - result.x[0])[:, :4], axis=1)
    t = result.t
    assert error[0] > np.deg2rad(1.9)                        # the filter starts at x_e
    assert np.max(error[t > 0.3]) < 0.05 * error[0]


def test_sosmc_effort_is_continuous():
    """tanh in place of sign: the command changes by a small fraction of its range per 0.5 ms step."""
    result = simulate_configs([config("simulation.controller=sosmc", "disturbance.alpha0_deg=3.0",
                                      "simulation.duration_s=0.5")])
    u = result.u[0]
    step = np.max(np.abs(np.diff(u, axis=0)), axis=0)
    span = np.max(np.abs(u), axis=0)
    assert np.all(step < 0.05 * span), (step, span)


def test_huge_impulse_makes_the_pendulum_fall():
    cfg = config("simulation.controller=lqg", "disturbance.impulse_mNm=50000", "simulation.duration_s=0.6")
    result = simulate_configs([cfg])
    assert result.status[0] == FELL
    assert 0.2 < result.end_time[0] < 0.6
    rec = result.t <= result.end_time[0]
    assert np.all(np.isfinite(result.x[0, rec])) and np.all(np.isnan(result.x[0, ~rec]))


def test_s5_out_of_range_ends_as_left_workspace():
    result = simulate_configs([config("simulation.controller=lqr", "disturbance.alpha0_deg=3.0",
                                      "mechanism.s5_range_mm=[-2.0, 2.0]", "simulation.duration_s=0.5")])
    assert result.status[0] == LEFT_WORKSPACE
    assert result.end_time[0] < 0.5


def test_near_singular_coupling_ends_as_left_workspace_not_an_exception():
    result = simulate_configs([config("simulation.controller=sosmc", "sosmc.singular_tolerance=0.9",
                                      "simulation.duration_s=0.05")])
    assert result.status[0] == LEFT_WORKSPACE and result.end_time[0] == 0.0


def test_open_loop_falls():
    result = simulate_configs([config("simulation.controller=none", "disturbance.alpha0_deg=1.0")])
    assert result.status[0] == FELL


def test_saturation_clips_the_command():
    result = simulate_configs([config("simulation.controller=lqr", "disturbance.beta0_deg=3.0",
                                      "simulation.tau2_max_Nm=0.1", "simulation.f5_max_N=0.5",
                                      "simulation.duration_s=0.1")])
    u = result.u[0]
    assert np.max(np.abs(u[:, 0])) == pytest.approx(0.1) and np.max(np.abs(u[:, 1])) <= 0.5


def test_eq_15_alone_drifts_out_of_the_workspace():
    """NOTES item 10: the literal reading (pendulum reference zero) recovers the angle, loses the base."""
    result = simulate_configs([config("simulation.controller=sosmc", "sosmc.combination=pendulum_only",
                                      "disturbance.alpha0_deg=3.0", "simulation.duration_s=3")], record=False)
    assert result.status[0] == LEFT_WORKSPACE and 0.5 < result.end_time[0] < 3.0


def test_classify_orders_the_reasons():
    cfg = config()
    settings, params = settings_from_config(cfg), cfg.plant_params()
    x = np.tile(np.r_[cfg.equilibrium_q(), np.zeros(4)], (4, 1))
    x[1, 2] = 1.0                                            # fell
    x[2, 1] = 0.5                                            # s5 beyond 300 mm
    x[3, 5] = np.inf                                         # non-finite state
    z = np.zeros((4, 0))
    code = classify(x, z, np.zeros(4, dtype=bool), settings, params)
    assert [STATUSES[c] if c >= 0 else "running" for c in code] == ["running", FELL, LEFT_WORKSPACE, DIVERGED]


def test_impulse_is_exact_whatever_the_step_alignment():
    windows = np.array([[[0.2, 0.201]], [[0.20003, 0.20103]]])
    torque = np.array([[[7.5e-3, 0.0]], [[0.0, 2.0e-3]]])       # (run, window, [alpha, beta])
    for dt in (1e-4, 3e-4, 7e-5):
        total = sum(impulse_force(windows, torque, k * dt, dt) * dt for k in range(int(0.3 / dt)))
        np.testing.assert_allclose(total, torque[:, 0] * 1e-3, rtol=1e-9, atol=1e-15)
    steps = [impulse_force(windows[:1], torque[:1], k * 1e-4, 1e-4)[0, 0] for k in range(1990, 2020)]
    assert np.count_nonzero(steps) == 10 and set(np.unique(steps)) == {0.0, 7.5e-3}


def test_paper_sized_impulse_barely_moves_the_pendulum():
    """NOTES item 5: 7.5 mN m for 1 ms changes alpha by about 0.01 deg."""
    result = simulate_configs([config("simulation.controller=lqg", "disturbance.impulse_mNm=7.5",
                                      "simulation.duration_s=0.4")], record=False)
    assert result.status[0] == STABILISED
    assert 0.001 < np.rad2deg(result.max_abs_alpha[0]) < 0.05
    assert result.x is None and result.t is None


def noisy(seed, impulse=0.0):
    return config("simulation.controller=lqg", "disturbance.noise_tau2_Nm=0.05", "disturbance.noise_f5_N=0.05",
                  "disturbance.measurement_noise_angle_deg=0.02", f"disturbance.seed={seed}",
                  f"disturbance.impulse_mNm={impulse}", "simulation.duration_s=0.1")


def test_seeds_are_reproducible_and_independent_of_the_batch():
    alone = simulate_configs([noisy(3)])
    batched = simulate_configs([noisy(4, impulse=100.0), noisy(3), noisy(5)])
    np.testing.assert_array_equal(alone.disturbance[0], batched.disturbance[1])   # the same noise, bit for bit
    np.testing.assert_allclose(alone.x[0], batched.x[1], rtol=0, atol=1e-12)     # scalar vs batched round-off
    assert not np.array_equal(batched.x[0], batched.x[2])
    band = batched.disturbance[:, :, :2]
    assert np.all(np.abs(band) <= 0.05) and np.std(band) > 0.02     # uniform in the +-0.05 band


def test_configs_must_share_everything_but_the_disturbance():
    with pytest.raises(ValueError, match="outside the disturbance"):
        simulate_configs([config(), config("lqr.rho=1.0")])


def test_summary_rows_are_plain():
    result = simulate_configs([config("simulation.duration_s=0.05")], record=False)
    (row,) = result.summary_rows()
    assert row["status"] == STABILISED
    assert all(isinstance(v, (float, str)) for v in row.values())
    assert set(row) >= {"max_abs_alpha_deg", "settling_time_s", "rms_tau2_Nm", "rms_f5_N", "end_time_s"}


def test_batch_1_and_batch_n_agree():
    """The single-run fast path of the dynamics and the batched path integrate the same system."""
    cfgs = [config("simulation.controller=lqr", f"disturbance.alpha0_deg={a}", "simulation.duration_s=0.05")
            for a in (1.0, 2.0)]
    one = simulate_configs(cfgs[1:])
    two = simulate_configs(cfgs)
    np.testing.assert_allclose(one.x[0], two.x[1], rtol=0, atol=1e-12)


# --- CLI -------------------------------------------------------------------------------------

def run_cli(tmp_path, *args):
    from typer.testing import CliRunner

    from spatialpend_cli.cli import app

    return CliRunner().invoke(app, ["simulate", "--set", f"output.results_dir={tmp_path}", *args])


@pytest.mark.parametrize("args, key", [(["--controller", "pid"], "simulation.controller"),
                                        (["--dt", "-1e-4"], "simulation.dt_s"),
                                        (["--axis", "gamma"], "disturbance.impulse_axis")])
def test_cli_bad_options_get_one_line_and_exit_2(tmp_path, args, key):
    result = run_cli(tmp_path, *args)
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and key in lines[0]


def test_cli_writes_series_figures_and_summary(tmp_path):
    import json

    import pandas as pd

    result = run_cli(tmp_path, "--controller", "sosmc", "--alpha0", "2", "--duration", "0.05", "--dt", "5e-4",
                     "-o", "run")
    assert result.exit_code == 0, result.output
    folder = tmp_path / "run"
    for name in ("timeseries.csv", "angles.png", "actuators.png", "summary.json", "config.yaml"):
        assert (folder / name).is_file()
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["controller"] == "sosmc" and summary["status"] in ("stabilised", "unsettled")
    assert summary["K_r"] is None and summary["design"]["combination"] == "flat_angle_rate"
    assert "last 0.2 s" in summary["stabilised_definition"]
    series = pd.read_csv(folder / "timeseries.csv")
    assert series.alpha_deg.iloc[0] == pytest.approx(2.0) and not series.isna().any().any()
    assert {"tau2_Nm", "f5_N", "impulse_alpha_Nm", "pivot_x_mm", "pivot_y_mm"} <= set(series.columns)


def test_lqr_needs_a_control_period_below_its_crank_rate_pole():
    """The -2.6e3 rad/s closed-loop pole: held for 1 ms the loop is unstable, for 0.5 ms it is not."""
    statuses = {}
    for period in ("5e-4", "1e-3"):
        cfg = load_config(DEFAULT_CONFIG, [f"simulation.dt_s={period}", f"simulation.control_period_s={period}",
                                           "simulation.controller=lqr", "disturbance.alpha0_deg=1.0",
                                           "simulation.duration_s=0.8"])
        statuses[period] = simulate_configs([cfg], record=False).status[0]
    assert statuses["5e-4"] == STABILISED and statuses["1e-3"] != STABILISED


def test_noise_streams_uniform_band_and_gaussian_sigma():
    from spatialpend_cli.sim import NoiseStreams, disturbances_from_configs

    cfgs = [config("disturbance.noise_tau2_Nm=0.5", "disturbance.noise_f5_N=2.0", f"disturbance.noise_distribution={d}",
                   "disturbance.measurement_noise_angle_deg=0.1", "disturbance.seed=7") for d in ("uniform", "gaussian")]
    dist = disturbances_from_configs(cfgs, np.asarray(cfgs[0].equilibrium_q()))
    noise = NoiseStreams(dist)
    actuator = np.stack([noise.period(p)[0] for p in range(2000)], axis=1)       # (2 runs, 2000, 2)
    measurement = np.stack([noise.period(p)[1] for p in range(2000)], axis=1)
    assert np.all(np.abs(actuator[0]) <= [0.5, 2.0])
    np.testing.assert_allclose(actuator[0].std(axis=0), np.array([0.5, 2.0]) / np.sqrt(3), rtol=0.05)
    np.testing.assert_allclose(actuator[1].std(axis=0), [0.5, 2.0], rtol=0.05)
    np.testing.assert_allclose(measurement[0, :, 2].std(), np.deg2rad(0.1), rtol=0.05)
    assert np.all(measurement[:, :, 1] == 0.0)                                  # no s5 noise configured
    np.testing.assert_array_equal(measurement[0], measurement[1])               # same seed, same stream


def test_repeated_impulses_pad_and_fire():
    from spatialpend_cli.sim import disturbances_from_configs

    cfgs = [config("disturbance.impulse_mNm=5", "disturbance.impulse_repeat_starts_s=[0.5, 0.8]"),
            config("disturbance.impulse_mNm=5", "disturbance.impulse_axis=beta")]
    dist = disturbances_from_configs(cfgs, np.asarray(cfgs[0].equilibrium_q()))
    assert dist.impulse_windows.shape == (2, 3, 2) and np.isnan(dist.impulse_windows[1, 1:]).all()
    total = sum(impulse_force(dist.impulse_windows, dist.impulse_torque, k * 1e-4, 1e-4) * 1e-4 for k in range(10000))
    np.testing.assert_allclose(total, [[3 * 5e-6, 0.0], [0.0, 5e-6]], rtol=1e-9)


def test_numerical_core_imports_neither_pandas_nor_matplotlib():
    """The project's layering: kinematics .. the simulator are plain array code. Checked on the modules'
    own import statements (python-control, which LQR/LQG use, loads matplotlib itself)."""
    import ast
    from pathlib import Path

    import spatialpend_cli

    package = Path(spatialpend_cli.__file__).parent
    core = ["model/kinematics.py", "model/synthesis.py", "model/dynamics.py", "model/_dynamics_generated.py",
            "model/linearize.py", *(f"sim/{p.name}" for p in (package / "sim").glob("*.py") if p.name != "advisories.py"),
            *(f"control/{p.name}" for p in (package / "control").glob("*.py"))]
    for name in core:
        tree = ast.parse((package / name).read_text())
        imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
        imported |= {node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
        assert not {m.split(".")[0] for m in imported} & {"pandas", "matplotlib"}, name


def test_pushes_are_windows_with_their_own_torques():
    from spatialpend_cli.sim import disturbances_from_configs

    cfg = config("disturbance.pushes=[{start_s: 0.3, alpha_mNm: 4.0, beta_mNm: 0.0}, "
                 "{start_s: 0.6, alpha_mNm: -2.0, beta_mNm: 3.0}]")
    dist = disturbances_from_configs([cfg], np.asarray(cfg.equilibrium_q()))
    total = sum(impulse_force(dist.impulse_windows, dist.impulse_torque, k * 1e-4, 1e-4) * 1e-4 for k in range(10000))
    np.testing.assert_allclose(total, [[2e-6, 3e-6]], rtol=1e-9)   # N m s: (4 - 2, 0 + 3) mN m for 1 ms


MISMATCH_RUN = ("simulation.controller=lqr", "simulation.duration_s=0.3", "disturbance.alpha0_deg=3",
                "disturbance.beta0_deg=3")


def test_a_plant_parameter_scaled_by_one_reproduces_the_nominal_run_exactly():
    nominal = config(*MISMATCH_RUN)
    heavier = config(*MISMATCH_RUN, "plant_mismatch.factors.pendulum_mass=1.2")
    mixed = simulate_configs([nominal, heavier])          # pendulum_mass is a per-run array here
    shared = simulate_configs([nominal, nominal])          # ... and a float here
    np.testing.assert_array_equal(mixed.x[0], shared.x[0])
    assert not np.allclose(mixed.x[1], mixed.x[0], rtol=0, atol=1e-9)   # the heavier plant is integrated


def test_a_batch_of_mixed_plants_equals_the_runs_one_by_one():
    mismatches = ["plant_mismatch.factors.pendulum_mass=1.2", "plant_mismatch.factors.L3=0.8",
                  "plant_mismatch.factors.pendulum_com_distance=0.9", "plant_mismatch.factors.m5=1.25"]
    configs = [config(*MISMATCH_RUN, m) for m in mismatches]
    batch = simulate_configs(configs)
    assert batch.status[1] == FELL and FELL not in batch.status[[0, 2, 3]]   # L3 0.8x defeats the nominal LQR
    for i, cfg in enumerate(configs):
        alone = simulate_configs([cfg])
        assert (alone.status[0], alone.end_time[0]) == (batch.status[i], batch.end_time[i])
        if batch.status[i] != FELL:   # a falling run amplifies the scalar-vs-batched round-off exponentially
            np.testing.assert_allclose(alone.x[0], batch.x[i], rtol=0, atol=1e-12)
