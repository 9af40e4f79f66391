"""The linear model at x_e against the paper's published A, B (section 3.2) and the calibration."""

from __future__ import annotations

import numpy as np
import pytest
from test_dynamics import LOADED, TABLE_1

from spatialpend_cli.model import linearize as lz
from spatialpend_cli.model.dynamics import STATE_NAMES, linearize


@pytest.fixture(scope="module")
def ours():
    return lz.linear_model(TABLE_1)


def test_paper_matrices_are_self_consistent():
    """NOTES item 1: B's actuated rows are symmetric (columns of a symmetric M^-1), one m g l fits all of A."""
    assert lz.PAPER_B[4, 1] == lz.PAPER_B[5, 0]
    np.testing.assert_array_equal(lz.PAPER_A[:4], np.hstack([np.zeros((4, 4)), np.eye(4)]))
    assert lz.gravity_stiffness_from_matrices(lz.PAPER_A, lz.PAPER_B) == pytest.approx(0.162, abs=1e-3)


def test_ours_has_papers_structure_but_not_its_magnitudes(ours):
    assert lz.signs_agree(ours.A, ours.B)
    assert lz.structural_zeros_agree(ours.A, ours.B)
    rel = np.abs([row["relative_difference"] for row in lz.comparison_rows(ours.A, ours.B)])
    assert len(rel) == 16
    assert 0.03 < rel.min() and rel.max() < 0.54       # NOTES item 1: 3-53 %
    assert lz.gravity_stiffness_from_matrices(ours.A, ours.B) == pytest.approx(0.057 * 9.81 * 0.2, rel=1e-9)


def test_output_matrices_and_ranks(ours):
    np.testing.assert_array_equal(ours.C, np.hstack([np.eye(4), np.zeros((4, 4))]))
    assert ours.D.shape == (4, 2) and not ours.D.any()
    assert lz.controllability_rank(ours.A, ours.B) == 8
    assert lz.observability_rank(ours.A, ours.C) == 8


def test_eigenvalues_are_the_gravity_modes(ours):
    """A = [[0, I], [K, 0]] has eigenvalues +-sqrt(eig K), K = M^-1 m g l on the pendulum columns."""
    eig = np.sort_complex(np.linalg.eigvals(ours.A))
    K = ours.A[4:, :4]
    modes = np.sqrt(np.linalg.eigvals(K).astype(complex))
    expected = np.sort_complex(np.concatenate([modes, -modes]))
    np.testing.assert_allclose(eig, expected, atol=1e-9)
    assert np.sum(np.abs(eig) < 1e-9) == 4 and np.sum(eig.real > 1) == 2


def test_calibration_reproduces_the_published_matrices():
    result = lz.calibrate(TABLE_1)
    assert result.success
    rel = np.abs([row["relative_difference"] for row in result.rows])
    assert rel.max() < 0.02 and result.rms_relative < 0.01    # at the level of the paper's rounding
    assert result.initial == {"pendulum_mass": 0.057, "pendulum_com_distance": 0.2, "pivot_mass": 0.0}
    m, l = result.fitted["pendulum_mass"], result.fitted["pendulum_com_distance"]
    paper_stiffness = lz.gravity_stiffness_from_matrices(lz.PAPER_A, lz.PAPER_B)
    assert m * TABLE_1.gravity * l == pytest.approx(paper_stiffness, rel=0.01)
    assert result.fitted["pivot_mass"] > 0
    assert TABLE_1.pivot_mass == 0.0                               # the default model is untouched
    assert result.params.m2 == TABLE_1.m2 and result.params.pendulum_inertia == TABLE_1.pendulum_inertia


def test_calibration_recovers_known_parameters():
    """Fit to matrices made by the model itself with known effective parameters, from Table 1."""
    A, B = linearize(LOADED)
    result = lz.calibrate(TABLE_1, target_A=A, target_B=B)
    for name in lz.DEFAULT_FIT:
        assert result.fitted[name] == pytest.approx(getattr(LOADED, name), rel=1e-6)
    assert result.rms_relative < 1e-9


def test_calibration_with_inertias_and_bad_names():
    result = lz.calibrate(TABLE_1, fit=(*lz.DEFAULT_FIT, "Ipx", "Ipy"))
    assert set(result.fitted) == {*lz.DEFAULT_FIT, "Ipx", "Ipy"}
    assert result.params.pendulum_inertia[2] == TABLE_1.pendulum_inertia[2]
    with pytest.raises(ValueError, match="cannot fit"):
        lz.calibrate(TABLE_1, fit=("pendulum_colour",))


# ---------------------------------------------------------------------------------------------
# CLI: `spatialpend linearize`, `spatialpend calibrate`, and the committed calibrated config


def test_cli_linearize_writes_matrices_and_prints_the_comparison(run_cli, results_dir, ours):
    import pandas as pd

    result = run_cli("linearize", "--out", "lin")
    assert result.exit_code == 0, result.output
    assert "controllability rank 8/8, observability rank 8/8" in result.output
    assert "B[theta2_dot, tau2]" in result.output and "202.8" in result.output
    folder = results_dir / "lin"
    A = pd.read_csv(folder / "A.csv", index_col="row")
    np.testing.assert_allclose(A.to_numpy(), ours.A, rtol=1e-12)
    assert list(A.columns) == list(STATE_NAMES)
    for name in ("B", "C", "D", "comparison"):
        assert (folder / f"{name}.csv").exists()
    assert len(pd.read_csv(folder / "comparison.csv")) == 16


def test_cli_calibrate_writes_a_config_that_differs_only_in_the_fitted_keys(run_cli, results_dir, tmp_path):
    from spatialpend_cli.config import DEFAULT_CONFIG, load_config

    target = tmp_path / "calibrated.yaml"
    result = run_cli("calibrate", "--out", "cal", "--write-config", str(target))
    assert result.exit_code == 0, result.output
    assert "rms relative residual" in result.output and (results_dir / "cal" / "residuals.csv").exists()
    calibrated, default = load_config(target), load_config(DEFAULT_CONFIG)
    fitted_keys = {"pendulum_mass_kg", "pendulum_com_distance_mm", "pivot_mass_kg"}
    a, b = calibrated.model_dump(), default.model_dump()
    assert {k for k in a["plant"] if a["plant"][k] != b["plant"][k]} == fitted_keys
    a.pop("plant"), b.pop("plant")
    assert a == b
    expected = lz.calibrate(default.plant_params())
    assert calibrated.plant_params() == expected.params


def test_cli_calibrate_keeps_an_edited_config_unless_forced(run_cli, tmp_path):
    target = tmp_path / "calibrated.yaml"
    target.write_text("# my own edits\n")
    result = run_cli("calibrate", "--out", "cal", "--write-config", str(target))
    assert result.exit_code == 2 and "--force" in result.stderr
    assert target.read_text() == "# my own edits\n"
    result = run_cli("calibrate", "--out", "cal2", "--write-config", str(target), "--force")
    assert result.exit_code == 0 and "extends:" in target.read_text()


def test_cli_calibrate_rejects_unknown_parameter(run_cli, tmp_path):
    result = run_cli("calibrate", "--fit", "colour", "--write-config", str(tmp_path / "x.yaml"))
    assert result.exit_code == 2 and "--fit colour" in result.output
    assert not (tmp_path / "x.yaml").exists()


def test_committed_calibrated_config_is_current():
    """configs/paper_calibrated.yaml is what `spatialpend calibrate` gives for today's default."""
    from spatialpend_cli.config import DEFAULT_CALIBRATED_CONFIG, DEFAULT_CONFIG, load_config

    calibrated = load_config(DEFAULT_CALIBRATED_CONFIG)
    fresh = lz.calibrate(load_config(DEFAULT_CONFIG).plant_params())
    for name, value in fresh.fitted.items():
        assert lz.get_parameter(calibrated.plant_params(), name) == pytest.approx(value, rel=1e-6)
    A, B = linearize(calibrated.plant_params())
    assert np.max(np.abs(lz.relative_differences(A, B))) < 0.02


def test_every_fittable_parameter_has_a_config_key():
    from spatialpend_cli.config import PLANT_FIT_KEYS

    assert set(PLANT_FIT_KEYS) == set(lz.fittable_names())
