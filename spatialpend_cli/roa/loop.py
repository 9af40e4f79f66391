"""The sampled closed loop whose region of attraction roa/certify.py certifies: its state xi on the configured
rig and the one-period map F, on the simulator's own loop (docs/roa.md).

The loop is the controller's law as the simulator runs it, on the configured plant and rig, without
noise or impulses. Its state at the control instant t_k is the loop state of the simulator
(sim/loop_state.py) as a deviation from the loop at rest at x_e, in the entries that reach the future:

    xi_k = [x_k - x_e, z_k, m_k]

x in dynamics.STATE_NAMES order; z the controller's internal state after its update at t_k (the LQG's
estimate x_hat - x_e, the commands a delay-aware law keeps in flight); m the rig's memory before it
senses at t_k, those parts of it in use on the rig (sim.rig.RigSettings.parts_in_use):

    y_k-1 - q_e      the last measurement        when the rates are estimated (finite_difference, filtered)
    v_k-1            the filtered rate           velocity_source: filtered
    c_k-d .. c_k-1   the commands in flight      sensors.delay_samples = d > 0 (oldest first)
    u_k-1            the last applied command    a rate limit (actuators.*_rate_max_*)
    e_k              the actuator lag's output   actuators.time_constant_s > 0

On the ideal rig m is empty and xi = [x - x_e, z]. One period is the map xi_k+1 = F(xi_k): a run of the
simulator started at xi_k (sim.start's initial_state), advanced one control period and read back
(its Stepper's loop_state). xi = 0 is a fixed point. A state where the simulator would end the run
(sim.classify: the fall angle, the slider's travel, a loop that cannot close, an undefined law) has no
F (a NaN row). F runs on the compiled engine where the controller has a compiled law, else on the numpy
reference engine; the two agree to 1e-10 (tests/test_roa_loop.py).

Quantised encoders are refused (rig_problem): the command then moves only when a measurement crosses
a quantum, so the loop settles into a limit cycle or a neighbourhood of x_e instead of at x_e; V cannot
fall all the way to x_e and no Lyapunov function of x_e exists (an ultimate bound would be the honest
statement; it is not computed here).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from spatialpend_cli import sim
from spatialpend_cli.control import build_controller
from spatialpend_cli.control.base import has_compiled_law
from spatialpend_cli.model import dynamics

FD_STEP = 1e-6                     # central-difference step of the Jacobian, SI units of xi


def rig_problem(cfg) -> str | None:
    """Why no region can be computed on `cfg`'s rig (quantised encoders, module docstring); None if one can."""
    s = cfg.sensors
    for key, value in (("sensors.counts_per_rev", s.counts_per_rev), ("sensors.s5_resolution_um", s.s5_resolution_um)):
        if value is not None:
            return (f"{key} = {value}: with quantised encoders the loop settles into a limit cycle or a neighbourhood "
                    f"of x_e, not at x_e, so no Lyapunov function of x_e exists; the region is computed with exact "
                    f"encoders ({key} = null)")
    return None


def rig_description(cfg) -> str:
    """The rig a region is for, in a few words (config units): `ideal`, or its delay, rates, rate limits and lag."""
    s, a = cfg.sensors, cfg.actuators
    parts = [f"delay {s.delay_samples} period{'s' if s.delay_samples > 1 else ''}"] if s.delay_samples else []
    if s.velocity_source != "true":
        parts.append("finite-difference rates" if s.velocity_source == "finite_difference"
                     else f"rates filtered at {s.velocity_cutoff_hz:g} Hz")
    limits = [f"{name} {value:g} {unit}" for name, value, unit in (("tau2", a.tau2_rate_max_Nm_s, "N m/s"),
                                                                     ("f5", a.f5_rate_max_N_s, "N/s")) if value is not None]
    if limits:
        parts.append("rate limits " + ", ".join(limits))
    if a.time_constant_s:
        parts.append(f"lag {a.time_constant_s * 1e3:g} ms")
    return ", ".join(parts) or "ideal"


@dataclass
class SampledLoop:
    """One controller's sampled closed loop on the configured plant and rig (module docstring): F and its state."""

    name: str
    controller: object
    params: dynamics.PlantParams
    settings: sim.SimulationSettings
    x_eq: np.ndarray
    compiled: bool                     # F and the check on the compiled engine (else on numpy)
    rig: str                           # rig_description

    @property
    def layout(self) -> sim.LoopLayout:
        return sim.LoopLayout(self.controller.n_internal, self.delay)

    @property
    def in_use(self) -> np.ndarray:
        """The loop state's entries that xi holds (LoopLayout.in_use on the loop's rig)."""
        return self.layout.in_use(self.settings.rig)

    @property
    def dimension(self) -> int:
        return self.in_use.size

    @property
    def period(self) -> float:
        return self.settings.period

    @property
    def delay(self) -> int:
        return self.settings.rig.max_delay

    @property
    def engine(self) -> str:
        return "compiled" if self.compiled else "numpy"

    def state_names(self) -> list[str]:
        """Names of xi's entries: the plant's deviations, the internal state (an estimate's as *_hat), the rig's."""
        n = self.controller.n_internal
        estimate = self.controller.state_estimate(np.zeros((1, n))) if n >= dynamics.N_X else None
        internal = [f"{name}_hat" for name in dynamics.STATE_NAMES] if estimate is not None else []
        internal += [f"internal_{i}" for i in range(len(internal), n)]
        names = self.layout.names(internal)
        return [names[i] for i in self.in_use]

    def xi_of(self, state: np.ndarray) -> np.ndarray:
        """xi of loop states (n, layout.size)."""
        return self.layout.deviation(state, self.x_eq, self.settings.rig)

    def state_of_xi(self, xi: np.ndarray) -> np.ndarray:
        """The loop states of xi (n, dimension), the entries xi does not hold at the equilibrium's (unread)."""
        return self.layout.from_deviation(xi, self.x_eq, self.settings.rig)

    def ended(self, xi: np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
        """Rows where the simulator would end the run at state xi (sim.classify), NaN rows too; `state`: the loop
        states of xi where the caller has them."""
        x, z, _ = self.layout.split(self.state_of_xi(xi) if state is None else state)
        with np.errstate(invalid="ignore"):
            return sim.classify(x, z, np.zeros(xi.shape[0], dtype=bool), self.settings, self.params) != sim.RUNNING

    def plan(self, x0: np.ndarray, settings: sim.SimulationSettings) -> sim.Plan:
        """Quiet runs of the loop from the plant states x0 under `settings` (the loop's, another duration)."""
        return sim.Plan.single(self.controller, self.params, settings, sim.quiet_disturbances(x0))

    def start(self, xi: np.ndarray, settings: sim.SimulationSettings, state: np.ndarray | None = None):
        """A Stepper of quiet runs from loop states xi under `settings`, on the loop's engine (`state`: as in
        `ended`)."""
        state = self.state_of_xi(xi) if state is None else state
        return sim.start(self.plan(state[:, : dynamics.N_X], settings), self.engine, record=False, initial_state=state)

    def state_of(self, stepper) -> np.ndarray:
        """xi of a Stepper's runs at their next instant (NaN rows where a run ended)."""
        return self.xi_of(stepper.loop_state())

    def step(self, xi: np.ndarray) -> np.ndarray:
        """F(xi): the loop's state one control period on (n, dimension); NaN rows where a run would end."""
        one_period = replace(self.settings, n_steps=self.settings.control_steps,
                             record_stride=self.settings.control_steps)
        state = self.state_of_xi(xi)
        with np.errstate(invalid="ignore", over="ignore"):
            stepper = self.start(xi, one_period, state).advance()
        out = self.state_of(stepper)
        out[self.ended(xi, state)] = np.nan
        return out

    def jacobian(self) -> np.ndarray:
        """dF/dxi at xi = 0 by central differences (one batched call)."""
        d = self.dimension
        probes = np.vstack([np.eye(d), -np.eye(d)]) * FD_STEP
        images = self.step(probes)
        return ((images[:d] - images[d:]) / (2 * FD_STEP)).T


def sampled_loop(name: str, cfg) -> SampledLoop:
    """The sampled loop of controller `name` designed from `cfg` (ValueError for a loop it does not cover)."""
    problem = rig_problem(cfg)
    if problem:
        raise ValueError(problem)
    controller = build_controller(name, cfg)
    return SampledLoop(name, controller, sim.simulated_plant(cfg), sim.settings_from_config(cfg),
                       dynamics.equilibrium_state(np.asarray(cfg.equilibrium_q())), has_compiled_law(type(controller)),
                       rig_description(cfg))
