"""A controller from outside the package, the registry, the stepping API and the initial internal state.

The outside controller is a module this test writes into a temporary folder on sys.path: an LQR
with a state of its own (the last command, fed back a little), in numpy and compiled forms. It
runs through simulate, a sweep kind, the benchmark and the report's closed-loop stages, on both
engines, equal to 1e-10; its compiled form really runs compiled (an engine notice is an error).
"""
from __future__ import annotations

import dataclasses
import sys
import warnings

import numpy as np
import pytest
import yaml
from test_engine import FAST, assert_same_runs, both_engines, configs

from spatialpend_cli import control, sim
from spatialpend_cli.config import DEFAULT_CONFIG, ConfigError, load_config
from spatialpend_cli.control import CONTROLLERS, Policy, build_controller
from spatialpend_cli.output import RunFolder
from spatialpend_cli.report import read_manifest, report_stages, run_report
from spatialpend_cli.sim import compiled_engine

PLUGIN = '''
import numpy as np
from numba import njit
from pydantic import Field

from spatialpend_cli.model import dynamics
from spatialpend_cli.schema import Section
from spatialpend_cli.control.base import CompiledLaw, QuadraticCandidate
from spatialpend_cli.control.discrete import sampled_closed_loop, zero_order_hold
from spatialpend_cli.control.lqg import lqr_gain, lqr_weights, plant_linearisation


class MemoryConfig(Section):
    memory_gain: float = Field(0.1, ge=0.0, le=1.0)


def pack(c):
    return np.ascontiguousarray(c.K), np.ascontiguousarray(c.x_eq), float(c.gain)


@njit(inline="always", cache=True, error_model="numpy")
def output(data, t, y, x, z, out):
    K, x_eq, gain = data
    for i in range(2):
        acc = 0.0
        for j in range(8):
            acc += (x[j] - x_eq[j]) * K[i, j]
        out[i] = -acc + gain * z[i]


@njit(inline="always", cache=True, error_model="numpy")
def update(data, y, command, applied, z):
    z[0], z[1] = command[0], command[1]


class MemoryLQR:
    """c_k = -K (x - x_e) + g c_k-1: an LQR that keeps its last command."""

    name = "memory_lqr"
    label = "memory LQR"
    n_internal = 2
    integrates_internal = False
    config_section = MemoryConfig
    compiled_law = CompiledLaw(pack, output, update=update)

    def __init__(self, K, x_eq, gain):
        self.K, self.x_eq, self.gain = K, x_eq, gain

    @classmethod
    def from_config(cls, cfg):
        A, B, q_eq = plant_linearisation(cfg)
        return cls(lqr_gain(A, B, cfg.lqr.rho, cfg.lqr.gamma), dynamics.equilibrium_state(q_eq),
                   getattr(cfg, cls.name).memory_gain)     # its section, under its name

    def initial_internal(self, y0):
        return np.zeros((y0.shape[0], 2))

    def output(self, t, y, x, internal):
        return -(x - self.x_eq) @ self.K.T + self.gain * internal

    def internal_update(self, y, command, applied, internal):
        return command.copy()

    def internal_derivative(self, y, u, internal):
        return np.zeros_like(internal)

    def state_estimate(self, internal):
        return None

    def design(self):
        return {"K": self.K.tolist(), "memory_gain": self.gain}


class NumpyOnly(MemoryLQR):
    name = "numpy_only"
    compiled_law = None


class GainLaw:
    """c_k = -K (x - x_e) with the continuous LQR's gain, and the hooks a design like it can give (numpy only)."""

    name = "gain_law"
    label = "gain law"
    n_internal = 0

    def __init__(self, K, A, B, x_eq, period, delay, weights):
        self.K, self.A, self.B, self.x_eq, self.period, self.delay, self.weights = K, A, B, x_eq, period, delay, weights

    @classmethod
    def from_config(cls, cfg):
        A, B, q_eq = plant_linearisation(cfg)
        weights = lqr_weights(cfg.lqr.rho, cfg.lqr.gamma)
        return cls(lqr_gain(A, B, cfg.lqr.rho, cfg.lqr.gamma), A, B, dynamics.equilibrium_state(q_eq),
                   cfg.simulation.control_period_s, cfg.sensors.delay_samples, weights)

    def initial_internal(self, y0):
        return np.zeros((y0.shape[0], 0))

    def output(self, t, y, x, internal):
        return -(x - self.x_eq) @ self.K.T

    def internal_update(self, y, command, applied, internal):
        return internal

    def internal_derivative(self, y, u, internal):
        return np.zeros_like(internal)

    def state_estimate(self, internal):
        return None

    def design(self):
        return {"K": self.K.tolist()}

    def sampled_linear_loop(self, period=None):
        Ad, Bd = zero_order_hold(self.A, self.B, self.period if period is None else period)
        return sampled_closed_loop(Ad, Bd, self.K, None, self.delay)

    def lyapunov_candidate(self):
        from scipy.linalg import solve_continuous_are

        return QuadraticCandidate(solve_continuous_are(self.A, self.B, *self.weights), "its own riccati")

    @staticmethod
    def quadratic_cost(cfg):
        return lqr_weights(cfg.lqr.rho, cfg.lqr.gamma)


class NotAController:
    name = "broken"
'''
REFERENCE = "spatialpend_plugin_test:MemoryLQR"
HOOKED = "spatialpend_plugin_test:GainLaw"


@pytest.fixture()
def plugin(tmp_path, monkeypatch):
    """The outside module on sys.path; the registry and the notices as they were afterwards."""
    (tmp_path / "spatialpend_plugin_test.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    before, aliases = dict(CONTROLLERS), dict(control.registry._aliases)
    yield REFERENCE
    CONTROLLERS.clear()
    CONTROLLERS.update(before)
    control.registry._aliases.clear()
    control.registry._aliases.update(aliases)
    sys.modules.pop("spatialpend_plugin_test", None)


@pytest.fixture()
def notices_are_errors():
    with warnings.catch_warnings():
        warnings.filterwarnings("error", category=compiled_engine.EngineNotice, message=".*numpy engine")
        yield


def test_the_registry_names_sections_labels_and_designs():
    from spatialpend_cli.config import Config

    assert list(CONTROLLERS) == ["lqr", "lqg", "sosmc", "none"]
    assert [control.controller_label(n) for n in CONTROLLERS] == ["LQR", "LQG", "SOSMC", "none"]
    assert set(CONTROLLERS["lqg"].sections) == {"lqr", "kalman"}
    assert {"lqr", "kalman", "sosmc"} <= set(Config.model_fields)
    assert set(CONTROLLERS["lqr"].designs) == {"continuous", "discrete", "delay_aware"}


def test_an_outside_controller_runs_on_both_engines_alike(plugin, notices_are_errors):
    reference, compiled = both_engines(configs(f"simulation.controller={plugin}", "simulation.duration_s=0.5"))
    assert_same_runs(reference, compiled)
    assert reference.status[0] in ("stabilised", "unsettled")   # 3 deg and 300 mN m: held up
    assert CONTROLLERS["memory_lqr"].compiled and CONTROLLERS["memory_lqr"].source == "module spatialpend_plugin_test"
    assert control.controller_label(plugin) == "memory LQR"


def test_its_section_is_read_under_its_name_and_validated(plugin):
    cfg = load_config(DEFAULT_CONFIG, [f"simulation.controller={plugin}", "memory_lqr.memory_gain=0.3"])
    assert cfg.memory_lqr.memory_gain == 0.3 and build_controller(plugin, cfg).gain == 0.3
    assert load_config(DEFAULT_CONFIG, [f"simulation.controller={plugin}"]).memory_lqr.memory_gain == 0.1
    with pytest.raises(ConfigError, match=r"memory_lqr\.memory_gain: Input should be less than or equal to 1"):
        load_config(DEFAULT_CONFIG, [f"simulation.controller={plugin}", "memory_lqr.memory_gain=2"])
    with pytest.raises(ConfigError, match="memory_lqx: unknown key"):
        load_config(DEFAULT_CONFIG, [f"simulation.controller={plugin}", "memory_lqx.memory_gain=2"])


def test_a_numpy_only_outside_controller_runs_on_numpy_with_a_notice(plugin):
    cfgs = configs("simulation.controller=spatialpend_plugin_test:NumpyOnly", "simulation.duration_s=0.1")
    compiled_engine._warned.discard("fallback:NumpyOnly")
    with pytest.warns(compiled_engine.EngineNotice, match="numpy_only"):
        compiled = sim.simulate_configs(cfgs)                 # the compiled engine, by default
    reference = sim.simulate_configs([c.model_copy(update={"simulation": c.simulation.model_copy(
        update={"engine": "numpy"})}) for c in cfgs])
    np.testing.assert_array_equal(compiled.x, reference.x)
    assert not CONTROLLERS["numpy_only"].compiled


def test_an_outside_controller_in_a_mixed_batch_and_a_sweep(plugin, notices_are_errors, run_cli, results_dir, tmp_path):
    cfgs = (configs(f"simulation.controller={plugin}", "simulation.duration_s=0.3")
            + configs("simulation.controller=lqg", "simulation.duration_s=0.3"))
    reference, compiled = both_engines(cfgs, batch_function=sim.simulate_groups)
    assert_same_runs(reference, compiled)
    spec = tmp_path / "noise.yaml"
    spec.write_text(yaml.safe_dump({"kind": "noise", "base_config": str(DEFAULT_CONFIG), "controllers": [plugin, "lqr"],
                                    "config_overrides": FAST, "duration_s": 0.1, "bands": [0.01]}))
    result = run_cli("sweep", "noise", "--spec", str(spec), "--out", "noise")
    assert result.exit_code == 0, result.output
    assert plugin in (results_dir / "noise" / "noise_cases.csv").read_text()


def test_an_outside_controller_through_the_benchmark_and_the_report(plugin, notices_are_errors, run_cli, results_dir,
                                                                     tmp_path):
    from test_benchmark import SMALL

    spec = tmp_path / "benchmark.yaml"
    spec.write_text(yaml.safe_dump({"kind": "benchmark", "base_config": str(DEFAULT_CONFIG), **SMALL,
                                    "controllers": ["lqr"], "duration_s": 0.6}))
    result = run_cli("benchmark", "--spec", str(spec), "--controllers", f"lqr,{plugin}", "--quick", "--out", "bench")
    assert result.exit_code == 0, result.output
    assert f"{plugin}: overall" in result.output
    (tmp_path / "sweeps").mkdir()
    spec.rename(tmp_path / "sweeps" / "benchmark.yaml")
    data = yaml.safe_load((tmp_path / "sweeps" / "benchmark.yaml").read_text())
    (tmp_path / "sweeps" / "benchmark.yaml").write_text(yaml.safe_dump({**data, "controllers": [plugin]}))
    stages = [s for s in report_stages(tmp_path / "sweeps") if s.name == "sweep_benchmark"]
    folder = RunFolder.create(tmp_path / "results", "report", command="report")
    outcome = run_report(load_config(DEFAULT_CONFIG, FAST), folder, stages=stages, quick=True)
    assert [r.status for r in outcome.records] == ["ran"], outcome.records
    assert "scorecard.csv" in read_manifest(folder, "sweep_benchmark")["files"]


# ---------------------------------------------------------------------------------------------
# The hooks (control/registry.py): what the advisories, roa, validate, the rig sweeps and the env ask a spec


def _at(controller, *settings):
    return load_config(DEFAULT_CONFIG, [f"simulation.controller={controller}", *settings])


def test_an_outside_controller_with_hooks_gets_what_the_lqr_gets(plugin):
    """GainLaw has the LQR's gain: its hooks give the LQR's warning (the limit stated), radius and candidate."""
    from spatialpend_cli.roa import certify, loop as roa_loop
    from spatialpend_cli.sim.advisories import control_period_warnings
    from spatialpend_cli.sweeps.rig_common import linear_spectral_radius

    slow = ("simulation.control_period_s=2e-3",)
    (ours,), (lqr,) = control_period_warnings(_at(HOOKED, *slow)), control_period_warnings(_at("lqr", *slow))
    assert "it is stable below about" in ours
    assert ours == lqr.replace("sampled LQR loop (continuous design", "sampled gain law loop (sampled design")
    base = load_config(DEFAULT_CONFIG)
    for period, delay in ((5e-4, 0), (1e-3, 1)):
        assert linear_spectral_radius(base, HOOKED, "sampled", period, delay) == linear_spectral_radius(
            base, "lqr", "continuous", period, delay)
    loops = {c: roa_loop.sampled_loop(c, base) for c in (HOOKED, "lqr")}
    candidates = {c: certify.lyapunov_candidate(loop, certify.design_candidate(loop)) for c, loop in loops.items()}
    assert (candidates[HOOKED].source, candidates["lqr"].source) == ("its own riccati", "riccati")
    np.testing.assert_array_equal(candidates[HOOKED].P, candidates["lqr"].P)
    assert CONTROLLERS["gain_law"].quadratic_cost is not None and CONTROLLERS["gain_law"].reads_velocity_source


def test_an_outside_controller_without_hooks_gets_nothing_and_no_error(plugin):
    """MemoryLQR declares none: no warning (its loop held for 2 ms falls all the same), no radius, the
    Lyapunov-equation candidate, every rate source in the quantisation sweep."""
    from spatialpend_cli.roa import certify, loop as roa_loop
    from spatialpend_cli.sim.advisories import control_period_warnings
    from spatialpend_cli.sweeps import quantisation
    from spatialpend_cli.sweeps.rig_common import linear_spectral_radius
    from spatialpend_cli.validate.check import unmodelled_settings

    held = _at(REFERENCE, "simulation.control_period_s=2e-3", "simulation.duration_s=1", "disturbance.alpha0_deg=1")
    assert control_period_warnings(held) == []
    assert sim.simulate_configs([held], record=False).status[0] == "fell"
    own = _at(REFERENCE)
    assert np.isnan(linear_spectral_radius(own, REFERENCE, "sampled", 1e-3, 1))
    own_loop = roa_loop.sampled_loop(REFERENCE, own)
    assert certify.design_candidate(own_loop) is None
    assert certify.lyapunov_candidate(own_loop, None).source == "lyapunov"
    sampled = load_config(DEFAULT_CONFIG, ["lqr.design=discrete", "kalman.design=discrete"])
    assert unmodelled_settings(sampled) == []             # MuJoCo's plant runs under our loop: every design is the loop's
    spec = quantisation.QuantisationSweepSpec()
    assert quantisation.sources_of(spec, REFERENCE) == list(spec.velocity_sources)
    assert quantisation.sources_of(spec, "lqg") == [quantisation.ESTIMATED]


def test_a_subclass_keeps_the_hooks_of_its_parent_unless_it_changes_the_law():
    from spatialpend_cli.control import LQR
    from spatialpend_cli.control.registry import spec_of_class

    renamed = spec_of_class(type("Renamed", (LQR,), {"name": "renamed"}), "renamed")
    changed = spec_of_class(type("Changed", (LQR,), {"name": "changed", "output": LQR.output}), "changed")
    assert renamed.sampled_linear_loop is LQR.sampled_linear_loop and renamed.lyapunov_candidate is LQR.lyapunov_candidate
    assert changed.sampled_linear_loop is None and changed.lyapunov_candidate is None


@pytest.mark.parametrize("reference, message", [
    ("pid", "unknown controller 'pid'"),
    ("spatialpend_no_such_module:X", "cannot be imported (ModuleNotFoundError"),
    ("spatialpend_plugin_test:NotAController", "does not follow the controller contract"),
    ("spatialpend_plugin_test:Missing", "no class 'Missing'"),
    ("no/such/file.py:X", "no such file"),
])
def test_a_bad_controller_is_one_line_and_exit_2(plugin, run_cli, reference, message):
    result = run_cli("simulate", "--controller", reference, "--duration", "0.01")
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and reference in lines[0] and "Traceback" not in result.output


def test_an_entry_point_that_raises_is_one_line_and_exit_2(plugin, run_cli, monkeypatch):
    from importlib import metadata

    broken = metadata.EntryPoint("exploding", "spatialpend_no_such_module:X", "spatialpend.controllers")
    monkeypatch.setattr(control.registry, "entry_points", lambda: {"exploding": broken})
    result = run_cli("simulate", "--controller", "exploding", "--duration", "0.01")
    assert result.exit_code == 2 and "entry point 'exploding'" in result.output
    assert len(result.output.strip().splitlines()) == 1
    working = metadata.EntryPoint("memory", REFERENCE, "spatialpend.controllers")
    monkeypatch.setattr(control.registry, "entry_points", lambda: {"memory": working})
    listing = run_cli("controllers", redirect=False).output
    assert "memory_lqr" in listing and "entry point spatialpend_plugin_test:MemoryLQR" in listing


def test_a_file_path_controller_and_the_controllers_listing(plugin, run_cli):
    from pathlib import Path

    example = Path(__file__).resolve().parent.parent / "examples" / "pole_placement.py"
    cfgs = configs(f"simulation.controller={example}:PolePlacement", "simulation.duration_s=0.3")
    reference, compiled = both_engines(cfgs)
    assert_same_runs(reference, compiled)
    listing = run_cli("controllers", redirect=False).output
    assert "pole_placement" in listing and "compiled" in listing


# ---------------------------------------------------------------------------------------------
# The stepping API, the loop's input commands and the policy


def _plan(controller, *overrides, runs=(("alpha", 3.0, 300.0), ("beta", -2.0, 600.0))):
    """(base config, the plan of two runs of `controller`: a name, or a controller object)."""
    cfgs = configs(*overrides, "simulation.duration_s=0.3", runs=runs)
    base = cfgs[0]
    dist = sim.disturbances_from_configs(cfgs, np.asarray(base.equilibrium_q()))
    law = build_controller(controller, base) if isinstance(controller, str) else controller
    return base, sim.Plan.single(law, base.plant_params(), sim.settings_from_config(base), dist)


@pytest.mark.parametrize("engine", sim.ENGINES)
@pytest.mark.parametrize("controller", ["lqg", "lqr", "sosmc"])
def test_stepping_in_segments_gives_the_runs_of_one_call(controller, engine):
    _, plan = _plan(controller, "sensors.delay_samples=1", "lqr.design=delay_aware")
    whole = sim.simulate(plan, engine)
    stepper = sim.start(plan, engine)
    for periods in (1, 7, 100, 1):
        stepper.advance(periods)
    assert stepper.period == 109 and not stepper.done
    pieces = stepper.advance().result()
    assert stepper.done
    for name in ("x", "u", "x_hat", "y", "status", "end_time", "rms_tau2"):
        if getattr(whole, name) is not None:
            np.testing.assert_array_equal(getattr(pieces, name), getattr(whole, name), err_msg=name)


def test_a_state_with_rates_and_an_estimate_off_is_the_same_on_both_engines():
    base, plan = _plan("lqg")
    lqg = plan.controllers[0]
    x0 = plan.disturbances.x0.copy()
    x0[:, 6] += 0.2                                          # a rate on alpha at t = 0
    z0 = np.zeros((2, lqg.n_internal))
    z0[:, 2] = np.deg2rad(1.0)                               # the estimate off by 1 deg on alpha
    state = sim.LoopLayout(lqg.n_internal, 0).start(x0, z0, x0[:, :4])
    reference, compiled = (sim.simulate(plan, engine, initial_state=state) for engine in ("numpy", "compiled"))
    assert_same_runs(reference, compiled)
    np.testing.assert_allclose(reference.x_hat[:, 0, 2], base.equilibrium_q()[2] + np.deg2rad(1.0))
    plain = sim.simulate(plan, "numpy")
    assert not np.allclose(plain.x_hat[:, 0], reference.x_hat[:, 0])
    with pytest.raises(ValueError, match="loop states of shape"):
        sim.simulate(plan, "numpy", initial_state=np.zeros((2, 3)))


@pytest.mark.parametrize("engine", sim.ENGINES)
def test_commands_from_outside_are_the_loops_input_through_the_rig(engine):
    """The loop's input commands in place of the law's, through the delay and saturation, on both engines;
    handed a period at a time (a Gymnasium env's step) or for the whole run, the same runs."""
    _, plan = _plan("none", "sensors.delay_samples=1", "simulation.tau2_max_Nm=0.015",
                    runs=(("alpha", 1.0, 0.0), ("beta", 1.0, 0.0)))
    periods = plan.shared.n_steps // plan.shared.control_steps
    commands = np.zeros((2, periods, 2))
    commands[:, :10] = [[0.01, 0.5]], [[-0.02, -0.3]]
    whole = sim.simulate(plan, engine, commands=commands)
    np.testing.assert_array_equal(whole.u[:, 0], 0.0)                          # c_-1 = 0 in flight at t_0
    np.testing.assert_allclose(whole.u[:, 10], [[0.01, 0.5], [-0.015, -0.3]])  # c_0 from t_1: tau2 saturated
    stepper = sim.start(plan, engine)
    for p in range(periods):
        stepper.advance(1, commands[:, p: p + 1])
    assert_same_runs(whole, stepper.result())
    if engine == "numpy":
        assert_same_runs(whole, sim.simulate(plan, "compiled", commands=commands))
    with pytest.raises(ValueError, match="commands of shape"):
        sim.start(plan, "compiled").advance(2, commands[:, :1])


def test_a_policy_is_a_stateless_controller_on_numpy():
    base, plan = _plan("lqr")
    lqr = plan.controllers[0]
    policy = Policy(lambda x: -(x - lqr.x_eq) @ lqr.K_r.T, name="lqr_policy")
    on_policy = dataclasses.replace(plan, controllers=(policy,))
    compiled_engine._warned.discard("fallback:Policy")
    with pytest.warns(compiled_engine.EngineNotice, match="lqr_policy"):
        assert compiled_engine.simulate(on_policy) is None
    ours, theirs = sim.simulate(on_policy, "numpy"), sim.simulate(plan, "numpy")
    np.testing.assert_allclose(ours.x, theirs.x, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="returned an action of shape"):
        sim.simulate(dataclasses.replace(plan, controllers=(Policy(lambda x: x[:, :1]),)), "numpy")



def _summed_one_by_one(v, M, start):
    out = np.empty((v.shape[0], M.shape[0]))
    for run in range(v.shape[0]):
        for i in range(M.shape[0]):
            acc = float(start[run, i]) if start is not None else 0.0
            for j in range(M.shape[1]):
                acc += float(v[run, j]) * float(M[i, j])
            out[run, i] = acc
    return out


@pytest.mark.parametrize("n_runs", [1, 3, 40])
def test_the_numpy_lq_sums_add_in_the_compiled_laws_order(n_runs):
    """summed_in_order (one accumulate for a few runs, term by term for more) adds start, then v_j M[i, j] for
    j = 0, 1, ... one after another, as lqg_compiled.py's loops do: bit for bit, on terms of very different sizes."""
    from spatialpend_cli.control.lqg import summed_in_order

    rng = np.random.default_rng(n_runs)
    v = rng.normal(size=(n_runs, 8)) * 10.0 ** rng.uniform(-6, 6, size=(n_runs, 8))
    M = rng.normal(size=(3, 8)) * 10.0 ** rng.uniform(-6, 6, size=(3, 8))
    start = rng.normal(size=(n_runs, 3))
    np.testing.assert_array_equal(summed_in_order(v, M, start), _summed_one_by_one(v, M, start))
    np.testing.assert_array_equal(summed_in_order(v, M), _summed_one_by_one(v, M, None))
