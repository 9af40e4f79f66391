"""Identification from logs: exact recovery from noise-free logs, refusals of bad logs, the excitation."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from spatialpend_cli import sim
from spatialpend_cli.sim import excitation as ex
from spatialpend_cli.config import load_config
from spatialpend_cli.identify import DEFAULT_PARAMETERS, fit as idf, log as il
from spatialpend_cli.model import regressor as rg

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


def test_excitation_command_writes_the_signal(run_cli, results_dir):
    result = run_cli("excitation", "--set", "disturbance.excitation.kind=prbs", "--set",
                     "disturbance.excitation.tau2_Nm=0.05", "--out", "ex")
    assert result.exit_code == 0, result.output
    table = pd.read_csv(results_dir / "ex" / "excitation.csv")
    assert list(table.columns) == list(ex.COLUMNS) and np.abs(table.tau2_Nm).max() == pytest.approx(0.05)
    off = run_cli("excitation")
    assert off.exit_code == 2 and "disturbance.excitation is off" in off.output


def test_the_perturbed_rig_is_recovered():
    """configs/rig_identification.yaml (4096 counts, 1 kHz, one sample of delay, 2 ms lag, PRBS; pendulum mass
    x1.15, its centre of mass x0.9, m4 and m5 x1.1, viscous friction added), a short experiment: every fitted
    parameter within 3 % (friction 10 %), the held-out coordinates within 5 % RMS of their range."""
    cfg = load_config("spatialpend_cli/configs/rig_identification.yaml", ["simulation.duration_s=12"])
    log, _ = _log(cfg)
    names = idf.parameter_names(DEFAULT_PARAMETERS)
    result = idf.identify([log], load_config("spatialpend_cli/configs/rig.yaml").plant_params(), names,
                          idf.IdentifyOptions(refine_s=6.0))
    truth = rg.physical_values(sim.simulated_plant(cfg))
    error = {n: result.fitted[i] / truth[n] - 1 for i, n in enumerate(names)}
    for name, e in error.items():
        assert abs(e) < (0.10 if name in rg.FRICTION_STANDARD else 0.03), error
    assert max(result.heldout_rms_of_range) < 0.05
