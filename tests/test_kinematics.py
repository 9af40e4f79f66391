"""Kinematics of the PRRRR mechanism (paper section 2.1): loop closure, pivot, rates, Jacobian, LCI, maps."""

import warnings

import numpy as np
import pytest

from spatialpend_cli.model.kinematics import (
    BRANCH_NEGATIVE,
    BRANCH_POSITIVE,
    NEAR_SINGULAR,
    REACHABLE,
    UNREACHABLE,
    LinkLengths,
    acceleration_terms,
    input_grid,
    joint_space_classes,
    local_condition_index,
    loop_closure,
    pivot_jacobian,
    pivot_position,
    reachable_fraction,
    velocity_coefficients,
    workspace_density,
    workspace_map,
)

PAPER = LinkLengths(0.300, 0.100, 0.350, 0.200)
BRANCHES = [BRANCH_POSITIVE, BRANCH_NEGATIVE]


def _random_inputs(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 2 * np.pi, n), rng.uniform(-0.3, 0.3, n)


def _residual(theta2, s5, lc, links):
    """Eqs (1)-(2) written as C from both sides."""
    r1 = links.L1 + links.L2 * np.cos(theta2) + links.L3 * np.cos(lc.theta3) - links.L4 * np.cos(lc.theta4)
    r2 = links.L2 * np.sin(theta2) + links.L3 * np.sin(lc.theta3) - s5 - links.L4 * np.sin(lc.theta4)
    return np.hypot(r1, r2)


@pytest.mark.parametrize("branch", BRANCHES)
def test_loop_closure_residual_below_1e12_m(branch):
    theta2, s5 = _random_inputs()
    lc = loop_closure(theta2, s5, PAPER, branch)
    assert lc.valid.all()  # the paper's joint space is complete
    assert _residual(theta2, s5, lc, PAPER).max() < 1e-12
    assert np.all(branch * np.sin(lc.theta3 - lc.theta4) > 0)


def test_branch_values_at_equilibrium():
    lc = loop_closure(np.pi / 2, 0.0, PAPER, BRANCH_POSITIVE)
    assert np.degrees(lc.theta3) == pytest.approx(163.97, abs=0.01)
    assert np.degrees(lc.theta4) == pytest.approx(100.48, abs=0.01)
    other = loop_closure(np.pi / 2, 0.0, PAPER, BRANCH_NEGATIVE)
    assert np.sin(other.theta3 - other.theta4) < 0
    # both branches share the same C mirrored about the line BD, so both close the loop
    assert _residual(np.pi / 2, 0.0, other, PAPER) < 1e-12


def test_invalid_branch_is_rejected():
    with pytest.raises(ValueError):
        loop_closure(0.0, 0.0, PAPER, branch=0)


def test_reachable_and_unreachable_hand_checked():
    # theta2 = 0, s5 = 0.6: B = (0.4, 0), D = (0, 0.6), |BD| = 0.721 > L3 + L4 = 0.55
    # theta2 = 0, s5 = 0.3: |BD| = 0.5 < 0.55 and > |L3 - L4| = 0.15
    # theta2 = pi, s5 = 0 with L4 = 0.05: |BD| = 0.2 < |L3 - L4| = 0.3
    lc = loop_closure(np.array([0.0, 0.0, np.pi]), np.array([0.6, 0.3, 0.0]), PAPER)
    assert lc.valid.tolist() == [False, True, True]
    assert np.isnan(lc.theta3[0]) and np.isnan(lc.theta4[0])
    short4 = LinkLengths(0.3, 0.1, 0.35, 0.05)
    assert not loop_closure(np.pi, 0.0, short4).valid
    # just inside / just outside full extension |BD| = L3 + L4 (B = (0.55 -+ eps, 0), D = origin)
    for eps, expected in [(1e-6, True), (-1e-6, False)]:
        links = LinkLengths(0.45 - eps, 0.1, 0.35, 0.2)
        assert bool(loop_closure(0.0, 0.0, links).valid) is expected


def test_unreachable_points_give_no_warnings():
    theta2, s5 = np.meshgrid(np.linspace(0, 2 * np.pi, 50), np.linspace(-2, 2, 50))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lc = loop_closure(theta2, s5, PAPER)
        coeffs = velocity_coefficients(theta2, lc.theta3, lc.theta4, PAPER)
        lci = local_condition_index(pivot_jacobian(theta2, lc.theta3, lc.theta4, PAPER))
    assert 0 < lc.valid.mean() < 1
    assert np.all(np.isnan(lci[~lc.valid]))
    assert all(np.all(np.isnan(c[~lc.valid])) for c in coeffs)


@pytest.mark.parametrize("branch", BRANCHES)
def test_velocity_coefficients_match_central_differences(branch):
    theta2, s5 = _random_inputs(200, seed=1)
    h = 1e-6
    lc = loop_closure(theta2, s5, PAPER, branch)
    a3, b3, a4, b4 = velocity_coefficients(theta2, lc.theta3, lc.theta4, PAPER)
    plus_s, minus_s = loop_closure(theta2, s5 + h, PAPER, branch), loop_closure(theta2, s5 - h, PAPER, branch)
    plus_t, minus_t = loop_closure(theta2 + h, s5, PAPER, branch), loop_closure(theta2 - h, s5, PAPER, branch)
    unwrap = lambda d: np.angle(np.exp(1j * d))  # noqa: E731 - differences across the +-pi cut
    np.testing.assert_allclose(a3, unwrap(plus_s.theta3 - minus_s.theta3) / (2 * h), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(a4, unwrap(plus_s.theta4 - minus_s.theta4) / (2 * h), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b3, unwrap(plus_t.theta3 - minus_t.theta3) / (2 * h), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b4, unwrap(plus_t.theta4 - minus_t.theta4) / (2 * h), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("branch", BRANCHES)
def test_acceleration_terms_match_second_differences(branch):
    """theta3'' = a3 s5'' + b3 theta2'' + c3 along a quadratic input trajectory."""
    rng = np.random.default_rng(2)
    theta2, s5 = _random_inputs(100, seed=3)
    w2, v5, acc2, acc5 = rng.normal(0, 3, 100), rng.normal(0, 0.5, 100), rng.normal(0, 5, 100), rng.normal(0, 1, 100)
    h = 1e-4

    def passive(t):
        lc = loop_closure(theta2 + w2 * t + 0.5 * acc2 * t**2, s5 + v5 * t + 0.5 * acc5 * t**2, PAPER, branch)
        return lc.theta3, lc.theta4

    (t3m, t4m), (t30, t40), (t3p, t4p) = passive(-h), passive(0.0), passive(h)
    unwrap = lambda d: np.angle(np.exp(1j * d))  # noqa: E731
    fd3 = (unwrap(t3p - t30) - unwrap(t30 - t3m)) / h**2
    fd4 = (unwrap(t4p - t40) - unwrap(t40 - t4m)) / h**2
    a3, b3, a4, b4 = velocity_coefficients(theta2, t30, t40, PAPER)
    c3, c4 = acceleration_terms(theta2, t30, t40, w2, v5, PAPER)
    np.testing.assert_allclose(a3 * acc5 + b3 * acc2 + c3, fd3, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(a4 * acc5 + b4 * acc2 + c4, fd4, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("branch", BRANCHES)
def test_pivot_jacobian_matches_central_differences(branch):
    theta2, s5 = _random_inputs(200, seed=4)
    h = 1e-6

    def pivot(t2, s):
        return np.stack(pivot_position(t2, loop_closure(t2, s, PAPER, branch).theta3, PAPER), axis=-1)

    lc = loop_closure(theta2, s5, PAPER, branch)
    J = pivot_jacobian(theta2, lc.theta3, lc.theta4, PAPER)
    assert J.shape == (200, 2, 2)
    fd = np.stack([(pivot(theta2 + h, s5) - pivot(theta2 - h, s5)) / (2 * h),
                   (pivot(theta2, s5 + h) - pivot(theta2, s5 - h)) / (2 * h)], axis=-1)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)
    # NOTES item 7: det J = (L2 L3 / 2) a3 sin(theta3 - theta2)
    a3 = velocity_coefficients(theta2, lc.theta3, lc.theta4, PAPER)[0]
    expected_det = 0.5 * PAPER.L2 * PAPER.L3 * a3 * np.sin(lc.theta3 - theta2)
    np.testing.assert_allclose(np.linalg.det(J), expected_det, rtol=1e-9, atol=1e-14)


def test_lci_matches_inverse_condition_number_and_lies_in_0_1():
    rng = np.random.default_rng(5)
    J = rng.normal(size=(500, 2, 2))
    np.testing.assert_allclose(local_condition_index(J), 1.0 / np.linalg.cond(J, 2), rtol=1e-10)
    assert local_condition_index(np.eye(2)) == pytest.approx(1.0)
    assert local_condition_index(np.array([[1.0, 2.0], [2.0, 4.0]])) == 0.0
    theta2, s5 = _random_inputs(1000, seed=6)
    lc = loop_closure(theta2, s5, PAPER)
    lci = local_condition_index(pivot_jacobian(theta2, lc.theta3, lc.theta4, PAPER))
    assert np.all((lci > 0) & (lci <= 1))


def test_paper_grid_is_complete_and_maps_are_consistent():
    grid = input_grid(0.0, 2 * np.pi, np.radians(1.0), -0.3, 0.3, 0.001)
    assert grid.shape == (360, 601)
    assert grid.s5[0] == -0.3 and grid.s5[-1] == pytest.approx(0.3)
    wmap = workspace_map(grid, PAPER, lci_tol=0.05, loop_sin_tol=0.05)
    assert wmap.x.shape == (360, 601)
    assert reachable_fraction(wmap) == 1.0  # the paper's claim (Figure 4)
    assert np.min(np.abs(wmap.sin34)) == pytest.approx(0.484, abs=1e-3)  # NOTES item 7
    # the pivot Jacobian is singular on curves inside the joint space: the LCI gets close to 0
    assert np.min(wmap.lci) < 1e-3
    # fast path equals the public functions
    i, j = 123, 456
    lc = loop_closure(grid.theta2[i], grid.s5[j], PAPER)
    x, y = pivot_position(grid.theta2[i], lc.theta3, PAPER)
    lci = local_condition_index(pivot_jacobian(grid.theta2[i], lc.theta3, lc.theta4, PAPER))
    assert (wmap.x[i, j], wmap.y[i, j], wmap.lci[i, j]) == pytest.approx((x, y, lci), abs=1e-14)
    classes = joint_space_classes(wmap)
    assert set(np.unique(classes)) <= {REACHABLE, NEAR_SINGULAR}
    assert np.array_equal(classes == NEAR_SINGULAR, wmap.near_singular)
    density = workspace_density(wmap, 0.01)
    assert density.counts.sum() == 360 * 601
    assert np.nanmax(density.mean_lci) <= 1.0


def test_design_with_gaps_is_classified_unreachable():
    grid = input_grid(0.0, 2 * np.pi, np.radians(5.0), -0.3, 0.3, 0.01)
    wmap = workspace_map(grid, LinkLengths(0.3, 0.1, 0.2, 0.15))
    classes = joint_space_classes(wmap)
    assert 0 < reachable_fraction(wmap) < 1
    assert np.array_equal(classes == UNREACHABLE, ~wmap.valid)
    assert np.all(np.isnan(wmap.x[~wmap.valid]))


def test_population_broadcasts_over_link_arrays():
    lengths = np.array([[0.3, 0.1, 0.35, 0.2], [0.25, 0.12, 0.3, 0.22]])[:, :, None]
    links = LinkLengths(*lengths.transpose(1, 0, 2))  # each field (2, 1)
    theta2, s5 = _random_inputs(50, seed=7)
    lc = loop_closure(theta2, s5, links)
    assert lc.theta3.shape == (2, 50)
    single = loop_closure(theta2, s5, LinkLengths(0.25, 0.12, 0.3, 0.22))
    np.testing.assert_array_equal(lc.theta3[1], single.theta3)


def test_input_grid_rejects_bad_ranges():
    with pytest.raises(ValueError):
        input_grid(0.0, 2 * np.pi, 0.0, -0.3, 0.3, 0.001)
    with pytest.raises(ValueError):
        input_grid(0.0, 2 * np.pi, 0.1, 0.3, -0.3, 0.001)


# ---------------------------------------------------------------------------------------------
# CLI: `workspace` and `jointspace` on a coarse grid

COARSE = ["--set", "mechanism.theta2_step_deg=10", "--set", "mechanism.s5_step_mm=20"]


def test_cli_workspace_writes_points_density_figure_and_summary(run_cli, results_dir):
    import json

    import pandas as pd

    result = run_cli("workspace", *COARSE, "--out", "ws")
    assert result.exit_code == 0, result.output
    folder = results_dir / "ws"
    points = pd.read_csv(folder / "points.csv")
    assert list(points.columns) == ["theta2_deg", "s5_mm", "x_mm", "y_mm", "lci", "branch", "valid"]
    assert len(points) == 36 * 31 and points["valid"].all() and set(points["branch"]) == {"positive"}
    density = pd.read_csv(folder / "fig03_workspace.csv")
    assert density["count"].sum() == len(points)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["equilibrium_pivot_mm"] == pytest.approx([131.81, 148.33], abs=0.01)
    assert (folder / "fig03_workspace.png").stat().st_size > 10_000
    assert (folder / "config.yaml").exists()
    again = run_cli("workspace", *COARSE, "--out", "ws")
    assert again.exit_code == 2  # never overwrites a run folder without --force


def test_cli_jointspace_states_completeness(run_cli, results_dir):
    import json

    import pandas as pd

    result = run_cli("jointspace", *COARSE, "--out", "paper")
    assert result.exit_code == 0, result.output
    summary = json.loads((results_dir / "paper" / "summary.json").read_text())
    assert summary["complete"] is True and summary["agrees_with_paper"] is True
    assert summary["reachable_fraction"] == 1.0
    assert "we agree" in result.stdout
    joint = pd.read_csv(results_dir / "paper" / "fig04_jointspace.csv")
    assert set(joint["class"]) <= {"reachable", "near_singular"}
    assert (results_dir / "paper" / "fig04_jointspace.png").exists()

    gappy = run_cli("jointspace", *COARSE, "--set", "mechanism.L4_mm=150", "--out", "gappy")
    assert gappy.exit_code == 0, gappy.output
    summary = json.loads((results_dir / "gappy" / "summary.json").read_text())
    assert summary["complete"] is False and 0 < summary["reachable_fraction"] < 1
    assert summary["agrees_with_paper"] is None  # not the paper's lengths
    assert "unreachable" in set(pd.read_csv(results_dir / "gappy" / "fig04_jointspace.csv")["class"])


def test_cli_rejects_bad_workspace_setting(run_cli):
    result = run_cli("workspace", "--set", "workspace.density_bin_mm=0")
    assert result.exit_code == 2
    assert "workspace.density_bin_mm" in result.stderr and "Traceback" not in result.output


@pytest.mark.parametrize("override, key", [("mechanism.s5_step_mm=700", "s5_step_mm"),
                                            ("synthesis.grid_theta2_step_deg=400", "synthesis.grid_theta2_step_deg")])
def test_cli_rejects_grid_step_wider_than_its_range(run_cli, override, key):
    result = run_cli("jointspace", "--set", override)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "wider than its range" in lines[0]
