"""The initial-internal override of both engines' simulate_batch: a run can start from any internal state."""
import numpy as np
import pytest

from spatialpend_cli import engine, simulate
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
