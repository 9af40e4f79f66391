"""A policy given as weights (control/network.py): its numpy and compiled laws agree, its module is a
controller the registry builds, bad weights are refused in one line naming the part."""
from __future__ import annotations

import numpy as np
import pytest

from spatialpend_cli import config, sim
from spatialpend_cli.control import NetworkPolicy, build_controller, resolve_controller
from spatialpend_cli.control.network import policy_module_text
from spatialpend_cli.model import dynamics

PERIOD = ["simulation.control_period_s=0.001", "lqr.design=discrete", "simulation.dt_s=5e-4",
          "simulation.record_interval_s=0.001", "simulation.duration_s=0.4"]
NOISE = ["disturbance.noise_tau2_Nm=0.02", "disturbance.noise_f5_N=0.05", "disturbance.measurement_noise_angle_deg=0.02",
         "disturbance.measurement_noise_s5_mm=0.02", "sensors.counts_per_rev=4096", "sensors.velocity_source=filtered"]
SATURATION_N = 10.0


def lqr_network(cfg, hidden: int = 16, seed: int = 0) -> NetworkPolicy:
    """A tanh network that is the discrete LQR near x_e (its two first units carry -K (x - x_e) / c in their
    linear range, scaled back by c) with further units of small random weights, behind an observation
    normalisation and an action clip: every part of the law does something."""
    rng = np.random.default_rng(seed)
    K = build_controller("lqr", cfg).K_r
    x_e = dynamics.equilibrium_state(cfg.equilibrium_q())
    std = np.array([0.2, 0.05, 0.05, 0.05, 0.5, 0.2, 0.5, 0.5])
    first = np.vstack([-K * std / SATURATION_N, rng.normal(0.0, 0.3, (hidden - 2, 8))])
    second = np.hstack([SATURATION_N * np.eye(2), rng.normal(0.0, 0.01, (2, hidden - 2))])
    return NetworkPolicy([{"weight": first, "bias": np.r_[0.0, 0.0, rng.normal(0, 0.1, hidden - 2)], "activation": "tanh"},
                          {"weight": second, "bias": np.zeros(2), "activation": "identity"}],
                         observation_mean=x_e, observation_std=std, observation_clip=5.0,
                         action_low=-1.0, action_high=1.0, action_scale=[1.0, SATURATION_N])


def _runs(policy, cfg, tilts):
    configs = [config.with_sections(cfg, {"disturbance": {"alpha0_deg": a, "beta0_deg": b, "seed": i}}, "test")
               for i, (a, b) in enumerate(tilts)]
    plan = sim.Plan.single(policy, sim.simulated_plant(cfg), sim.settings_from_config(cfg),
                           sim.disturbances_from_configs(configs, np.asarray(cfg.equilibrium_q())))
    return [sim.simulate(plan, engine) for engine in ("numpy", "compiled")]


@pytest.mark.parametrize("extra", [pytest.param([], id="ideal"), pytest.param(NOISE, id="noise-encoders-filtered")])
def test_numpy_and_compiled_engines_agree_for_a_network_policy(extra):
    cfg = config.load_config(config.DEFAULT_CONFIG, PERIOD + extra)
    policy = lqr_network(cfg)
    numpy, compiled = _runs(policy, cfg, [(3.0, 3.0), (-2.0, 1.0), (25.0, 0.0)])
    assert set(numpy.status[:2]) <= {"stabilised", "unsettled"}      # held from the scorecard's corner and another
    assert numpy.status[2] == "fell"                     # 25 deg is beyond what the clipped actions recover
    np.testing.assert_array_equal(numpy.status, compiled.status)
    for name in ("x", "u"):
        a, b = getattr(numpy, name), getattr(compiled, name)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        scale = np.nanmax(np.abs(a), axis=(0, 1))
        assert np.nanmax(np.abs(a - b) / np.where(scale > 0, scale, 1.0)) < 1e-10, name
    assert np.nanmax(np.abs(numpy.u[:2])) <= SATURATION_N       # the clip bounds the command at the scale


def test_a_linear_network_is_the_lqr():
    cfg = config.load_config(config.DEFAULT_CONFIG, PERIOD)
    K = build_controller("lqr", cfg).K_r
    x_e = dynamics.equilibrium_state(cfg.equilibrium_q())
    linear = NetworkPolicy([{"weight": -K, "bias": K @ x_e, "activation": "identity"}])
    x = x_e + np.random.default_rng(1).normal(0.0, 0.01, (5, 8))
    np.testing.assert_allclose(linear.output(0.0, x[:, :4], x, np.zeros((5, 0))), -(x - x_e) @ K.T, rtol=1e-12, atol=1e-14)
    lqr_run = sim.simulate_configs([config.with_sections(cfg, {"simulation": {"controller": "lqr"},
                                                               "disturbance": {"alpha0_deg": 2.0}}, "test")])
    _, compiled = _runs(linear, cfg, [(2.0, 0.0)])
    np.testing.assert_allclose(compiled.x, lqr_run.x, rtol=0, atol=1e-12)


def test_the_policy_module_is_a_compiled_controller_the_registry_builds(tmp_path):
    cfg = config.load_config(config.DEFAULT_CONFIG, PERIOD)
    policy = lqr_network(cfg)
    path = tmp_path / "my_policy.py"
    path.write_text(policy_module_text(policy, "MyPolicy", "my_network", "A test policy."))
    spec = resolve_controller(f"{path}:MyPolicy")          # conftest restores the registry after
    built = build_controller(f"{path}:MyPolicy", cfg)
    assert spec.name == "my_network" and spec.compiled
    assert built.to_dict() == policy.to_dict()                  # every weight written exactly
    x = dynamics.equilibrium_state(cfg.equilibrium_q()) + np.random.default_rng(2).normal(0.0, 0.05, (7, 8))
    np.testing.assert_array_equal(built.output(0.0, x[:, :4], x, np.zeros((7, 0))),
                                  policy.output(0.0, x[:, :4], x, np.zeros((7, 0))))


def test_the_cli_simulates_a_policy_module(tmp_path, run_cli):
    cfg = config.load_config(config.DEFAULT_CONFIG, PERIOD)
    path = tmp_path / "cli_policy.py"
    path.write_text(policy_module_text(lqr_network(cfg), "CliPolicy", "cli_network", "A test policy."))
    result = run_cli("simulate", "--controller", f"{path}:CliPolicy", *[a for o in PERIOD for a in ("--set", o)],
                     "--set", "disturbance.alpha0_deg=2")
    assert result.exit_code == 0, result.output
    assert "numpy engine" not in result.output and f"{path}:CliPolicy: stabilised" in result.output


WEIGHT = {"weight": np.zeros((2, 8)), "bias": np.zeros(2), "activation": "identity"}


@pytest.mark.parametrize("layers, options, part", [
    ([], {}, "no layers"),
    ([WEIGHT | {"weight": np.zeros((2, 7))}], {}, "layer 0 weight has shape"),
    ([WEIGHT | {"activation": "sigmoid"}], {}, "layer 0 activation"),
    ([WEIGHT | {"bias": np.zeros(3)}], {}, "layer 0 bias has shape"),
    ([WEIGHT | {"weight": np.full((2, 8), np.nan)}], {}, "layer 0 weight is not finite"),
    ([WEIGHT | {"weight": np.zeros((3, 8)), "bias": np.zeros(3)}], {}, "gives 3 values"),
    ([WEIGHT], {"observation_std": np.zeros(8)}, "observation_std must be > 0"),
    ([WEIGHT], {"observation_mean": np.zeros(4)}, "observation_mean has shape"),
    ([WEIGHT], {"observation_clip": 0.0}, "observation_clip must be > 0"),
    ([WEIGHT], {"action_low": 1.0, "action_high": -1.0}, "action_low must be <= action_high"),
    ([WEIGHT], {"action_scale": [1.0, np.inf]}, "action_scale is not finite"),
])
def test_bad_weights_are_refused_naming_the_part(layers, options, part):
    with pytest.raises(ValueError, match=part) as caught:
        NetworkPolicy(layers, **options)
    assert "\n" not in str(caught.value)
