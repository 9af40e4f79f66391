"""The region of attraction a controller provably keeps (roa/certify.py, spatialpend roa), with modest N."""
import csv

import numpy as np
import pytest

from spatialpend_cli import sim
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control.discrete import zero_order_hold
from spatialpend_cli.roa import certify as roa, loop as roa_loop, study as roa_study

CHECK_S = 0.5                      # s, each simulated run


@pytest.fixture(scope="module")
def lqr():
    cfg = load_config(DEFAULT_CONFIG)
    loop = roa_loop.sampled_loop("lqr", cfg)
    return cfg, loop, roa.lyapunov_candidate(loop, roa.design_candidate(loop))


def test_the_sampled_loop_linearises_to_the_zero_order_hold_model(lqr):
    """The finite-difference Jacobian of one period of the nonlinear loop is Ad - Bd K_r of the linearisation."""
    cfg, loop, candidate = lqr
    controller = loop.controller
    Ad, Bd = zero_order_hold(controller.A, controller.B, cfg.simulation.control_period_s)
    np.testing.assert_allclose(loop.jacobian(), Ad - Bd @ controller.K_r, rtol=0, atol=1e-6)
    assert np.abs(loop.step(np.zeros((1, 8)))).max() == 0.0          # x_e is an equilibrium of the loop
    assert candidate.source == "riccati" and candidate.spectral_radius < 1


def test_the_riccati_candidate_is_the_care_solution_and_falls_on_the_sampled_linear_loop(lqr):
    cfg, loop, candidate = lqr
    P, K = candidate.P, loop.controller.K_r
    np.testing.assert_allclose(K, np.linalg.solve(cfg.lqr.gamma * np.eye(2), loop.controller.B.T @ P), rtol=1e-6)
    J = loop.jacobian()
    assert np.linalg.eigvalsh(J.T @ P @ J - P).max() < 0


def test_lqr_rho_agrees_with_another_seed_and_twice_the_samples(lqr):
    cfg, loop, candidate = lqr
    first = roa.certified_level(loop, candidate.P, 10_000, np.random.default_rng(0), 0.99, 1.1)
    second = roa.certified_level(loop, candidate.P, 20_000, np.random.default_rng(1), 0.99, 1.1)
    assert first.rho > 0 and second.rho > 0
    assert abs(first.rho - second.rho) <= 0.1 * second.rho
    # the statement: no counterexample among the samples after the last shrink, epsilon = ln(1/delta) / n
    assert second.confirming > 0
    assert second.epsilon == pytest.approx(np.log(100.0) / second.confirming)


def test_every_state_of_the_lqr_set_simulated_stays_in_it_with_v_falling(lqr):
    cfg, loop, candidate = lqr
    rng = np.random.default_rng(2)
    level = roa.certified_level(loop, candidate.P, 10_000, rng, 0.99, 1.1)
    check = roa_study.check_by_simulation(loop, candidate.P, level.rho, 1000, rng, CHECK_S, 1e-2)
    assert check.states == 1000
    assert check.successes == 1000 and check.left_set == 0 and check.v_rose == 0
    assert set(check.statuses) <= {sim.STABILISED, sim.UNSETTLED}
    assert check.worst_v_ratio < 1 and check.worst_final_ratio < 1


def test_a_state_beyond_the_level_is_a_counterexample_the_check_would_see(lqr):
    """Where V does not fall at a state, the one-period map says so: the test of the check is not vacuous."""
    cfg, loop, candidate = lqr
    rng = np.random.default_rng(3)
    level = roa.certified_level(loop, candidate.P, 10_000, rng, 0.99, 1.1)
    xi = roa.uniform_in_ellipsoid(candidate.P, 100 * level.rho, 2000, rng)
    assert roa.counterexamples(loop, candidate.P, xi).any()


@pytest.mark.parametrize("name", ["lqr", "lqg", "sosmc"])
def test_no_grid_point_of_the_basin_map_in_the_certified_slice_falls(name):
    """The map from rest on a grid around the slice (a few points inside it) and on the report's coarse grid:
    every point inside the slice is stabilised or unsettled; the coarse map does have points that fall."""
    cfg = load_config(DEFAULT_CONFIG)
    spec = roa.RoaSpec(controllers=[name], samples=4000, check_states=50, duration_s=CHECK_S,
                       basin=roa.BasinGrid(points_per_axis=7))
    result = roa_study.run_roa(cfg, spec)[0]
    assert result.certified
    assert result.failures_inside() == 0 and result.inside_slice().sum() >= 1
    assert np.isin(result.basin.status, [sim.FELL, sim.LEFT_WORKSPACE]).any()
    loop = roa_loop.sampled_loop(name, cfg)
    a, b = 1.2 * result.slice_extent_deg("alpha"), 1.2 * result.slice_extent_deg("beta")
    close = roa_study.basin_map(loop, result.candidate.P, roa.BasinGrid(alpha0_range_deg=(-a, a), beta0_range_deg=(-b, b),
                                                                  points_per_axis=9), CHECK_S)
    inside = close.V0 <= result.rho
    assert inside.sum() >= 9
    assert set(close.status[inside]) <= {sim.STABILISED, sim.UNSETTLED}


def test_the_lqr_held_at_1_ms_has_no_region_and_says_so(run_cli, results_dir):
    result = run_cli("roa", "--controller", "lqr", "--samples", "100", "--set", "simulation.control_period_s=1e-3",
                     "--out", "held")
    assert result.exit_code == 0, result.output
    assert "no region" in result.output and "spectral radius" in result.output
    rows = list(csv.DictReader((results_dir / "held" / "roa.csv").open()))
    assert len(rows) == 1 and rows[0]["controller"] == "lqr"
    assert float(rows[0]["rho_star"]) == 0.0 and rows[0]["region"].startswith("none: x_e is unstable")
    assert float(rows[0]["spectral_radius"]) > 1
    assert (results_dir / "held" / "roa_overlay.png").is_file()


def test_the_command_writes_its_tables_and_figures(run_cli, results_dir):
    result = run_cli("roa", "--controller", "sosmc", "--samples", "2000", "--check-states", "20", "--spec",
                     str(_small_spec(results_dir.parent)), "--out", "small")
    assert result.exit_code == 0, result.output
    folder = results_dir / "small"
    for name in ("roa.csv", "roa_P.csv", "roa_map.csv", "roa_overlay.png", "roa_share.png", "summary.json"):
        assert (folder / name).is_file(), name
    row = next(csv.DictReader((folder / "roa.csv").open()))
    assert float(row["rho_star"]) > 0 and int(row["samples"]) == 2000 and int(row["check_states"]) == 20
    assert int(row["check_successes"]) == 20 and int(row["map_failures_in_slice"]) == 0
    P = list(csv.DictReader((folder / "roa_P.csv").open()))
    assert len(P) == 64 and {r["controller"] for r in P} == {"sosmc"}


def _small_spec(folder):
    path = folder / "roa_small.yaml"
    path.write_text("duration_s: 0.3\nbasin: {points_per_axis: 5}\n")
    return path


@pytest.mark.parametrize("value", ["0", "-3", "100000000000"])
def test_samples_out_of_range_are_refused_in_one_line(run_cli, value):
    result = run_cli("roa", "--samples", value)
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --samples must be a whole number from 1 to")


def test_quantised_encoders_are_refused_in_one_line_with_the_reason(run_cli):
    result = run_cli("roa", "--set", "sensors.counts_per_rev=4096")
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "error: sensors.counts_per_rev = 4096: with quantised encoders the loop settles into a limit cycle or a "
        "neighbourhood of x_e, not at x_e, so no Lyapunov function of x_e exists; the region is computed with exact "
        "encoders (sensors.counts_per_rev = null)"]


def test_an_unknown_controller_is_refused_in_one_line(run_cli):
    result = run_cli("roa", "--controller", "pid")
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1
    assert result.output.startswith("error: --controller pid: unknown controller 'pid' (one of lqr, lqg, sosmc, none;")
    none = run_cli("roa", "--controller", "none")
    assert none.exit_code == 2 and none.output.startswith("error: --controller none: choose a feedback law (lqr, lqg, sosmc)")


def test_the_report_stage_shows_both_figures_and_is_reused(tmp_path, default_config):
    from spatialpend_cli.output import RunFolder
    from spatialpend_cli.report import report_stages, run_report

    stage = next(s for s in report_stages() if s.name == "roa")
    cfg = load_config(DEFAULT_CONFIG, ["simulation.duration_s=0.3"])
    folder = RunFolder.create(tmp_path, "report", command="report")
    first = run_report(cfg, folder, quick=True, stages=[stage])
    assert [r.status for r in first.records] == ["ran"], first.records
    for name in ("certified_roa.csv", "certified_roa_P.csv", "certified_roa_map.csv", "certified_roa_overlay.png",
                 "certified_roa_share.png"):
        assert folder.has(name), name
    page = folder.file("report.md").read_text()
    assert "certified_roa_overlay.png" in page and "certified_roa_share.png" in page and "rho* =" in page
    second = run_report(cfg, folder, quick=True, stages=[stage])
    assert [r.status for r in second.records] == ["reused"]


RIG = ["--config", str(DEFAULT_CONFIG.parent / "rig.yaml"), "--set", "sensors.counts_per_rev=null", "--set", "sensors.s5_resolution_um=null"]


def test_the_delayed_lagged_rig_with_filtered_rates_gets_a_region_checked_by_simulation(run_cli, results_dir):
    """configs/rig.yaml with exact encoders and without its Coulomb friction: the delay-aware LQR and the discrete
    LQG on the loop with the commands in flight, the filter's memory and the lag's output in the state."""
    result = run_cli("roa", "--controller", "lqr", "--controller", "lqg", "--samples", "2000", "--check-states", "100",
                     "--spec", str(_small_spec(results_dir.parent)), *RIG, "--set", "plant.friction.s5_coulomb_N=0",
                     "--set", "plant.friction.theta2_coulomb_Nm=0", "--out", "rig")
    assert result.exit_code == 0, result.output
    rows = {r["controller"]: r for r in csv.DictReader((results_dir / "rig" / "roa.csv").open())}
    for name, dimension in (("lqr", 22), ("lqg", 30)):
        row = rows[name]
        assert row["rig"] == "delay 1 period, rates filtered at 100 Hz, lag 2 ms"
        assert row["region"] == "certified" and float(row["rho_star"]) > 0 and int(row["state_dimension"]) == dimension
        assert int(row["check_successes"]) == 100 and int(row["map_failures_in_slice"]) == 0
    P = list(csv.DictReader((results_dir / "rig" / "roa_P.csv").open()))
    assert {r["row"] for r in P} >= {"tau2_command_k-1", "alpha_dot_filtered_k-1", "f5_effort", "alpha_hat"}


def test_the_rigs_steep_coulomb_friction_leaves_x_e_unstable_and_no_region(run_cli, results_dir):
    """rig.yaml's Coulomb friction, smoothed over 1 mm/s, is a steep damping of the slider at rest (0.2 N / 1 mm/s):
    the loops' linearisation at x_e is unstable, so there is no Lyapunov function (the runs settle near x_e)."""
    result = run_cli("roa", "--controller", "sosmc", "--samples", "100", "--spec", str(_small_spec(results_dir.parent)),
                     *RIG, "--out", "coulomb")
    assert result.exit_code == 0, result.output
    assert "sosmc: no region: x_e is unstable on the loop sampled at 1 ms, rig delay 1 period" in result.output
    row = next(csv.DictReader((results_dir / "coulomb" / "roa.csv").open()))
    assert float(row["rho_star"]) == 0.0 and float(row["spectral_radius"]) > 1


NUMPY_ONLY = '''from spatialpend_cli.control.lqg import LQR


class NumpyLQR(LQR):
    """The LQR with its numpy law alone (no compiled form)."""

    name = "numpy_lqr"

    def output(self, t, y, x, internal):
        return super().output(t, y, x, internal)
'''


def test_a_controller_without_a_compiled_form_runs_on_numpy_on_any_rig(tmp_path, monkeypatch):
    """The numpy engine starts from and gives back the whole loop state too: its loop on the ideal rig and on a
    delayed, filtered one is its compiled twin's."""
    from spatialpend_cli import control

    monkeypatch.chdir(tmp_path)
    (tmp_path / "numpy_lqr.py").write_text(NUMPY_ONLY)
    monkeypatch.setattr(control.registry, "_aliases", dict(control.registry._aliases))   # the registry as it was after:
    monkeypatch.setitem(control.CONTROLLERS, "numpy_lqr", None)                          # the name registered below
    del control.CONTROLLERS["numpy_lqr"]                                                 # is taken off again
    for overrides in ([], ["sensors.delay_samples=1", "lqr.design=delay_aware", "sensors.velocity_source=filtered"]):
        cfg = load_config(DEFAULT_CONFIG, overrides)
        numpy_loop, loop = roa_loop.sampled_loop("numpy_lqr.py:NumpyLQR", cfg), roa_loop.sampled_loop("lqr", cfg)
        assert not numpy_loop.compiled and loop.compiled and numpy_loop.dimension == loop.dimension
        xi = np.random.default_rng(4).standard_normal((30, loop.dimension)) * 1e-3
        np.testing.assert_allclose(numpy_loop.step(xi), loop.step(xi), rtol=0, atol=1e-10)