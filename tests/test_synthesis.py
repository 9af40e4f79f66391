"""GA link synthesis of section 2.2: the fitness of eq 5 and the seeded binary GA."""

import numpy as np
import pytest

from spatialpend_cli.model.kinematics import (
    LinkLengths,
    input_grid,
    local_condition_index,
    loop_closure,
    pivot_jacobian,
    pivot_position,
)
from spatialpend_cli.model.synthesis import FitnessSpec, GASettings, decode, fitness, fitness_terms, run_ga

PAPER = np.array([0.300, 0.100, 0.350, 0.200])
BOUNDS = ((0.2, 0.4), (0.05, 0.2), (0.2, 0.45), (0.1, 0.3))
SMALL_GRID = input_grid(0.0, 2 * np.pi, np.radians(10.0), -0.3, 0.3, 0.02)  # 36 x 31
SPEC = FitnessSpec(SMALL_GRID, region_x=(0.0, 0.4), region_y=(-0.3, 0.3), weight=1.0, isotropy_unit=1e-3)
SMALL_GA = GASettings(bounds=BOUNDS, population=16, generations=15, elite=2, seed=7)


def _fitness_by_hand(lengths, spec):
    """Eq 5 point by point through the public kinematics functions."""
    links = LinkLengths(*lengths)
    T, eta = 0, 0.0
    for theta2 in spec.grid.theta2:
        for s5 in spec.grid.s5:
            lc = loop_closure(theta2, s5, links, spec.branch)
            if not lc.valid:
                continue
            x, y = pivot_position(theta2, lc.theta3, links)
            T += spec.region_x[0] <= x <= spec.region_x[1] and spec.region_y[0] <= y <= spec.region_y[1]
            eta += float(local_condition_index(pivot_jacobian(theta2, lc.theta3, lc.theta4, links)))
    denominator = abs(lengths[2] / 2 - lengths[1]) / spec.isotropy_unit + 1
    return (T + spec.weight * eta) / denominator, T, eta


@pytest.mark.parametrize("lengths", [PAPER, np.array([0.3, 0.1, 0.35, 0.15]), np.array([0.25, 0.12, 0.24, 0.28])])
def test_fitness_equals_eq5_evaluated_point_by_point(lengths):
    spec = FitnessSpec(input_grid(0.0, 2 * np.pi, np.radians(30.0), -0.3, 0.3, 0.1),
                       region_x=(0.05, 0.3), region_y=(-0.1, 0.2), weight=2.5, isotropy_unit=1e-3)
    terms = fitness_terms(lengths, spec)
    f, T, eta = _fitness_by_hand(lengths, spec)
    assert terms.T == T
    assert terms.eta == pytest.approx(eta, rel=1e-12)
    assert terms.fitness == pytest.approx(f, rel=1e-12)


def test_paper_denominator_in_mm():
    # |350/2 - 100| + 1 = 76 with the default unit (mm)
    terms = fitness_terms(PAPER, SPEC)
    assert terms.fitness == pytest.approx((terms.T + terms.eta) / 76.0)
    assert terms.reachable_fraction == 1.0
    metres = FitnessSpec(SMALL_GRID, SPEC.region_x, SPEC.region_y, isotropy_unit=1.0)
    assert fitness(PAPER, metres) == pytest.approx((terms.T + terms.eta) / 1.075)


def test_batched_evaluation_equals_single_and_ignores_chunking():
    designs = np.random.default_rng(0).uniform([0.2, 0.05, 0.2, 0.1], [0.4, 0.2, 0.45, 0.3], (7, 4))
    batched = fitness_terms(designs, SPEC, max_elements=3000)
    one_by_one = np.array([fitness(d, SPEC) for d in designs])
    np.testing.assert_array_equal(batched.fitness, one_by_one)
    assert batched.fitness.shape == (7,)
    assert fitness_terms(designs.reshape(7, 1, 4), SPEC).fitness.shape == (7, 1)


def test_unreachable_design_scores_zero():
    # L3 + L4 = 0.1 m can never bridge |BD| >= L1 - L2 = 0.2 m
    terms = fitness_terms(np.array([0.3, 0.1, 0.05, 0.05]), SPEC)
    assert terms.fitness == 0.0 and terms.reachable_fraction == 0.0


def test_design_with_joint_space_gaps_scores_lower_than_paper():
    # L4 shortened to 150 mm: |BD| reaches 0.524 m > L3 + L4 = 0.5 m, same denominator as the paper
    gappy = np.array([0.3, 0.1, 0.35, 0.15])
    gap_terms, paper_terms = fitness_terms(gappy, SPEC), fitness_terms(PAPER, SPEC)
    assert 0 < gap_terms.reachable_fraction < 1
    assert gap_terms.fitness < paper_terms.fitness


def test_decode_maps_bits_linearly_onto_bounds():
    zeros = np.zeros(32, dtype=np.uint8)
    ones = np.ones(32, dtype=np.uint8)
    np.testing.assert_allclose(decode(zeros, BOUNDS, 8), [b[0] for b in BOUNDS])
    np.testing.assert_allclose(decode(ones, BOUNDS, 8), [b[1] for b in BOUNDS])
    first_gene_lsb = zeros.copy()
    first_gene_lsb[7] = 1  # most significant bit first: bit 7 is the first gene's lowest
    assert decode(first_gene_lsb, BOUNDS, 8)[0] == pytest.approx(0.2 + 0.2 / 255)


def test_ga_is_reproducible_bit_for_bit_and_reports_progress():
    ticks = []
    first = run_ga(SPEC, SMALL_GA, progress=ticks.append)
    second = run_ga(SPEC, SMALL_GA)
    assert ticks == [1] * SMALL_GA.generations
    np.testing.assert_array_equal(first.history_best, second.history_best)
    np.testing.assert_array_equal(first.history_mean, second.history_mean)
    np.testing.assert_array_equal(first.best_lengths, second.best_lengths)
    other = run_ga(SPEC, GASettings(**{**SMALL_GA.__dict__, "seed": 8}))
    assert not np.array_equal(other.history_mean, first.history_mean)


@pytest.mark.parametrize("isotropy_unit", [1e-3, 1.0])  # the denominator in mm (default) and in m
def test_ga_beats_paper_dimensions_under_same_fitness_and_bounds(isotropy_unit):
    spec = FitnessSpec(SMALL_GRID, SPEC.region_x, SPEC.region_y, SPEC.weight, isotropy_unit)
    result = run_ga(spec, SMALL_GA)
    assert result.best_fitness >= fitness(PAPER, spec)
    assert result.best_fitness == pytest.approx(float(result.best_terms.fitness))
    assert np.all(np.diff(result.history_best) >= 0)  # elitism keeps the best
    assert all(lo <= v <= hi for v, (lo, hi) in zip(result.best_lengths, BOUNDS))
    assert result.history_best.shape == result.history_mean.shape == (SMALL_GA.generations,)


def test_ga_rejects_elite_as_large_as_population():
    with pytest.raises(ValueError):
        run_ga(SPEC, GASettings(bounds=BOUNDS, population=4, elite=4))


# ---------------------------------------------------------------------------------------------
# CLI: `synth` with a small GA on a coarse grid

SMALL_SYNTH = ["--set", "synthesis.population=8", "--set", "synthesis.generations=4",
               "--set", "synthesis.grid_theta2_step_deg=10", "--set", "synthesis.grid_s5_step_mm=20"]


def test_cli_synth_writes_history_figure_and_comparison(run_cli, results_dir):
    import json

    import pandas as pd

    result = run_cli("synth", *SMALL_SYNTH, "--out", "ga")
    assert result.exit_code == 0, result.output
    folder = results_dir / "ga"
    history = pd.read_csv(folder / "ga_convergence.csv")
    assert list(history["generation"]) == [0, 1, 2, 3]
    assert {"best_fitness", "mean_fitness", "best_L1_mm", "best_L4_mm"} <= set(history.columns)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["best"]["fitness"] == pytest.approx(history["best_fitness"].max())
    assert summary["paper_inside_bounds"] is True
    assert summary["paper"]["fitness"] == pytest.approx(
        (summary["paper"]["T"] + summary["paper"]["eta"]) / 76.0)  # |350/2 - 100| + 1 in mm
    assert (folder / "ga_convergence.png").exists()
    assert "best / paper" in result.stdout


def test_cli_synth_rejects_elite_not_below_population(run_cli):
    result = run_cli("synth", "--set", "synthesis.population=2", "--set", "synthesis.elite=2")
    assert result.exit_code == 2 and "elite" in result.stderr
