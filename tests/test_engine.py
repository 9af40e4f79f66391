"""The compiled engine against the numpy reference: every controller, noise, impulses, tilts, statuses."""
import subprocess
import sys
import warnings

import numpy as np
import pytest

from spatialpend_cli import sim
from spatialpend_cli.config import DEFAULT_CONFIG, RIG_CONFIG, load_config
from spatialpend_cli.control import CONTROLLERS, LQR, build_controller
from spatialpend_cli.control.sosmc import COMBINATIONS
from spatialpend_cli.model import dynamics
from spatialpend_cli.sim import compiled_engine

FAST = ["simulation.dt_s=5e-4", "simulation.control_period_s=5e-4", "simulation.record_interval_s=5e-4"]
DISTURBED = ["disturbance.noise_tau2_Nm=0.05", "disturbance.noise_f5_N=0.05",
             "disturbance.measurement_noise_angle_deg=0.02", "disturbance.measurement_noise_s5_mm=0.02"]


def configs(*overrides, runs=(("alpha", 3.0, 300.0), ("beta", -2.0, 600.0), ("alpha", 0.0, 3000.0))):
    """One config per run: (impulse axis, initial tilt about that axis in deg, impulse in mN m), seed per run."""
    return [load_config(DEFAULT_CONFIG, FAST + DISTURBED + list(overrides) + [
        f"disturbance.impulse_axis={axis}", f"disturbance.{axis}0_deg={tilt}", f"disturbance.impulse_mNm={impulse}",
        f"disturbance.seed={seed}"]) for seed, (axis, tilt, impulse) in enumerate(runs)]


def both_engines(cfgs, record=True, batch_function=sim.simulate_configs):
    """(numpy, compiled) results of the same configs; a controller that falls back to numpy on the compiled
    engine is an error here (it would compare numpy with numpy)."""
    results = []
    for name in ("numpy", "compiled"):
        batch = [c.model_copy(update={"simulation": c.simulation.model_copy(update={"engine": name})}) for c in cfgs]
        with warnings.catch_warnings():
            warnings.filterwarnings("error", category=compiled_engine.EngineNotice, message=".*numpy engine")
            results.append(batch_function(batch, record=record))
    return results


NUMPY_ONLY = ()     # registered controllers without a compiled form (their spec says why)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_registered_controller_has_a_compiled_form_or_is_listed(name):
    spec = CONTROLLERS[name]
    assert spec.compiled == (name not in NUMPY_ONLY)
    assert (spec.numpy_only is not None) == (name in NUMPY_ONLY)


ENDGAME_S, ENDGAME_RTOL = 0.01, 1e-6


def assert_same_runs(reference, compiled, rtol=1e-10):
    """Statuses and end times identical; every recorded series within rtol of its own scale (max
    |value| of that component over the run), NaN where the reference is NaN; the summaries likewise.

    Except the last ENDGAME_S of a run that ended by falling or leaving the workspace (and its
    summaries, whose maxima sit at its end): a blow-up amplifies round-off by orders of magnitude in
    its last milliseconds (the printed-gain SOSMC after 3000 mN m: 1e-15 until 6 ms before the end,
    7e-9 at the end state), so there ENDGAME_RTOL.
    """
    assert list(compiled.status) == list(reference.status)
    np.testing.assert_allclose(compiled.end_time, reference.end_time, rtol=0, atol=1e-12)
    ended = np.isin(reference.status, [sim.FELL, sim.LEFT_WORKSPACE, sim.DIVERGED])
    endgame = ended[:, None] & (reference.t[None, :] > reference.end_time[:, None] - ENDGAME_S) \
        if reference.t is not None else None
    for name in ("x", "u", "disturbance", "x_hat", "y", "effort", "command"):
        ref, got = getattr(reference, name, None), getattr(compiled, name, None)
        if ref is None:
            assert got is None, name
            continue
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref), err_msg=name)
        scale = np.max(np.abs(np.nan_to_num(ref)), axis=1, keepdims=True)     # (runs, 1, components)
        scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1e-300)
        error = np.nan_to_num(np.abs(got - ref) / scale)
        assert np.max(error[~endgame], initial=0.0) <= rtol, name
        assert np.max(error[endgame], initial=0.0) <= ENDGAME_RTOL, name
    for name in ("max_abs_alpha", "max_abs_beta", "settling_time", "rms_tau2", "rms_f5"):   # ended: reached at the end
        for runs, tolerance in ((~ended, rtol), (ended, ENDGAME_RTOL)):
            np.testing.assert_allclose(getattr(compiled, name)[runs], getattr(reference, name)[runs], rtol=tolerance,
                                       atol=0, equal_nan=True, err_msg=name)


@pytest.mark.parametrize("overrides", [
    ["simulation.controller=lqr"],
    ["simulation.controller=lqg"],
    ["simulation.controller=lqg", "kalman.initial_estimate=equilibrium", "disturbance.noise_distribution=gaussian"],
    ["simulation.controller=none"],
    *(["simulation.controller=sosmc", f"sosmc.combination={c}"] for c in COMBINATIONS),
], ids=lambda o: "-".join(v.split("=")[1] for v in o))
def test_engines_agree_with_noise_impulse_and_tilt(overrides):
    reference, compiled = both_engines(configs(*overrides, "simulation.duration_s=0.6"))
    assert_same_runs(reference, compiled)


def test_engines_agree_under_hold_saturation_and_repeated_impulses():
    reference, compiled = both_engines(configs(
        "simulation.controller=lqg", "simulation.dt_s=2.5e-4", "simulation.control_period_s=5e-4",
        "simulation.tau2_max_Nm=0.05", "simulation.f5_max_N=1.0", "disturbance.impulse_repeat_starts_s=[0.35]",
        "simulation.duration_s=0.6", "simulation.record_interval_s=7.5e-4"))
    assert_same_runs(reference, compiled)


@pytest.mark.parametrize("overrides, status", [
    (["simulation.controller=none"], sim.FELL),
    (["simulation.controller=lqr", "mechanism.s5_range_mm=[-2.0, 2.0]"], sim.LEFT_WORKSPACE),
    (["simulation.controller=sosmc", "sosmc.singular_tolerance=0.9"], sim.LEFT_WORKSPACE),
    (["simulation.controller=lqr", "simulation.dt_s=1e-3", "simulation.control_period_s=1e-3",
      "simulation.record_interval_s=1e-3"], None),
])
def test_engines_end_runs_the_same_way(overrides, status):
    reference, compiled = both_engines(configs(*overrides, "simulation.duration_s=1.0"))
    assert_same_runs(reference, compiled)
    if status is not None:
        assert status in reference.status
    else:                                                       # 1 ms hold: the LQR loop blows up
        assert set(reference.status) & {sim.FELL, sim.DIVERGED, sim.LEFT_WORKSPACE}


def test_unrecorded_batches_agree_and_record_nothing():
    reference, compiled = both_engines(configs("simulation.controller=lqg", "simulation.duration_s=0.3"), record=False)
    assert compiled.x is None and compiled.t is None
    assert_same_runs(reference, compiled)


def test_noise_is_handed_over_in_segments_without_changing_a_run(monkeypatch):
    cfgs = configs("simulation.controller=lqg", "simulation.duration_s=0.6")
    whole = sim.simulate_configs(cfgs)
    monkeypatch.setattr(compiled_engine, "SEGMENT_RUN_PERIODS", 1)      # one 256-period noise chunk per kernel call
    pieces = sim.simulate_configs(cfgs)
    np.testing.assert_array_equal(pieces.x, whole.x)
    np.testing.assert_array_equal(pieces.disturbance, whole.disturbance)


def test_a_plant_per_run_equals_separate_runs_on_the_reference():
    cfgs = configs("simulation.controller=lqr", "simulation.duration_s=0.4")
    plants = [cfgs[0].plant_params(), load_config(DEFAULT_CONFIG, ["plant.pendulum_length_mm=600"]).plant_params(),
              load_config(DEFAULT_CONFIG, ["plant.m5_kg=0.5"]).plant_params()]
    base = cfgs[0]
    controller = build_controller("lqr", base)
    settings = sim.settings_from_config(base)
    dist = sim.disturbances_from_configs(cfgs, np.asarray(base.equilibrium_q()))
    batch = sim.simulate(sim.Plan.single(controller, dynamics.per_run_plant(plants), settings, dist), "compiled")
    for i, params in enumerate(plants):
        one = sim.disturbances_from_configs([cfgs[i]], np.asarray(base.equilibrium_q()))
        reference = sim.simulate(sim.Plan.single(controller, params, settings, one), "numpy")
        np.testing.assert_allclose(batch.x[i], reference.x[0], rtol=0, atol=1e-10 * np.nanmax(np.abs(reference.x[0])))
        assert batch.status[i] == reference.status[0]
    assert not np.allclose(batch.x[0], batch.x[1], equal_nan=True)


class TunedLQR(LQR):
    """A controller registered from Python without a compiled form."""

    name = "tuned_lqr"

    def output(self, t, y, x, internal):
        return 0.5 * super().output(t, y, x, internal)


def test_a_controller_without_compiled_form_runs_on_numpy_with_one_warning():
    cfgs = configs("simulation.controller=lqr", "simulation.duration_s=0.1")
    base = cfgs[0]
    plain = LQR.from_config(base)
    controller = TunedLQR(plain.K_r, plain.A, plain.B, base.equilibrium_q())
    settings = sim.settings_from_config(base)
    dist = sim.disturbances_from_configs(cfgs, np.asarray(base.equilibrium_q()))
    plan = sim.Plan.single(controller, base.plant_params(), settings, dist)
    compiled_engine._warned.discard("fallback:TunedLQR")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(2):
            assert compiled_engine.simulate(plan) is None
            assert isinstance(sim.start(plan, "compiled"), sim.NumpyStepper)     # what sim runs it on instead
    notices = [w for w in caught if issubclass(w.category, compiled_engine.EngineNotice)]
    assert len(notices) == 1 and "tuned_lqr" in str(notices[0].message)


def test_simulate_configs_runs_a_controller_without_compiled_form_on_numpy(monkeypatch):
    import dataclasses

    from spatialpend_cli import control

    monkeypatch.setitem(control.CONTROLLERS, "lqr", dataclasses.replace(control.CONTROLLERS["lqr"], cls=TunedLQR))
    cfgs = configs("simulation.controller=lqr", "simulation.duration_s=0.1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", compiled_engine.EngineNotice)
        compiled, reference = (sim.simulate_configs(
            [c.model_copy(update={"simulation": c.simulation.model_copy(update={"engine": e})}) for c in cfgs])
            for e in ("compiled", "numpy"))
    np.testing.assert_array_equal(compiled.x, reference.x)
    assert compiled.design == reference.design


def test_help_does_not_import_the_kernel():
    code = ("import sys\nfrom spatialpend_cli.cli import app\n"
            "try:\n    app(['--help'])\nexcept SystemExit:\n    pass\n"
            "print('numba' in sys.modules, 'spatialpend_cli.sim.kernel' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "False False"


RIG = ["plant.friction.theta2_viscous_Nms=1e-4", "plant.friction.theta2_coulomb_Nm=2e-3",
       "plant.friction.s5_viscous_Ns_m=0.5", "plant.friction.s5_coulomb_N=0.2",
       "plant.friction.pendulum_viscous_Nms=1e-5", "sensors.counts_per_rev=4096", "sensors.s5_resolution_um=1.0",
       "simulation.dt_s=2.5e-4", "simulation.control_period_s=5e-4", "simulation.record_interval_s=5e-4",
       "simulation.tau2_max_Nm=0.5", "simulation.f5_max_N=10.0"]


@pytest.mark.parametrize("overrides", [
    ["simulation.controller=lqr", "lqr.design=delay_aware", "sensors.delay_samples=1",
     "sensors.velocity_source=filtered", "actuators.time_constant_s=2e-3"],
    ["simulation.controller=lqr", "lqr.design=discrete", "sensors.velocity_source=finite_difference",
     "actuators.tau2_rate_max_Nm_s=20", "actuators.f5_rate_max_N_s=400"],
    ["simulation.controller=lqg", "lqr.design=delay_aware", "kalman.design=discrete", "sensors.delay_samples=2",
     "actuators.time_constant_s=1e-3"],
    ["simulation.controller=lqg", "sensors.delay_samples=1", "actuators.tau2_rate_max_Nm_s=20"],
    ["simulation.controller=sosmc", "sensors.velocity_source=filtered", "actuators.time_constant_s=1e-3"],
    ["simulation.controller=none", "sensors.delay_samples=1"],
], ids=["lqr-delay_aware-filtered-lag", "lqr-discrete-difference-rate", "lqg-discrete-delay2-lag",
        "lqg-continuous-delay-rate", "sosmc-filtered-lag", "none-delay"])
def test_engines_agree_on_the_rig(overrides):
    """docs/RIG.md: encoders, rate estimate, delay, rate limit, saturation, lag, friction, discrete designs."""
    reference, compiled = both_engines(configs(*RIG, *overrides, "simulation.duration_s=0.6",
                                               runs=(("alpha", 2.0, 100.0), ("beta", -1.0, 300.0), ("alpha", 0.0, 50.0))))
    assert_same_runs(reference, compiled)
    assert np.any(reference.y[:, 1:] != reference.x[:, 1:, :4])           # the encoders quantise what is measured


@pytest.mark.parametrize("effects", [[], ["sensors.velocity_source=finite_difference", "sensors.delay_samples=2",
                                          "actuators.tau2_rate_max_Nm_s=20", "actuators.f5_rate_max_N_s=400"]],
                         ids=["rig.yaml", "rig.yaml-difference-delay2-rate"])
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_registered_controller_agrees_on_the_shipped_rig(name, effects):
    """configs/rig.yaml (delay, encoders, filtered rates, lag, friction, noise, its discrete designs), and with
    differenced rates, a longer delay and rate limits: both engines, every registered controller."""
    cfgs = [load_config(RIG_CONFIG, [*effects, f"simulation.controller={name}", "simulation.duration_s=0.3",
                                     f"disturbance.alpha0_deg={tilt}", f"disturbance.seed={seed}"])
            for seed, tilt in enumerate((1.5, -1.0))]
    reference, compiled = both_engines(cfgs)
    assert_same_runs(reference, compiled)


def test_engines_agree_on_a_mixed_batch():
    """simulate_groups: runs of one call with different controllers, control periods and rigs."""
    cfgs = (configs("simulation.controller=lqg", "simulation.duration_s=0.4")
            + configs("simulation.controller=lqr", "simulation.control_period_s=1e-3", "sensors.delay_samples=1",
                      "lqr.design=delay_aware", "simulation.duration_s=0.4")
            + configs("simulation.controller=sosmc", "sensors.counts_per_rev=4096", "simulation.duration_s=0.4"))
    reference, compiled = both_engines(cfgs, batch_function=sim.simulate_groups)
    assert_same_runs(reference, compiled)
    np.testing.assert_array_equal(compiled.group, reference.group)
    assert compiled.designs == reference.designs


def test_a_plant_whose_fields_are_per_run_arrays_gives_the_same_rows_as_one_plant_per_run():
    """The per-run plant of a batch may come as one PlantParams with (n,) arrays where the runs differ."""
    import dataclasses

    from spatialpend_cli.model.dynamics_compiled import plant_rows

    plants = [load_config(DEFAULT_CONFIG, overrides).plant_params()
              for overrides in ([], ["plant.pendulum_length_mm=600"], ["plant.m5_kg=0.5", "plant.pivot_mass_kg=0.01"])]
    base, changes = plants[0], {}
    for field in dataclasses.fields(base):
        values = [getattr(p, field.name) for p in plants]
        if field.name == "pendulum_inertia":
            changes[field.name] = tuple(np.array(v) for v in zip(*values))
        elif isinstance(values[0], float) and len(set(values)) > 1:
            changes[field.name] = np.array(values)
    np.testing.assert_array_equal(plant_rows(dataclasses.replace(base, **changes), 3), plant_rows(plants, 3))


def test_a_batch_split_over_threads_gives_the_runs_of_one_thread():
    cfgs = configs("simulation.controller=lqg", runs=[("alpha", 3.0, 300.0), ("beta", -2.0, 600.0),
                                                       ("alpha", 0.0, 3000.0), ("beta", 1.0, 0.0), ("alpha", 2.0, 900.0)])
    cfgs = [c.model_copy(update={"simulation": c.simulation.model_copy(update={"engine": "compiled"})}) for c in cfgs]
    try:
        compiled_engine.set_threads(1)
        one = sim.simulate_configs(cfgs)
        compiled_engine.set_threads(3)      # more threads than cores: the shares interleave
        three = sim.simulate_configs(cfgs)
    finally:
        compiled_engine.set_threads(None)
    assert list(three.status) == list(one.status)
    for name in ("x", "u", "x_hat", "y", "effort", "command", "end_time", "max_abs_alpha", "settling_time"):
        np.testing.assert_array_equal(getattr(three, name), getattr(one, name), err_msg=name)


def test_a_stepper_advanced_period_by_period_gives_the_runs_of_one_call():
    cfgs = configs("simulation.controller=lqg", "simulation.duration_s=0.3",
                   runs=[("alpha", 3.0, 300.0), ("beta", -2.0, 600.0), ("alpha", 25.0, 0.0)])     # the last falls
    plan = sim.plan_from_configs([c.model_copy(update={"simulation": c.simulation.model_copy(
        update={"engine": "compiled"})}) for c in cfgs])
    whole = sim.simulate(plan)
    stepper = sim.start(plan)
    while not stepper.done:
        stepper.advance(1)
    stepwise = stepper.result()
    assert list(stepwise.status) == list(whole.status) and "fell" in list(whole.status)
    for name in ("x", "u", "x_hat", "y", "command", "end_time", "settling_time"):
        np.testing.assert_array_equal(getattr(stepwise, name), getattr(whole, name), err_msg=name)
    assert stepper._kernel.call is not stepper._kernel._typed_call     # stepped without the dispatcher's typing


def test_a_fast_call_gives_the_dispatchers_results_through_the_machine_code():
    from numba import njit

    @njit
    def scaled_sum(values, factor, out):
        out[0] = factor * values.sum()
        return out[0]

    fast, values, out = compiled_engine.FastCall(scaled_sum), np.arange(4.0), np.zeros(1)
    results = [fast.call(values, float(factor), out) for factor in range(5)]
    assert results == [6.0 * factor for factor in range(5)] and out[0] == 24.0
    assert fast.call is scaled_sum.overloads[scaled_sum.signatures[0]].entry_point


def test_threads_must_be_at_least_one():
    with pytest.raises(ValueError, match="at least 1"):
        compiled_engine.set_threads(0)


def test_the_open_loop_on_the_kernel_is_the_numpy_loop():
    from spatialpend_cli.validate import check as validate

    cfg = load_config(DEFAULT_CONFIG)
    rng = np.random.default_rng(4)
    x0 = np.tile(dynamics.equilibrium_state(cfg.equilibrium_q()), (3, 1))
    x0[:, 2:4] += np.deg2rad(rng.uniform(-5, 5, (3, 2)))
    tau = validate.held_inputs(3, 400, 10, (0.5, 2.0), rng)
    tau[0] = 0.0
    ours = {name: validate.integrate_ours(cfg.plant_params(), x0, tau, 1e-4, name) for name in ("numpy", "compiled")}
    assert ours["compiled"].shape == (3, 401, 8) and np.isfinite(ours["compiled"]).all()
    np.testing.assert_allclose(ours["compiled"], ours["numpy"], rtol=0, atol=1e-12)
