"""The sampled loop on the rig (roa/loop.py): its state, the one-period map on both engines, its linearisation."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control.discrete import zero_order_hold
from spatialpend_cli.model import dynamics
from spatialpend_cli.roa import loop as roa_loop

PERIOD = ["simulation.control_period_s=1e-3"]             # 10 RK4 steps of 0.1 ms per period
DELAYED = [*PERIOD, "sensors.delay_samples=1", "lqr.design=delay_aware"]
LAGGED = [*PERIOD, "actuators.time_constant_s=2e-3", "lqr.design=discrete"]
FILTERED = [*PERIOD, "sensors.velocity_source=filtered", "lqr.design=discrete"]
FULL = [*DELAYED, "sensors.velocity_source=filtered", "actuators.time_constant_s=2e-3", "kalman.design=discrete",
        "actuators.tau2_rate_max_Nm_s=200", "actuators.f5_rate_max_N_s=2000"]


def loop_of(name, settings):
    return roa_loop.sampled_loop(name, load_config(DEFAULT_CONFIG, settings))


def linear_parts(loop):
    """(Ad, Bd, K, K_held) of the LQR's zero-order-hold design model at the loop's period."""
    controller = loop.controller
    Ad, Bd = zero_order_hold(controller.A, controller.B, loop.period)
    K_held = np.zeros((2, 0)) if controller.K_held is None else controller.K_held
    return Ad, Bd, controller.K_r, K_held


def test_on_the_ideal_rig_the_loop_state_is_the_plant_and_the_controller_alone():
    for name, internal in (("lqr", 0), ("lqg", 8), ("sosmc", 0)):
        loop = loop_of(name, [])
        assert loop.settings.rig.parts_in_use() == () and loop.dimension == 8 + internal
        assert loop.state_names()[:8] == list(dynamics.STATE_NAMES)
    assert loop_of("lqg", []).state_names()[8:] == [f"{n}_hat" for n in dynamics.STATE_NAMES]


def test_the_rig_memory_in_the_state_is_what_reaches_the_future():
    loop = loop_of("lqr", FULL)
    assert loop.settings.rig.parts_in_use() == ("y_previous", "rate", "held", "applied", "effort")
    assert loop.dimension == 8 + 2 + 4 + 4 + 2 + 2 + 2
    assert loop.state_names()[10:] == [
        "theta2_measured_k-1", "s5_measured_k-1", "alpha_measured_k-1", "beta_measured_k-1", "theta2_dot_filtered_k-1",
        "s5_dot_filtered_k-1", "alpha_dot_filtered_k-1", "beta_dot_filtered_k-1", "tau2_command_k-1", "f5_command_k-1",
        "tau2_applied_k-1", "f5_applied_k-1", "tau2_effort", "f5_effort"]
    xi = np.random.default_rng(0).standard_normal((3, loop.dimension))
    np.testing.assert_allclose(loop.xi_of(loop.state_of_xi(xi)), xi, rtol=0, atol=1e-15)   # x_e added and taken off


@pytest.mark.parametrize("name, settings", [("lqr", FULL), ("lqg", FULL), ("sosmc", FULL), ("lqg", []),
                                            ("sosmc", [*PERIOD, "sensors.velocity_source=finite_difference"])])
def test_x_e_is_a_fixed_point_and_both_engines_give_the_same_period(name, settings):
    loop = loop_of(name, settings)
    zero = np.zeros((1, loop.dimension))
    on_numpy = replace(loop, compiled=False)
    assert loop.compiled and np.abs(loop.step(zero)).max() == 0.0 and np.abs(on_numpy.step(zero)).max() == 0.0
    xi = np.random.default_rng(1).standard_normal((40, loop.dimension)) * 1e-3
    compiled, reference = loop.step(xi), on_numpy.step(xi)
    assert np.isfinite(compiled).all() and np.abs(compiled - xi).max() > 1e-4      # the period moved the states
    np.testing.assert_allclose(compiled, reference, rtol=0, atol=1e-10)


def test_the_state_is_the_whole_loop_state_restarting_every_period_is_one_run():
    """F applied five times from xi (a new run started from each state) is five periods of one compiled run."""
    loop = loop_of("lqg", FULL)
    xi = np.random.default_rng(2).standard_normal((20, loop.dimension)) * 1e-3
    restarted = xi
    for _ in range(5):
        restarted = loop.step(restarted)
    settings = replace(loop.settings, n_steps=5 * loop.settings.control_steps)
    one_run = loop.state_of(loop.start(xi, settings).advance())
    np.testing.assert_allclose(restarted, one_run, rtol=0, atol=1e-12)


def test_the_delayed_loop_linearises_to_the_delay_aware_design_model():
    """xi = [x, z = c_k-1 (the law's), c_k-1 (the rig's)]: u_k = c_k-1, c_k = -K x_k - K_held z_k."""
    loop = loop_of("lqr", DELAYED)
    Ad, Bd, K, K_held = linear_parts(loop)
    zeros = np.zeros
    law = np.hstack([-K, -K_held, zeros((2, 2))])
    J = np.vstack([np.hstack([Ad, zeros((8, 2)), Bd]), law, law])
    np.testing.assert_allclose(loop.jacobian(), J, rtol=0, atol=1e-6)
    linear = np.sort(np.abs(np.linalg.eigvals(loop.controller.sampled_linear_loop())))
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(J)))[2:], linear, atol=1e-9)   # and two at 0


def test_the_lagged_loop_linearises_to_the_zero_order_hold_of_plant_and_lag():
    """xi = [x, e]: d/dt [x; e] = [A B; 0 -I/tau] [x; e] + [0; I/tau] u, u_k = -K x_k held over the period."""
    loop = loop_of("lqr", LAGGED)
    Ad, Bd, K, _ = linear_parts(loop)
    A, B, tau = loop.controller.A, loop.controller.B, 2e-3
    F = np.zeros((12, 12))
    F[:8, :8], F[:8, 8:10], F[8:10, 8:10], F[8:10, 10:] = A, B, -np.eye(2) / tau, np.eye(2) / tau
    Phi = expm(F * loop.period)                # the held input as two constant states
    J = Phi[:10, :10] - Phi[:10, 10:] @ np.hstack([K, np.zeros((2, 2))])
    np.testing.assert_allclose(loop.jacobian(), J, rtol=1e-6, atol=1e-6)     # RK4's error on the lag's entries


def test_the_filtered_rate_loop_linearises_to_the_sampled_filter():
    """xi = [x, y_k-1, v_k-1]: v_k = (1 - a) v_k-1 + (a / T) (q_k - y_k-1), c_k = -K [q_k; v_k]."""
    loop = loop_of("lqr", FILTERED)
    Ad, Bd, K, _ = linear_parts(loop)
    a, T = float(loop.settings.rig.low_pass_coefficient[0]), loop.period
    I4, Z4 = np.eye(4), np.zeros((4, 4))
    position = np.hstack([I4, Z4, Z4, Z4])
    rate = np.hstack([a / T * I4, Z4, -a / T * I4, (1 - a) * I4])
    command = -K[:, :4] @ position - K[:, 4:] @ rate
    J = np.vstack([np.hstack([Ad, np.zeros((8, 8))]) + Bd @ command, position, rate])
    np.testing.assert_allclose(loop.jacobian(), J, rtol=0, atol=1e-5)


def test_quantised_encoders_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="limit cycle or a neighbourhood of x_e"):
        loop_of("lqr", ["sensors.s5_resolution_um=1.0"])
