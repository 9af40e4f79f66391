"""The up-front cost model against what the engine takes: its estimates beside the run-steps the
compiled kernel counts (sim.steps_taken) for a single run, the full benchmark and a Monte Carlo of
1000 (the report's: tests/test_report.py); the caps and their one-line refusals."""

from __future__ import annotations

import pytest

from spatialpend_cli import cost, sim, sweeps
from spatialpend_cli.config import DEFAULT_SWEEPS_DIR, with_overrides
from spatialpend_cli.sweeps.benchmark import with_options


def measured_run_steps(run) -> int:
    before = sim.steps_taken()
    run()
    return sim.steps_taken() - before


def test_a_run_that_holds_takes_exactly_the_estimated_steps(default_config):
    cfg = with_overrides(default_config, ["simulation.duration_s=0.3", "disturbance.alpha0_deg=1"], "test")
    steps = measured_run_steps(lambda: sim.simulate_configs([cfg], record=False))
    assert steps == cost.simulate_cost(cfg).run_steps == 3000


def benchmark_ratio(**options) -> float:
    """Estimated over measured run-steps of the shipped benchmark spec with ``options``, on 2 workers."""
    path = DEFAULT_SWEEPS_DIR / "benchmark.yaml"
    spec = with_options(sweeps.load_spec(path), **options)
    base = sweeps.load_base_config(path, spec)
    estimate = cost.sweep_cost(spec, base, workers=2).run_steps
    steps = measured_run_steps(lambda: sweeps.SWEEPS["benchmark"].run(spec, base, sweeps.ChunkRunner(None, workers=2)))
    return estimate / steps


def test_the_full_benchmark_estimate_is_within_a_factor_of_2():
    assert 0.5 <= benchmark_ratio() <= 2.0


def test_a_monte_carlo_of_1000_estimate_is_within_a_factor_of_2():
    assert 0.5 <= benchmark_ratio(monte_carlo_runs=1000, spreads="0.3") <= 2.0


def test_over_the_cap_is_refused_naming_the_driving_key():
    path = DEFAULT_SWEEPS_DIR / "noise.yaml"
    spec = sweeps.load_spec(path)
    spec = type(spec).model_validate({**spec.model_dump(), "seeds_per_value": 10**6})
    estimate = cost.sweep_cost(spec, sweeps.load_base_config(path, spec))
    assert estimate.driver == "seeds_per_value = 1e+06"
    with pytest.raises(cost.CostError, match=r"noise.yaml: seeds_per_value = 1e\+06 asks for 3.6e\+10 run-steps"):
        cost.check(estimate, "noise.yaml")
    cost.check(estimate, "noise.yaml", max_run_steps=1e11)       # the cap is the user's to raise


def test_more_memory_than_the_share_is_refused(monkeypatch):
    monkeypatch.setattr(cost, "memory_limit", lambda: 2.0**30)
    cost.check(cost.Cost(1.0, 0.4 * 2**30, "x = 1"), "here")
    with pytest.raises(cost.CostError, match=r"here: x = 1 would hold 0.6 GiB at once; at most 0.5 GiB \(50%"):
        cost.check(cost.Cost(1.0, 0.6 * 2**30, "x = 1"), "here")


def test_estimates_read_as_times():
    assert cost.duration_text(30) == "30 s" and cost.duration_text(600) == "10 min"
    assert cost.duration_text(3 * 86400) == "3 days" and "years" in cost.duration_text(1e12)
    assert cost.estimate_line(cost.Cost(2.4e7), 2) == "estimate: 2.4e+07 run-steps, about 10 s on 2 CPUs at 1.2e+06 run-steps/s each"


def test_a_sum_of_estimates_takes_the_time_of_its_parts_at_their_engines_speeds():
    kernel, solver = cost.Cost(2.4e6, driver="a"), cost.Cost(1e5, driver="b", rate=5e4)
    both = kernel + solver
    assert both.run_steps == 2.5e6 and both.driver == "a" and both.seconds() == pytest.approx(4.0)
    assert "about 2 s on 2 CPUs at 6.2e+05 run-steps/s each" in cost.estimate_line(both, 2)


def test_synth_prints_its_eq_5_evaluations_only_for_long_work(default_config):
    line = cost.synthesis_estimate_line(default_config)
    assert line.startswith("estimate: 2.78e+08 eq 5 evaluations, about 15 s on 1 CPU")
    short = with_overrides(default_config, ["synthesis.generations=2"], "test")
    assert cost.synthesis_estimate_line(short) is None


def test_the_roa_estimate_names_the_option_that_sized_it(default_config):
    from spatialpend_cli.config import DEFAULT_ROA_SPEC
    from spatialpend_cli.roa.certify import load_roa_spec

    spec = load_roa_spec(DEFAULT_ROA_SPEC, {})
    estimate = cost.roa_cost(default_config, spec, {"check_states": "--check-states 1000"})
    # 3 controllers x (1000 checked states + 31 x 31 map points) x 1 s at 1e-4 s, and the shell samples' periods
    assert 3 * 1961 * 10_000 < estimate.run_steps < 1.01 * 3 * 1961 * 10_000
    assert estimate.driver == "3 controller(s) x --check-states 1000"
    assert cost.roa_cost(default_config, spec).driver == "3 controller(s) x check_states = 1000"


def test_the_validate_sweep_is_estimated_as_validate_is():
    """The sweep kind and `spatialpend validate` run the same checks on both plants: the same time at one speed."""
    from spatialpend_cli.sweeps.validate import _settings

    path = DEFAULT_SWEEPS_DIR / "validate.yaml"
    spec = sweeps.load_spec(path)
    base = sweeps.load_base_config(path, spec)
    assert cost.sweep_cost(spec, base).seconds() == pytest.approx(cost.validation_cost(base, _settings(spec)).seconds())


def test_the_report_hands_out_its_longest_stages_first(default_config):
    from spatialpend_cli.report import STAGES, longest_first

    order = longest_first(STAGES, default_config, quick=False)
    assert sorted(order) == list(range(len(STAGES)))
    seconds = {name: c.seconds() for name, c in cost.stage_costs(default_config, STAGES, False).items()}
    seconds["synth"] = cost.synthesis_seconds(default_config)
    in_order = [seconds.get(STAGES[index].name, 0.0) for index in order]
    assert in_order == sorted(in_order, reverse=True) and in_order[0] == max(seconds.values())
    assert {STAGES[index].name for index in order[-5:]} == {"workspace", "jointspace", "linearize", "calibrated", "lqg"}
