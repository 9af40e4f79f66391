"""Identification from logs: exact recovery from noise-free logs, refusals of bad logs, the excitation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from spatialpend_cli import sim
from spatialpend_cli.sim import excitation as ex
from spatialpend_cli.config import load_config
from spatialpend_cli.identify import DEFAULT_PARAMETERS, checks, fit as idf, keys, log as il, outputs
from spatialpend_cli.model import regressor as rg

RIG = "spatialpend_cli/configs/rig.yaml"
RIG_IDENTIFICATION = "spatialpend_cli/configs/rig_identification.yaml"
# docs/identify.md's multisine at the shipped experiment's peaks, on a plant off rig.yaml by known factors
MULTISINE_AT_THE_PEAKS = ["disturbance.excitation.kind=multisine", "disturbance.excitation.tau2_Nm=0.03",
                          "disturbance.excitation.f5_N=1.0", "disturbance.excitation.band_hz=[0.2,5.0]",
                          "plant_mismatch.factors={m4: 1.1, m5: 0.92, pendulum_mass: 1.12}",
                          "plant.friction.s5_viscous_Ns_m=0.8"]

MULTISINE = ["disturbance.excitation.kind=multisine", "disturbance.excitation.tau2_Nm=0.1",
             "disturbance.excitation.f5_N=1.0", "disturbance.excitation.band_hz=[0.2,10]"]
# Table 1 under discrete LQR with true rates, ideal sensors, 1 kHz: the applied force is held per logged sample
NOISE_FREE = ["simulation.controller=lqr", "lqr.design=discrete", "simulation.control_period_s=1e-3",
              "simulation.duration_s=4", *MULTISINE]


def _log(cfg, name="log"):
    result = sim.simulate_configs([cfg])
    assert result.status[0] in ("stabilised", "unsettled")
    columns = sim.time_series_columns(result, 0, sim.simulated_plant(cfg), cfg.actuators.time_constant_s)
    return il.check_log(name, columns), columns


@pytest.fixture(scope="module")
def noise_free():
    cfg = load_config("spatialpend_cli/configs/default.yaml", NOISE_FREE)
    return cfg, _log(cfg)


def test_noise_free_logs_of_table_1_return_table_1(noise_free):
    """Every identifiable parameter (pendulum mass and m3 are identifiable only together: m3 is kept) to 1e-6."""
    cfg, (log, _) = noise_free
    params = cfg.plant_params()
    names = ("m4", "m5", "I3z", "I4z", "pendulum_mass", "pendulum_com_distance", "Ipx", "Ipy")
    start = rg.with_physical_values(params, {n: 1.2 * v for n, v in rg.physical_values(params).items() if n in names})
    result = idf.identify([log], start, names,
                          idf.IdentifyOptions(integration_dt=cfg.simulation.dt_s, refine_s=2.0, segment_s=0.2))
    truth = rg.physical_values(params)
    np.testing.assert_allclose(result.fitted, [truth[n] for n in names], rtol=1e-6)
    assert max(result.heldout_rms_of_range) < 1e-6


def test_parameters_only_identifiable_together_are_refused(default_config):
    """m3 and the pendulum mass sit at O_j together: apart only through the pendulum's first and second moments,
    which the mass shares with its centre of mass and inertias; m2 only beside I2z."""
    params = default_config.plant_params()
    idf.structural_check(params, ("m3", "pendulum_mass", "pendulum_com_distance"))      # Ipx, Ipy known: fine
    with pytest.raises(idf.IdentificationError, match="only identifiable in combination"):
        idf.structural_check(params, ("m3", "pendulum_mass", "pendulum_com_distance", "Ipx", "Ipy"))
    with pytest.raises(idf.IdentificationError, match="m2, I2z"):
        idf.structural_check(default_config.plant_params(), ("m2", "I2z"))


def test_a_log_without_excitation_is_refused(default_config):
    """At rest upright only gravity acts: the inertias' regressor columns are zero."""
    n = 3000
    columns = {"t_s": np.arange(n) * 1e-3, "theta2_measured_deg": np.full(n, 90.0), "s5_measured_mm": np.zeros(n),
               "alpha_measured_deg": np.zeros(n), "beta_measured_deg": np.zeros(n), "tau2_applied_Nm": np.zeros(n),
               "f5_applied_N": np.zeros(n)}
    log = il.check_log("rest", columns)
    with pytest.raises(idf.IdentificationError, match="does not excite"):
        idf.identify([log], default_config.plant_params(), ("m4", "Ipx"), idf.IdentifyOptions(refine_s=0))


def _write(path, columns):
    pd.DataFrame(columns).to_csv(path, index=False)
    return path


@pytest.mark.parametrize("damage, message", [
    (lambda c: c.pop("alpha_measured_deg"), "missing column(s) alpha_measured_deg"),
    (lambda c: c["t_s"].__setitem__(40, c["t_s"][39]), "duplicated time"),
    (lambda c: c["t_s"].__setitem__(40, c["t_s"][38]), "non-monotonic time"),
    (lambda c: c["beta_measured_deg"].__setitem__(7, np.nan), "non-finite beta_measured_deg"),
])
def test_bad_logs_are_refused_in_one_line(noise_free, run_cli, tmp_path, damage, message):
    _, (_, columns) = noise_free
    columns = {k: np.array(v, dtype=float) for k, v in columns.items()}
    damage(columns)
    result = run_cli("identify", str(_write(tmp_path / "bad.csv", columns)))
    assert result.exit_code == 2
    assert message in result.output and result.output.count("\n") == 1 and "Traceback" not in result.output


def test_a_ragged_log_is_a_length_mismatch(run_cli, tmp_path):
    path = tmp_path / "ragged.csv"
    path.write_text("t_s,theta2_measured_deg\n0.0,90.0\n0.001,90.0,1.0\n")
    result = run_cli("identify", str(path))
    assert result.exit_code == 2 and "length mismatch" in result.output


def test_lengths_are_not_fitted(run_cli, tmp_path):
    result = run_cli("identify", str(tmp_path / "none.csv"), "--params", "L3_mm")
    assert result.exit_code == 2 and "geometry" in result.output


@pytest.mark.parametrize("kind", ["prbs", "chirp", "multisine"])
def test_excitation_signals_keep_their_peak_band_and_seed(default_config, kind):
    section = default_config.disturbance.excitation.model_copy(
        update={"kind": kind, "tau2_Nm": 0.2, "f5_N": 3.0, "band_hz": (1.0, 20.0), "start_s": 0.5, "seed": 4})
    signal = ex.excitation_signal(section, 1e-3, 4000)
    assert np.all(signal[:500] == 0)
    np.testing.assert_allclose(np.abs(signal[500:]).max(axis=0), [0.2, 3.0], rtol=0.02)
    np.testing.assert_array_equal(signal, ex.excitation_signal(section, 1e-3, 4000))
    spectrum = np.abs(np.fft.rfft(signal[500:, 0]))
    freq = np.fft.rfftfreq(3500, 1e-3)
    in_band = spectrum[(freq >= 0.9) & (freq <= 21.0)] ** 2
    assert in_band.sum() > 0.8 * (spectrum ** 2).sum() if kind != "prbs" else in_band.sum() > 0.5 * (spectrum ** 2).sum()
    with pytest.raises(ValueError, match="Nyquist"):
        ex.excitation_signal(section.model_copy(update={"band_hz": (1.0, 800.0)}), 1e-3, 100)


def test_both_engines_see_the_same_excitation():
    sets = [*NOISE_FREE, "simulation.duration_s=0.3"]
    compiled = sim.simulate_configs([load_config("spatialpend_cli/configs/default.yaml", sets)])
    numpy = sim.simulate_configs([load_config("spatialpend_cli/configs/default.yaml", [*sets, "simulation.engine=numpy"])])
    assert compiled.status[0] == numpy.status[0] != "fell"
    np.testing.assert_allclose(compiled.x, numpy.x, atol=1e-10)
    assert np.abs(compiled.disturbance[0, :, 0]).max() > 0.05


def test_identify_writes_a_config_every_command_reads(noise_free, run_cli, results_dir, tmp_path):
    cfg, (_, columns) = noise_free
    log = _write(tmp_path / "timeseries.csv", columns)
    result = run_cli("identify", str(log), "--params", "pendulum_mass_kg,pendulum_com_distance_mm,m5_kg",
                     "--refine-s", "0.6", "--segment-s", "0.2", "--out", "id")
    assert result.exit_code == 0, result.output
    folder = results_dir / "id"
    identified = load_config(folder / "identified.yaml")
    assert identified.plant.pendulum_mass_kg == pytest.approx(0.057, rel=1e-3)
    table = pd.read_csv(folder / "parameters.csv")
    assert list(table.config_key) == ["plant.pendulum_mass_kg", "plant.pendulum_com_distance_mm", "plant.m5_kg"]
    summary = json.loads((folder / "summary.json").read_text())
    assert set(summary["only_in_combination"]) == {"m2", "m30", "mp"} and (folder / "heldout.png").is_file()
    assert summary["trustworthy"] is True and summary["flags"] == []
    assert run_cli("simulate", "--config", str(folder / "identified.yaml"), "--duration", "0.1", "--out", "run").exit_code == 0


def test_excitation_command_writes_the_signal(run_cli, results_dir):
    result = run_cli("excitation", "--set", "disturbance.excitation.kind=prbs", "--set",
                     "disturbance.excitation.tau2_Nm=0.05", "--out", "ex")
    assert result.exit_code == 0, result.output
    table = pd.read_csv(results_dir / "ex" / "excitation.csv")
    assert list(table.columns) == list(ex.COLUMNS) and np.abs(table.tau2_Nm).max() == pytest.approx(0.05)
    off = run_cli("excitation")
    assert off.exit_code == 2 and "disturbance.excitation is off" in off.output


# the experiment as shipped, and two seeds its standard errors' clusters were never chosen on (0 to 7 were; on
# seed 9 the rig falls at 3.2 s, the PRBS tilting beta 30 deg)
SHIPPED_SEEDS = (None, 8, 10)
INERTIAL = "m4_kg,m5_kg,pendulum_mass_kg,pendulum_com_distance_mm"   # the flags' tests fit these alone: faster


def _rig_log(config: str, sets=(), seed: int | None = None, duration: float = 12.0):
    """A log of a rig experiment (its noise and excitation seeded alike, or as the config has them: None), its
    columns, the plant's truth."""
    seeds = [] if seed is None else [f"disturbance.seed={seed}", f"disturbance.excitation.seed={seed}"]
    cfg = load_config(config, [*sets, f"simulation.duration_s={duration}", *seeds])
    log, columns = _log(cfg)
    return log, columns, rg.physical_values(sim.simulated_plant(cfg))


@pytest.fixture(scope="module")
def shipped_fits():
    """configs/rig_identification.yaml (4096 counts, 1 kHz, one sample of delay, 2 ms lag, PRBS; pendulum mass
    x1.15, its centre of mass x0.9, m4 and m5 x1.1, viscous friction added), short (12 s of log, output error
    on 6 s of it), over seeds of its noise and excitation: (result, truth) each."""
    names = keys.parameter_names(DEFAULT_PARAMETERS)
    base = load_config(RIG).plant_params()
    fits = []
    for seed in SHIPPED_SEEDS:
        log, _, truth = _rig_log(RIG_IDENTIFICATION, seed=seed)
        fits.append((idf.identify([log], base, names, idf.IdentifyOptions(refine_s=6.0)), truth))
    return fits


def test_the_perturbed_rig_is_recovered(shipped_fits):
    """As shipped: every fitted parameter within 3 % (friction 10 %), the held-out coordinates within 5 % RMS of
    their range. (Not a promise for every seed: on seed 8 the centre of mass is 5.4 % off, 2.5 standard errors.)"""
    result, truth = shipped_fits[0]
    error = {n: result.fitted[i] / truth[n] - 1 for i, n in enumerate(result.names)}
    for name, e in error.items():
        assert abs(e) < (0.10 if name in rg.FRICTION_STANDARD else 0.03), error
    assert max(result.heldout_rms_of_range) < 0.05


def test_the_standard_errors_cover_the_truth_at_their_stated_rate(shipped_fits):
    """Over the seeds, no fit flagged and every parameter within about two of its (cluster-robust) standard errors
    of the truth: none beyond 3, at least 80 % within 2 and, as for an honest standard error (68 %), between
    45 % and 95 % within 1 (the independent-sample ones put 3 of 7 beyond 2 on seed 2 of a 20 s log, at 2.5 to
    3). Measured over seeds 0 to 7: 71 % within 1, 98 % within 2, none beyond 2.04 (fit.CLUSTER_SAMPLES)."""
    z = []
    for result, truth in shipped_fits:
        assert result.flags == [] and result.converged, result.flags
        z += [(f - truth[n]) / se for n, f, se in zip(result.names, result.fitted, result.standard_error)]
    z = np.abs(z)
    assert z.max() < 3 and np.mean(z < 2) >= 0.8 and 0.45 <= np.mean(z < 1) <= 0.95, np.round(z, 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_multisine_at_the_shipped_peaks_is_flagged_as_too_little_excitation(seed):
    """Its pendulum moves 2-3 encoder steps RMS: fitted, its pendulum mass and centre of mass came out 5-20 %
    off (up to 4 of their standard errors, consistently high); identify flags it (checks.excitation_flags)."""
    log, _, _ = _rig_log(RIG, MULTISINE_AT_THE_PEAKS, seed=seed)
    flags = checks.excitation_flags([log], checks.encoder_steps([log]))
    assert [f.split(" moved")[0] for f in flags] == ["too little excitation: alpha", "too little excitation: beta"]


def test_a_log_without_excitation_is_flagged_naming_the_excitation(run_cli, results_dir, tmp_path):
    """configs/rig.yaml under LQG with excitation.kind multisine but its amplitudes left at 0: only the rig's
    noise moves it (1.3 and 1.8 encoder steps RMS); the fit was 37 % off on the pendulum mass, exit 0, before.
    Now its first line says so, summary.json too, exit 1; the identified.yaml it writes loads and runs."""
    _, columns, _ = _rig_log(RIG, ["disturbance.excitation.kind=multisine"])
    log = _write(tmp_path / "timeseries.csv", columns)
    result = run_cli("identify", str(log), "--config", RIG, "--refine-s", "1", "--params", INERTIAL, "--out", "id")
    assert result.exit_code == 1, result.output
    assert "warning" not in result.stderr, result.stderr              # no library warning on the way
    first = result.stdout.splitlines()[0]
    assert first.startswith("UNTRUSTWORTHY  too little excitation: alpha moved 1.") and "disturbance.excitation" in first
    summary = json.loads((results_dir / "id" / "summary.json").read_text())
    assert summary["trustworthy"] is False and summary["flags"][0].startswith("too little excitation")
    identified = results_dir / "id" / "identified.yaml"
    assert identified.read_text().startswith("# Plant parameters") and "# UNTRUSTWORTHY: too little" in identified.read_text()
    assert run_cli("simulate", "--config", str(identified), "--duration", "0.1", "--out", "run").exit_code == 0


def test_a_force_logged_in_mN_is_refused_naming_f5_and_its_unit(run_cli, results_dir, tmp_path):
    """The slider force logged in mN (x1000) fitted to m5 = 519 kg, a pendulum mass of 2.8e-9 kg and an
    identified.yaml our loader refuses, exit 0; now refused before any fit, nothing written."""
    _, columns, _ = _rig_log(RIG_IDENTIFICATION)
    columns = {**columns, "f5_applied_N": columns["f5_applied_N"] * 1000}
    refused = run_cli("identify", str(_write(tmp_path / "mN.csv", columns)), "--config", RIG, "--out", "id")
    assert refused.exit_code == 2 and refused.stderr.count("\n") == 1, refused.output
    assert refused.stderr.startswith("error: f5_applied_N: the logged force is 1.09e+03 times the one the --config "
                                     "plant needs") and "mN for N gives 1000" in refused.stderr
    assert not results_dir.exists() or not any(results_dir.iterdir())


@pytest.mark.parametrize("values, expected", [
    ({"m5": 519.0}, "plant.m5_kg = 519 is outside its range [0.001, 100]"),
    ({"pendulum_mass": 2.8e-9}, "plant.pendulum_mass_kg = 2.8e-09 is outside its range [0.001, 100]"),
    ({"pendulum_com_distance": 1.06e8}, "plant.pendulum_com_distance_mm = 1.06e+11 is outside its range [1, 5000]"),
    ({"pendulum_mass": -0.01}, "plant.pendulum_mass_kg = -0.01 is outside"),
    ({"pendulum_com_distance": 2.5}, "plant.pendulum_com_distance_mm = 2.5e+03 is 12.5 times its --config value 200"),
    ({"s5_viscous": 2000.0}, "plant.friction.s5_viscous_Ns_m = 2e+03 is outside its range [0, 1000]"),
])
def test_a_fit_outside_physical_bounds_is_refused_naming_the_parameter(default_config, values, expected):
    """What the mN log gave (m5 519 kg, pendulum mass 2.8e-9 kg, centre of mass 1.06e11 mm), and the like."""
    names = ("m5", "pendulum_mass", "pendulum_com_distance", "s5_viscous")
    start = [rg.physical_values(default_config.plant_params())[n] for n in names]
    fitted = [values.get(n, v) for n, v in zip(names, start)]
    with pytest.raises(idf.IdentificationError, match="likely a unit off in a column") as refusal:
        checks.check_fit_bounds(names, fitted, start)
    assert str(refusal.value).startswith(expected), str(refusal.value)
    checks.check_fit_bounds(names, start, start)                  # the --config values themselves pass


def test_the_limits_docs_identify_md_states_are_the_code_s():
    """Its refusals' and flags' figures (a force more than 5 times off, a mass from 1 g to 100 kg, 5 encoder steps,
    12 segments, the budget of evaluations) and its example of a refused fit, read from where the code keeps them."""
    from spatialpend_cli.config.sections import MASS_KG
    from spatialpend_cli.identify import IdentifyOptions

    options = IdentifyOptions()
    text = " ".join((Path(__file__).resolve().parent.parent / "docs" / "identify.md").read_text().split())
    for stated in [f"a factor beyond {checks.FORCE_SCALE_LIMIT:g} is a unit",
                   f"off by more than {checks.FORCE_SCALE_LIMIT:g} times what the plant needs",
                   f"a mass from {MASS_KG[0] * 1e3:g} g to {MASS_KG[1]:g} kg",
                   f"more than {checks.FIT_FACTOR_LIMIT:g} times its `--config` value",
                   f"at least {checks.MIN_MOTION_COUNTS:g} encoder steps RMS",
                   f"All below {checks.MIN_MOTION_COUNTS:g} are flagged",
                   f"at least {checks.MIN_FITTED_SEGMENTS} segments on quantised logs (`--refine-s "
                   f"{checks.MIN_FITTED_SEGMENTS * options.segment_s:g}` in the default {options.segment_s:g} s segments",
                   f"({2 * options.max_nfev} in all)",
                   checks.fit_bound_problem(["m5"], [519.0], [0.29]) + ": not a plant"]:
        assert stated in text, stated


def test_a_fit_that_does_not_converge_says_so(noise_free):
    """Stopped by its budget (here 2 evaluations, then 2 more): flagged, and summary.json says it."""
    cfg, (log, _) = noise_free
    params = cfg.plant_params()
    names = ("m5", "pendulum_mass", "pendulum_com_distance")
    start = rg.with_physical_values(params, {n: 1.2 * v for n, v in rg.physical_values(params).items() if n in names})
    result = idf.identify([log], start, names, idf.IdentifyOptions(integration_dt=cfg.simulation.dt_s, refine_s=0.6,
                                                                    segment_s=0.2, max_nfev=2))
    assert not result.converged and result.evaluations == 4
    assert result.flags == [f"the output-error fit did not converge within 4 evaluations ({result.message})"]
    summary = outputs.summary(result, params, ["log"])
    assert summary["trustworthy"] is False and summary["output_error_converged"] is False


def test_a_log_slower_than_the_control_rate_is_flagged():
    """The shipped experiment logged at 500 Hz (each row's force the first of its two control periods'): the
    centre of mass 5-23 % off, exit 0, before; its residuals on theta2 are now 2.7-4 times the quantisation's."""
    log, _, _ = _rig_log(RIG_IDENTIFICATION, ["simulation.record_interval_s=2e-3"])
    result = idf.identify([log], load_config(RIG).plant_params(), keys.parameter_names(INERTIAL),
                          idf.IdentifyOptions(refine_s=3.0))
    assert any(f.startswith("the fitted model leaves residuals") and "on theta2" in f for f in result.flags), \
        result.flags
