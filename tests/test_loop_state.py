"""The loop state (sim/loop_state.py): both engines start from it and give it back between periods, so a run
restarted from the state it reached goes on as the run itself."""
import numpy as np
import pytest

from spatialpend_cli import sim
from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control import build_controller
from spatialpend_cli.model import dynamics
from spatialpend_cli.sim import rig

FAST = ["simulation.duration_s=0.1", "simulation.dt_s=5e-4", "simulation.control_period_s=5e-4"]
RIG = ["sensors.delay_samples=2", "sensors.velocity_source=filtered", "actuators.time_constant_s=2e-3",
       "actuators.tau2_rate_max_Nm_s=200", "actuators.f5_rate_max_N_s=2000", "simulation.control_period_s=1e-3",
       "lqr.design=delay_aware"]


def plan_of(name, overrides, tilts):
    configs = [load_config(DEFAULT_CONFIG, [*overrides, f"simulation.controller={name}", f"disturbance.alpha0_deg={a}"])
               for a in tilts]
    cfg = configs[0]
    return cfg, sim.Plan.single(build_controller(name, cfg), cfg.plant_params(), sim.settings_from_config(cfg),
                                sim.disturbances_from_configs(configs, np.asarray(cfg.equilibrium_q())))


def test_the_layout_packs_splits_and_names_the_state_and_its_deviation_round_trips():
    layout = sim.LoopLayout(n_internal=3, delay=2)
    assert layout.size == 8 + 3 + 4 + 4 + 2 * 2 + 2 + 2
    x, z, memory = np.arange(16.0).reshape(2, 8), -np.ones((2, 3)), np.arange(32.0).reshape(2, 16)
    state = layout.pack(x, z, memory)
    for part, given in zip(layout.split(state), (x, z, memory)):
        np.testing.assert_array_equal(part, given)
    names = layout.names(["a", "b", "c"])
    assert names[:8] == list(dynamics.STATE_NAMES) and names[8:11] == ["a", "b", "c"]
    assert names[11:] == rig.memory_names(2) and "tau2_command_k-2" in names and names[-1] == "f5_effort"
    with pytest.raises(ValueError, match="loop states of shape"):
        layout.split(state[:, :-1])
    settings = rig.RigSettings.ideal(2, 1e-3)
    x_e = dynamics.equilibrium_state(load_config(DEFAULT_CONFIG).equilibrium_q())
    assert layout.in_use(settings).tolist() == list(range(11))        # the ideal rig's memory never reaches the future
    xi = layout.deviation(state, x_e, settings)
    np.testing.assert_array_equal(layout.deviation(layout.from_deviation(xi, x_e, settings), x_e, settings), xi)


@pytest.mark.parametrize("design", ["continuous", "discrete"])
def test_both_engines_start_an_lqg_from_the_estimate_they_are_given(design):
    cfg, plan = plan_of("lqg", [*FAST, f"kalman.design={design}"], (2.0, -3.0))
    controller = plan.controllers[0]
    layout = sim.LoopLayout(controller.n_internal, 0)
    x0 = plan.disturbances.x0
    z0 = controller.initial_internal(x0[:, :4])
    z0[:, 6] = [0.3, -0.2]                          # the filter believes alpha is moving: it is not
    state = layout.start(x0, z0, x0[:, :4])
    reference = sim.simulate(plan, "numpy", initial_state=state)
    compiled = sim.simulate(plan, "compiled", initial_state=state)
    np.testing.assert_allclose(reference.x_hat[:, 0] - controller.x_eq, z0, atol=1e-15)
    np.testing.assert_allclose(compiled.x, reference.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(compiled.x_hat, reference.x_hat, rtol=0, atol=1e-10)
    default = sim.simulate(plan, "numpy")
    assert np.max(np.abs(default.x - reference.x)[np.isfinite(reference.x)]) > 1e-4   # the state changed the runs


@pytest.mark.parametrize("name", ["lqr", "sosmc"])
def test_both_engines_start_inside_the_rig_loop_they_are_given(name):
    """The rig's memory at t = 0 (the last measurement and filtered rate, the commands in flight, the last
    applied command and the lag's output): both engines run the same loop from it and give it back before
    the first instant."""
    cfg, plan = plan_of(name, [*FAST[:2], *RIG], (1.0, -2.0))
    layout = sim.LoopLayout(plan.controllers[0].n_internal, 2)
    x0 = plan.disturbances.x0
    state = layout.start(x0, plan.controllers[0].initial_internal(x0[:, :4]), x0[:, :4])
    columns = {part: np.arange(layout.size)[layout.memory][where] for part, where in rig.memory_columns(2).items()}
    state[:, columns["y_previous"][2]] -= [1e-3, -2e-3]       # alpha was moving: the filtered rate will say so
    state[:, columns["rate"][2]] = [0.5, -0.4]
    state[:, columns["held"]] = [[0.01, -0.2, 0.02, 0.1], [-0.03, 0.3, 0.0, -0.1]]   # c_-2, c_-1 still to come
    state[:, columns["applied"]] = [[0.05, 0.5], [-0.02, -0.4]]
    state[:, columns["effort"]] = [[0.04, 0.2], [-0.01, -0.3]]
    for engine in ("numpy", "compiled"):
        np.testing.assert_array_equal(sim.start(plan, engine, initial_state=state).loop_state(), state, err_msg=engine)
    reference = sim.simulate(plan, "numpy", initial_state=state)
    compiled = sim.simulate(plan, "compiled", initial_state=state)
    np.testing.assert_allclose(compiled.x, reference.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(compiled.u, reference.u, rtol=0, atol=1e-10)
    np.testing.assert_allclose(reference.u[:, 0], state[:, columns["held"][:2]], rtol=0, atol=1e-12)   # c_-2 at t_0
    default = sim.simulate(plan, "numpy")
    assert np.max(np.abs(default.x - reference.x)[np.isfinite(reference.x)]) > 1e-4   # the state changed the runs


@pytest.mark.parametrize("engine", sim.ENGINES)
@pytest.mark.parametrize("name", ["lqg", "lqr", "sosmc"])
def test_a_run_restarted_from_the_state_it_reached_goes_on_as_the_run(engine, name):
    """Four periods, the loop state read back, a new run started from it for four more: the eight periods of
    one run, on the rig with every memory part in use (and the discrete filter's jump at the restart)."""
    overrides = [*RIG, "kalman.design=discrete", "simulation.dt_s=2.5e-4", "simulation.duration_s=8e-3",
                 "disturbance.noise_tau2_Nm=0.0"]
    _, whole = plan_of(name, overrides, (2.0, -1.5))
    one_run = sim.start(whole, engine, record=False).advance()
    stepper = sim.start(whole, engine, record=False).advance(4)
    halfway = stepper.loop_state()
    _, second = plan_of(name, [*overrides, "simulation.duration_s=4e-3"], (2.0, -1.5))
    restarted = sim.start(second, engine, record=False, initial_state=halfway).advance()
    np.testing.assert_allclose(restarted.loop_state(), one_run.loop_state(), rtol=0, atol=1e-12)
