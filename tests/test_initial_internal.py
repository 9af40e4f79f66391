"""The initial-internal override of both engines' simulate_batch: a run can start from any internal state."""
import numpy as np
import pytest

from spatialpend_cli import engine, rig, simulate
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control import build_controller

FAST = ["simulation.duration_s=0.1", "simulation.dt_s=5e-4", "simulation.control_period_s=5e-4"]


@pytest.mark.parametrize("design", ["continuous", "discrete"])
def test_both_engines_start_an_lqg_from_the_estimate_they_are_given(design):
    configs = [load_config(DEFAULT_CONFIG, [*FAST, "simulation.controller=lqg", f"kalman.design={design}",
                                            f"disturbance.alpha0_deg={a}"]) for a in (2.0, -3.0)]
    cfg = configs[0]
    controller = build_controller("lqg", cfg)
    settings = simulate.settings_from_config(cfg)
    dist = simulate.disturbances_from_configs(configs, np.asarray(cfg.equilibrium_q()))
    z0 = np.zeros((2, controller.n_internal))
    z0[:, 6] = [0.3, -0.2]                          # the filter believes alpha is moving: it is not
    reference = simulate.simulate_batch(controller, cfg.plant_params(), settings, dist, initial_internal=z0)
    compiled = engine.simulate_batch(controller, cfg.plant_params(), settings, dist, simulate.NoiseStreams(dist),
                                     initial_internal=z0)
    np.testing.assert_allclose(reference.x_hat[:, 0] - controller.x_eq, z0, atol=1e-15)
    np.testing.assert_allclose(compiled["x"], reference.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(compiled["x_hat"], reference.x_hat, rtol=0, atol=1e-10)
    default = simulate.simulate_batch(controller, cfg.plant_params(), settings, dist)
    assert np.max(np.abs(default.x - reference.x)[np.isfinite(reference.x)]) > 1e-4   # the override changed the runs


RIG = ["sensors.delay_samples=2", "sensors.velocity_source=filtered", "actuators.time_constant_s=2e-3",
       "actuators.tau2_rate_max_Nm_s=200", "actuators.f5_rate_max_N_s=2000", "simulation.control_period_s=1e-3",
       "lqr.design=delay_aware"]


@pytest.mark.parametrize("name", ["lqr", "sosmc"])
def test_both_engines_start_inside_the_rig_loop_they_are_given(name):
    """initial_rig: the last measurement and filtered rate, the commands in flight, the last applied command and
    the lag's output at t = 0; the numpy engine and the compiled one run the same loop from it, and read back
    (Stepper.rig_state) the memory they were given before the first instant."""
    configs = [load_config(DEFAULT_CONFIG, [*FAST[:2], *RIG, f"simulation.controller={name}",
                                            f"disturbance.alpha0_deg={a}"]) for a in (1.0, -2.0)]
    cfg = configs[0]
    controller = build_controller(name, cfg)
    settings = simulate.settings_from_config(cfg)
    dist = simulate.disturbances_from_configs(configs, np.asarray(cfg.equilibrium_q()))
    memory = rig.initial_rig_state(dist.x0[:, :4], 2)
    memory.y_previous[:, 2] -= [1e-3, -2e-3]       # alpha was moving: the filtered rate will say so
    memory.rate[:, 2] = [0.5, -0.4]
    memory.held[:] = [[[0.01, -0.2], [0.02, 0.1]], [[-0.03, 0.3], [0.0, -0.1]]]   # c_-2, c_-1 still to come
    memory.applied[:] = [[0.05, 0.5], [-0.02, -0.4]]
    memory.effort[:] = [[0.04, 0.2], [-0.01, -0.3]]
    reference = simulate.simulate_batch(controller, cfg.plant_params(), settings, dist, initial_rig=memory)
    stepper = engine.start(controller, cfg.plant_params(), settings, dist, simulate.NoiseStreams(dist),
                           initial_rig=memory)
    given = stepper.rig_state()
    for field in ("y_previous", "rate", "held", "applied", "effort"):
        np.testing.assert_array_equal(getattr(given, field), getattr(memory, field), err_msg=field)
    compiled = stepper.advance().result()
    np.testing.assert_allclose(compiled["x"], reference.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(compiled["u"], reference.u, rtol=0, atol=1e-10)
    np.testing.assert_allclose(reference.u[:, 0], memory.held[:, 0], rtol=0, atol=1e-12)   # c_-2 applied at t_0
    default = simulate.simulate_batch(controller, cfg.plant_params(), settings, dist)
    assert np.max(np.abs(default.x - reference.x)[np.isfinite(reference.x)]) > 1e-4   # the override changed the runs
