"""The rig sweeps (control_period, delay, quantisation, rig_hold): their pieces, one batched call per
bisection round, and the "On a rig" table the report arranges from their values."""
import math

import pandas as pd
import pytest

from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.sweeps import chunks, control_period, quantisation, rig_hold
from spatialpend_cli.sweeps.chunks import ChunkRunner


def test_candidate_periods_are_whole_steps_on_a_log_scale():
    assert control_period.period_of(math.log10(0.1), 1e-4) == pytest.approx(1e-4)
    assert control_period.period_of(math.log10(0.74), 1e-4) == pytest.approx(7e-4)
    assert control_period.period_of(math.log10(0.01), 1e-4) == pytest.approx(1e-4)     # never below one step


def test_coarsest_tolerated_encoder_needs_every_finer_one_to_succeed():
    rates = pd.Series({256: 0.0, 1024: 1.0, 4096: 0.5, 16384: 1.0, 65536: 1.0})
    assert quantisation.coarsest_tolerated(rates) == 16384
    assert quantisation.coarsest_tolerated(pd.Series({256: 0.0, 65536: 0.5})) is None


def test_every_round_of_a_bisection_is_one_batched_call(monkeypatch):
    from spatialpend_cli.sim import simulate_groups

    calls = []

    def counted(configs, record=True):
        calls.append(sorted({(c.lqr.design, c.sensors.delay_samples, c.simulation.control_period_s) for c in configs}))
        return simulate_groups(configs, record=record)

    monkeypatch.setattr(chunks, "default_batch_function", lambda: counted)
    spec = control_period.ControlPeriodSweepSpec(
        controllers=["lqr"], designs=["continuous", "discrete"], delays_samples=[0], recovery=[{"alpha0_deg": 2.0}],
        period_range_ms=(0.5, 4.0), tolerance_decades=0.3, points_per_round=3, duration_s=1.0,
        config_overrides=[])
    base = load_config(DEFAULT_CONFIG, ["simulation.dt_s=5e-4", "simulation.control_period_s=5e-4"])
    output = control_period.run_control_period(spec, base, ChunkRunner())
    rounds = output.tables["control_period_evaluations"]["round"].nunique()
    assert len(calls) == rounds                      # the low-end check and each round: one call each
    assert max(len(c) for c in calls) > 2            # several designs and periods in one call
    limits = output.tables["control_period_limits"].set_index("design")
    # the discrete design holds beyond the continuous one, whose sampled loop is already unstable at 1 ms
    assert limits.loc["discrete", "limit_period_ms"] > limits.loc["continuous", "limit_period_ms"]
    assert limits.loc["continuous", "linear_radius_at_limit"] < 1


def test_the_rig_table_takes_each_controllers_best_design_and_says_where_it_comes_from():
    values = {"rig.period_ms.lqr.continuous.d0": 0.5, "rig.period_ms.lqr.discrete.d0": 20.0,
              "rig.period_ms.lqr.continuous.d1": None, "rig.period_ms.lqr.delay_aware.d1": 16.0,
              "rig.delay_samples.lqr.discrete": 1.0, "rig.delay_samples.lqr.delay_aware": 40.0,
              "rig.coarsest_counts.lqr.true_rates": 1024.0, "rig.coarsest_counts.lqr.filtered": None,
              "rig.holds.lqr": "unsettled"}
    table = rig_hold.rig_table(values).set_index("controller")
    row = table.loc["LQR"]
    assert row["largest control period, ms (design)"] == "20 (discrete)"
    assert row["with one sample of delay, ms (design)"] == "16 (delay aware)"
    assert row["largest delay at 1 kHz, samples (design)"] == "40 (delay aware)"
    assert row["coarsest encoder, counts/rev (rates)"] == "1024 (true rates)"
    assert row["on configs/rig.yaml for 10 s"] == "unsettled"
    assert table.loc["SOSMC", "largest control period, ms (design)"] == "—"      # no sweep gave a value


def test_rig_hold_runs_on_the_rig_sections_over_the_base_config():
    spec = rig_hold.RigHoldSweepSpec(controllers=["lqg"])
    base = load_config(DEFAULT_CONFIG, ["simulation.dt_s=5e-4", "simulation.control_period_s=5e-4"])
    rig = rig_hold.rig_base(spec, base)
    assert rig.simulation.dt_s == 5e-4                       # the base's step ...
    assert rig.simulation.control_period_s == 1e-3           # ... and the rig's period, encoders, friction
    assert rig.sensors.counts_per_rev == 4096 and rig.plant.friction.s5_coulomb_N > 0
    assert rig.plant.m2_kg == base.plant.m2_kg
