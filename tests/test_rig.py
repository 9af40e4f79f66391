"""The rig between plant and law (sim/rig.py), friction in the plant, and the rig's config keys."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.model import dynamics
from spatialpend_cli.sim import rig


def test_quantise_rounds_to_the_encoder_quantum_half_to_even_and_leaves_exact_columns_alone():
    quantum = rig.encoder_quantum(4, 1e-6)          # 90 deg on the angles, 1 um on s5
    np.testing.assert_allclose(quantum, [np.pi / 2, 1e-6, np.pi / 2, np.pi / 2])
    y = np.array([[0.3, 2.4e-6, np.pi / 4, -np.pi / 4 - 1e-9]])
    np.testing.assert_allclose(rig.quantise(y, quantum), [[0.0, 2e-6, 0.0, -np.pi / 2]], atol=1e-15)
    exact = rig.encoder_quantum(None, None)
    assert rig.quantise(y, exact) is y
    half_exact = np.array([np.pi / 2, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(rig.quantise(y, half_exact)[0, 1:], y[0, 1:])


def test_quantisation_error_is_at_most_half_a_quantum():
    quantum = rig.encoder_quantum(4096, 1e-6)
    y = np.random.default_rng(0).uniform(-1, 1, (1000, 4)) * [1.0, 0.1, 0.3, 0.3]
    error = np.abs(rig.quantise(y, quantum) - y)
    assert np.all(error <= quantum / 2 + 1e-15)
    assert np.all(error.max(axis=0) > 0.45 * quantum)


def _rig(**changes) -> rig.RigSettings:
    """One run's rig: the ideal one with `changes` (velocity_source by name)."""
    settings = dict(period=1e-3, quantum=np.zeros(4), velocity_source="true", low_pass_coefficient=1.0, delay=0,
                    rate_step_max=np.full(2, np.inf), time_constant=0.0, offset=np.zeros(4)) | changes
    settings["velocity_source"] = rig.VELOCITY_SOURCES.index(settings["velocity_source"])
    return rig.RigSettings(**{key: np.asarray(value)[None] for key, value in settings.items()})


def test_finite_difference_rate_is_zero_at_the_first_instant_then_the_backward_difference():
    settings = _rig(velocity_source="finite_difference")
    positions = np.array([[0.0, 0.0, 0.01, 0.0], [0.0, 0.0, 0.03, 0.0], [0.0, 0.0, 0.06, 0.0]])
    state = rig.initial_memory(positions[:1], 0)
    rates = []
    for q in positions:
        x = np.concatenate([q, np.full(4, 99.0)])[None]        # the true rates must not be seen
        _, x_seen, state = rig.sense(settings, state, x, np.zeros((1, 4)))
        rates.append(x_seen[0, 6])
    np.testing.assert_allclose(rates, [0.0, 20.0, 30.0])


def test_filtered_rate_is_the_sampled_first_order_low_pass_of_the_difference():
    a = rig.low_pass_coefficient(50.0, 1e-3)
    assert a == pytest.approx(1 - np.exp(-2 * np.pi * 50 * 1e-3))
    settings = _rig(velocity_source="filtered", low_pass_coefficient=a)
    state = rig.initial_memory(np.zeros((1, 4)), 0)
    seen = []
    for k in range(6):                                          # a ramp of 1 rad/s on theta2
        x = np.r_[k * 1e-3, 0, 0, 0, 1.0, 0, 0, 0][None]
        _, x_seen, state = rig.sense(settings, state, x, np.zeros((1, 4)))
        seen.append(x_seen[0, 4])
    expected = [0.0] + [1 - (1 - a) ** k for k in range(1, 6)]   # v_0 = 0, then the step response
    np.testing.assert_allclose(seen, expected, rtol=1e-12)


def test_true_rates_and_noisy_quantised_positions_are_what_a_full_state_law_sees():
    settings = _rig(quantum=rig.encoder_quantum(4096, 1e-6))
    x = np.array([[1.0, 0.01, 0.02, -0.03, 0.1, 0.2, 0.3, 0.4]])
    noise = np.array([[1e-3, 0.0, 0.0, 0.0]])
    y, x_seen, _ = rig.sense(settings, rig.initial_memory(np.zeros((1, 4)), 0), x, noise)
    np.testing.assert_array_equal(x_seen[:, :4], y)
    np.testing.assert_array_equal(x_seen[:, 4:], x[:, 4:])
    np.testing.assert_array_equal(y, rig.quantise(x[:, :4] + noise, settings.quantum))


def test_delay_line_applies_each_command_d_instants_late_and_zero_before():
    settings = _rig(delay=2)
    state = rig.initial_memory(np.zeros((1, 4)), 2)
    applied = []
    for k in range(5):
        u, state = rig.actuate(settings, state, np.array([[k + 1.0, -(k + 1.0)]]), np.full(2, np.inf))
        applied.append(u[0].tolist())
    assert applied == [[0, 0], [0, 0], [1, -1], [2, -2], [3, -3]]
    assert state[:, rig.memory_columns(2)["held"]].tolist() == [[4.0, -4.0, 5.0, -5.0]]   # c_k-2, c_k-1 in flight


def test_rate_limit_then_saturation_and_exact_clip_without_a_limit():
    u_max = np.array([0.5, 10.0])
    limited = rig.rate_limit_and_saturate(np.array([[0.45, 0.0]]), np.array([[2.0, -30.0]]), np.array([0.1, 4.0]), u_max)
    np.testing.assert_allclose(limited, [[0.5, -4.0]])               # +0.1 then clipped at 0.5; -4 per period
    command = np.array([[0.1 + 0.2, -0.7]])
    exact = rig.rate_limit_and_saturate(np.array([[0.3, 0.1]]), command, np.full(2, np.inf), u_max)
    np.testing.assert_array_equal(exact, np.clip(command, -u_max, u_max))


def test_actuator_lag_follows_a_step_like_a_first_order_system_in_simulation():
    tau = 2e-3
    cfg = load_config(DEFAULT_CONFIG, ["simulation.controller=lqr", "lqr.design=discrete", "simulation.dt_s=1e-4",
                                       "simulation.control_period_s=1e-3", "simulation.record_interval_s=1e-4",
                                       f"actuators.time_constant_s={tau}", "disturbance.alpha0_deg=1.0",
                                       "simulation.duration_s=0.01"])
    from spatialpend_cli.sim import simulate_configs

    result = simulate_configs([cfg])
    u, effort, t = result.u[0], result.effort[0], result.t
    assert np.all(effort[0] == 0) and np.all(u[0] != 0)
    # within the first control period the command is a step u_0: e = u_0 (1 - exp(-t / tau)), RK4-accurate
    first = t < 1e-3 - 1e-12
    np.testing.assert_allclose(effort[first], u[0] * (1 - np.exp(-t[first] / tau))[:, None], rtol=1e-6, atol=1e-12)


def test_the_recorded_command_is_the_laws_before_the_delay_and_the_saturation():
    """BatchResult.command is what the law commanded at each instant, u what the rig applied of it (steps 4-5):
    c_k-2 under a delay of two periods, clipped to the saturation, on both engines alike."""
    from test_engine import both_engines

    cfg = load_config(DEFAULT_CONFIG, ["simulation.controller=lqr", "lqr.design=discrete", "simulation.dt_s=1e-4",
                                       "simulation.control_period_s=1e-3", "simulation.record_interval_s=1e-3",
                                       "sensors.delay_samples=2", "simulation.tau2_max_Nm=0.1",
                                       "disturbance.alpha0_deg=2", "simulation.duration_s=0.2"])
    for result in both_engines([cfg]):
        command, u = result.command[0], result.u[0]        # a sample at every instant (and the run's end)
        assert np.abs(command[:, 0]).max() > 0.2 and np.abs(command[:, 1]).max() > 3     # the saturation acts
        np.testing.assert_array_equal(u[:2], 0.0)           # nothing reaches the plant before c_0
        np.testing.assert_array_equal(u[2:-1], np.clip(command[:-3], [-0.1, -np.inf], [0.1, np.inf]))


def _decay_with_friction(friction: dynamics.Friction):
    cfg = load_config(DEFAULT_CONFIG)
    params = cfg.plant_params()
    from dataclasses import replace

    params = replace(params, friction=friction)
    x0 = np.r_[cfg.equilibrium_q(), 0.0, 0.0, 0.0, 0.0]
    x0[2], x0[3], x0[4], x0[5] = 0.2, -0.1, 3.0, 0.2       # tilted and moving: every joint has a rate

    def rhs(t, s):
        x = s[:8]
        qdd = dynamics.forward_dynamics(x[:4], x[4:], np.zeros(2), params)
        power = x[4:] @ dynamics.friction_force(x[4:], friction)
        return np.r_[x[4:], qdd, power]

    sol = solve_ivp(rhs, (0, 0.4), np.r_[x0, 0.0], method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)
    t = np.linspace(0, 0.4, 401)
    s = sol.sol(t)
    kinetic, potential = dynamics.energy(s[:4].T, s[4:8].T, params)
    return kinetic + potential, s[8]


def test_friction_only_removes_energy_and_exactly_its_power_integral():
    energy_total, dissipated_work = _decay_with_friction(dynamics.Friction(
        theta2_viscous=1e-3, theta2_coulomb=5e-3, s5_viscous=0.5, s5_coulomb=0.2, pendulum_viscous=1e-4))
    change = energy_total - energy_total[0]
    assert np.all(np.diff(energy_total) <= 1e-12)              # never gains energy
    assert change[-1] < -1e-4                                  # and does lose some
    np.testing.assert_allclose(change, dissipated_work, atol=1e-9)   # dE/dt = q' . F_friction


def test_friction_force_opposes_every_rate():
    friction = dynamics.Friction(theta2_viscous=1e-3, theta2_coulomb=5e-3, s5_viscous=0.5, s5_coulomb=0.2,
                                 pendulum_viscous=1e-4, coulomb_velocity_scale=1e-3)
    qd = np.random.default_rng(1).normal(size=(200, 4))
    force = dynamics.friction_force(qd, friction)
    assert np.all(force * qd <= 0)
    np.testing.assert_allclose(force[:, 0], -(1e-3 * qd[:, 0] + 5e-3 * np.tanh(qd[:, 0] / 1e-3)))
    assert not dynamics.Friction().active and np.all(dynamics.friction_force(qd, dynamics.Friction()) == 0)


def test_rig_config_defaults_are_the_ideal():
    cfg = load_config(DEFAULT_CONFIG)
    settings = rig.rig_from_config(cfg, cfg.simulation.control_period_s)
    assert settings.max_delay == 0 and not settings.quantised and not settings.lagged
    assert rig.VELOCITY_SOURCES[settings.velocity_source[0]] == "true" and np.all(np.isinf(settings.rate_step_max))
    assert not cfg.plant_params().friction.active
    assert cfg.lqr.design == "continuous" and cfg.kalman.design == "continuous"


def test_unquoted_true_velocity_source_means_the_true_rates():
    assert load_config(DEFAULT_CONFIG, ["sensors.velocity_source=true"]).sensors.velocity_source == "true"


@pytest.mark.parametrize("override, key", [
    ("sensors.delay_samples=-1", "sensors.delay_samples"),
    ("sensors.counts_per_rev=0", "sensors.counts_per_rev"),
    ("sensors.s5_resolution_um=0", "sensors.s5_resolution_um"),
    ("actuators.time_constant_s=5e-5", "actuators.time_constant_s"),
    ("sensors.velocity_source=guess", "sensors.velocity_source"),
    ("plant.friction.s5_coulomb_N=-0.1", "plant.friction.s5_coulomb_N"),
])
def test_bad_rig_input_is_one_line_naming_the_key_exit_2(run_cli, override, key):
    result = run_cli("config", "show", "--set", override)
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in result.output


def test_control_period_not_a_multiple_of_dt_is_one_line_exit_2(run_cli):
    result = run_cli("simulate", "--duration", "0.01", "--set", "simulation.control_period_s=2.5e-4")
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "simulation.control_period_s" in lines[0]


def test_simulate_on_the_rig_config_writes_the_quantised_measurement_beside_the_true_angle(run_cli, results_dir):
    import pandas as pd

    from spatialpend_cli.config import RIG_CONFIG

    result = run_cli("simulate", "--config", str(RIG_CONFIG), "--controller", "lqg", "--duration", "0.3",
                     "--alpha0", "2", "--out", "rig")
    assert result.exit_code == 0, result.output
    assert result.output.startswith("lqg: ")
    series = pd.read_csv(results_dir / "rig" / "timeseries.csv")
    columns = list(series.columns)
    assert columns.index("alpha_measured_deg") == columns.index("alpha_deg") + 1
    quantum_deg = 360 / load_config(RIG_CONFIG).sensors.counts_per_rev
    counts = series["alpha_measured_deg"] / quantum_deg
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)          # whole encoder counts
    assert np.all(np.abs(series["alpha_measured_deg"] - series["alpha_deg"]) <= quantum_deg)  # half a count + one period's motion
    assert series["alpha_measured_deg"].nunique() > 3


def test_one_batch_of_different_designs_periods_and_rigs_equals_separate_batches():
    """simulate_groups groups runs by controller and rig settings, so a bisection round is one call."""
    from spatialpend_cli.sim import simulate_configs, simulate_groups

    base = ["simulation.dt_s=5e-4", "simulation.record_interval_s=5e-4", "simulation.duration_s=0.3",
            "disturbance.measurement_noise_angle_deg=0.02", "disturbance.noise_tau2_Nm=0.01"]
    groups = [
        ["simulation.controller=lqr", "lqr.design=discrete", "simulation.control_period_s=1e-3", "sensors.delay_samples=1"],
        ["simulation.controller=lqr", "lqr.design=delay_aware", "simulation.control_period_s=2e-3",
         "sensors.delay_samples=2", "sensors.velocity_source=filtered", "sensors.counts_per_rev=8192"],
        ["simulation.controller=lqg", "lqr.design=discrete", "kalman.design=discrete", "simulation.control_period_s=1e-3",
         "actuators.time_constant_s=2e-3", "actuators.tau2_rate_max_Nm_s=50"],
        ["simulation.controller=sosmc", "simulation.control_period_s=5e-4", "sensors.velocity_source=finite_difference"],
    ]
    runs = [("disturbance.alpha0_deg=2", "disturbance.seed=1"), ("disturbance.impulse_mNm=200", "disturbance.seed=2")]
    configs = [[load_config(DEFAULT_CONFIG, base + g + list(r)) for r in runs] for g in groups]
    together = simulate_groups([c for group in configs for c in group])
    assert list(together.group) == [0, 0, 1, 1, 2, 2, 3, 3]
    for g, group in enumerate(configs):
        alone = simulate_configs(group)
        rows = slice(2 * g, 2 * g + 2)
        assert list(together.status[rows]) == list(alone.status)
        np.testing.assert_allclose(together.x[rows], alone.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(together.u[rows], alone.u, rtol=1e-12, atol=1e-15)
        assert together.designs[g] == alone.design
    assert np.isnan(together.x_hat[0]).all() and np.isfinite(together.x_hat[4, 0]).all()   # only LQG estimates


def test_an_encoder_offset_is_read_by_both_engines_and_the_law_balances_what_it_reads():
    """A stateless sensor effect added where every rig effect lives: its key (config/sections.py and
    configs/default.yaml), its numpy and numba forms (sim/rig.py's measure and measure_run) and this test.
    The encoders read q + offset and both engines agree. Physics: an inverted pendulum rests only upright,
    so the LQR, balancing what it reads, holds alpha and beta at 0 and moves the crank and the slider to
    where its command vanishes, K_r [theta2 + o_theta2 - theta2_e, s5 - s5_e, o_alpha, o_beta, 0, ...] = 0."""
    from test_engine import assert_same_runs, both_engines

    from spatialpend_cli import sim
    from spatialpend_cli.control import build_controller

    offset_deg = np.array([0.5, -0.2, 0.1])
    offset = [f"sensors.encoder_offset_deg=[{', '.join(map(str, offset_deg))}]", "simulation.controller=lqr"]
    cfgs = [load_config(DEFAULT_CONFIG, [*offset, "simulation.duration_s=0.3", "disturbance.alpha0_deg=1.0",
                                         f"disturbance.seed={s}"]) for s in (0, 1)]
    reference, compiled = both_engines(cfgs)
    assert_same_runs(reference, compiled)
    measured = reference.y[0, :-1] - reference.x[0, :-1, :4]        # y of each control instant against the state there
    np.testing.assert_allclose(measured[:, [0, 2, 3]], np.deg2rad(offset_deg) * np.ones((len(measured), 1)), atol=1e-12)
    cfg = load_config(DEFAULT_CONFIG, [*offset, "simulation.duration_s=4.0", "disturbance.alpha0_deg=1.0"])
    end = sim.simulate_configs([cfg]).x[0, -1]
    K, q_e, o = build_controller("lqr", cfg).K_r, np.asarray(cfg.equilibrium_q()), np.deg2rad(offset_deg)
    rest = q_e[:2] + np.linalg.solve(K[:, :2], -K[:, 2:4] @ o[1:]) - [o[0], 0.0]
    assert np.all(np.rad2deg(np.abs(end[2:4])) < 0.01)                                  # upright
    assert np.all(np.abs(end[:2] - rest) < 0.1 * np.abs(q_e[:2] - rest))               # most of the way to rest
