"""The sampled closed loop whose region of attraction roa/certify.py certifies: its state on the configured rig,
the one-period map F on the compiled engine (and on the numpy reference engine), and that state read
back from a compiled run between control periods (docs/roa.md).

The loop is the controller's law as the simulator runs it, on the configured plant and rig, without
noise or impulses. Its state at the control instant t_k = k T is

    xi_k = [x_k - x_e, z_k, m_k]

x in dynamics.STATE_NAMES order; z the controller's internal state after its update at t_k (the LQG's
estimate x_hat - x_e, the commands a delay-aware law keeps in flight); m the rig's memory before it
senses at t_k (rig.py), those parts of it that reach the loop's future (memory_parts):

    y_k-1 - q_e      the last measurement        when the rates are estimated (finite_difference, filtered)
    v_k-1            the filtered rate           velocity_source: filtered
    c_k-d .. c_k-1   the commands in flight      sensors.delay_samples = d > 0 (oldest first)
    u_k-1            the last applied command    a rate limit (actuators.*_rate_max_*)
    e_k              the actuator lag's output   actuators.time_constant_s > 0

(the last computed command c_k-1 feeds only z's update, already in z_k). On the ideal rig m is empty
and xi = [x - x_e, z]. One period is the map xi_k+1 = F(xi_k): sense, c_k = output(...), delay, rate
limit and saturation, the period's RK4 steps of the plant, z's derivative and the lag, then z's jump
internal_update at t_k+1. xi = 0 is a fixed point. A state where the simulator would end the run
(simulate.classify: the fall angle, the slider's travel, a loop that cannot close, an undefined law)
has no F (a NaN row).

Quantised encoders are refused (rig_problem): the command then moves only when a measurement crosses
a quantum, so the loop settles into a limit cycle or a neighbourhood of x_e instead of at x_e; V cannot
fall all the way to x_e and no Lyapunov function of x_e exists (an ultimate bound would be the honest
statement; it is not computed here).

F runs on the compiled engine (engine.start from xi: initial_internal z, initial_rig m; one control
period), or for a controller without a compiled form on the numpy reference engine's step
(`reference_step`: rig.sense, rig.actuate and simulate.rk4_step); the two agree to 1e-10
(tests/test_roa_loop.py).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from spatialpend_cli import rig, simulate
from spatialpend_cli.control import build_controller
from spatialpend_cli.control.bank import ControllerBank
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


def memory_parts(rig_settings: rig.RigSettings) -> list[tuple[str, list[str]]]:
    """The parts of the rig's memory in xi (module docstring) for a rig of one row: (rig.RigState field,
    the names of its entries in xi)."""
    source, delay = int(rig_settings.velocity_source[0]), int(rig_settings.delay[0])
    parts = []
    if source != rig.TRUE_RATES:
        parts.append(("y_previous", [f"{q}_measured_k-1" for q in dynamics.OUTPUT_NAMES]))
    if source == rig.FILTERED:
        parts.append(("rate", [f"{q}_dot_filtered_k-1" for q in dynamics.OUTPUT_NAMES]))
    if delay:
        parts.append(("held", [f"{u}_command_k-{j}" for j in range(delay, 0, -1) for u in dynamics.INPUT_NAMES]))
    if np.isfinite(rig_settings.rate_step_max[0]).any():
        parts.append(("applied", [f"{u}_applied_k-1" for u in dynamics.INPUT_NAMES]))
    if rig_settings.time_constant[0] > 0:
        parts.append(("effort", [f"{u}_effort" for u in dynamics.INPUT_NAMES]))
    return parts


class QuietNoise:
    """No noise, in the form engine.start reads noise streams (simulate.NoiseStreams): a one-period chunk of
    zeros, without the per-run Generators a noiseless batch never draws from."""

    actuator_on = measurement_on = False

    def __init__(self, n: int):
        self.actuator, self.measurement = np.zeros((n, 1, dynamics.N_U)), np.zeros((n, 1, dynamics.N_Q))

    def period(self, p: int) -> tuple[np.ndarray, np.ndarray]:
        return self.actuator[:, 0], self.measurement[:, 0]


def quiet_disturbances(x0: np.ndarray) -> simulate.Disturbances:
    """Runs from x0 (n, 8) with no impulse and no noise."""
    n = x0.shape[0]
    return simulate.Disturbances(x0=x0, impulse_torque=np.zeros((n, 1, 2)), impulse_windows=np.full((n, 1, 2), np.nan),
                                 actuator_band=np.zeros((n, 2)), gaussian=np.zeros(n, dtype=bool),
                                 measurement_std=np.zeros((n, dynamics.N_Q)), seeds=np.zeros(n, dtype=int),
                                 excitation=np.zeros((n, 0, 2)))


@dataclass
class SampledLoop:
    """One controller's sampled closed loop on the configured plant and rig (module docstring): F and its state."""

    name: str
    controller: object
    params: dynamics.PlantParams
    settings: simulate.SimulationSettings
    x_eq: np.ndarray
    memory: list                       # memory_parts of the rig
    compiled: bool                     # F and the check on the compiled engine (else numpy, the ideal rig only)
    rig: str                           # rig_description

    @property
    def dimension(self) -> int:
        return dynamics.N_X + self.controller.n_internal + sum(len(names) for _, names in self.memory)

    @property
    def period(self) -> float:
        return self.settings.control_steps * self.settings.dt

    @property
    def delay(self) -> int:
        return int(self.settings.rig.delay[0])

    def state_names(self) -> list[str]:
        """Names of xi's entries: the plant's deviations, the internal state (an estimate's as *_hat), the rig's."""
        n = self.controller.n_internal
        estimate = self.controller.state_estimate(np.zeros((1, n))) if n >= dynamics.N_X else None
        internal = [f"{name}_hat" for name in dynamics.STATE_NAMES] if estimate is not None else []
        internal += [f"internal_{i}" for i in range(len(internal), n)]
        return [*dynamics.STATE_NAMES, *internal, *(name for _, names in self.memory for name in names)]

    def split(self, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, rig.RigState]:
        """(x, z, the rig's memory before the instant) of loop states xi (n, dimension); the memory xi does not
        hold is what never reaches the loop's future (zeros, the last measurement y_k-1 = q_k)."""
        n, nz = xi.shape[0], self.controller.n_internal
        x = self.x_eq + xi[:, : dynamics.N_X]
        parts, start = {}, dynamics.N_X + nz
        for field, names in self.memory:
            parts[field] = xi[:, start : start + len(names)]
            start += len(names)
        memory = rig.RigState(
            y_previous=self.x_eq[: dynamics.N_Q] + parts["y_previous"] if "y_previous" in parts else x[:, : dynamics.N_Q],
            rate=parts.get("rate", np.zeros((n, dynamics.N_Q))),
            held=parts.get("held", np.zeros((n, 0))).reshape(n, self.delay, dynamics.N_U),
            command=np.zeros((n, dynamics.N_U)), applied=parts.get("applied", np.zeros((n, dynamics.N_U))),
            effort=parts.get("effort", np.zeros((n, dynamics.N_U))))
        return x, xi[:, dynamics.N_X : dynamics.N_X + nz].copy(), memory

    def join(self, x: np.ndarray, z: np.ndarray, memory: rig.RigState) -> np.ndarray:
        """xi of plant states x, internal states z and the rig's memory (split's inverse)."""
        n = x.shape[0]
        values = {"y_previous": memory.y_previous - self.x_eq[: dynamics.N_Q], "rate": memory.rate,
                  "held": memory.held.reshape(n, -1), "applied": memory.applied, "effort": memory.effort}
        return np.hstack([x - self.x_eq, z, *(values[field] for field, _ in self.memory)])

    def _ended(self, x: np.ndarray, z: np.ndarray, undefined: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return simulate.classify(x, z, undefined, self.settings, self.params) != simulate.RUNNING_CODE

    def ended(self, xi: np.ndarray) -> np.ndarray:
        """Rows where the simulator would end the run at state xi (simulate.classify), NaN rows too."""
        x, z, _ = self.split(xi)
        return self._ended(x, z, np.zeros(xi.shape[0], dtype=bool))

    def step(self, xi: np.ndarray) -> np.ndarray:
        """F(xi): the loop's state one control period on (n, dimension); NaN rows where a run would end. On the
        compiled engine where the controller has a compiled form, else on the numpy reference."""
        return self.compiled_step(xi) if self.compiled else self.reference_step(xi)

    def reference_step(self, xi: np.ndarray) -> np.ndarray:
        """F(xi) on the numpy reference engine: rig.sense, the law, rig.actuate, then simulate.rk4_step."""
        n = xi.shape[0]
        x, z, memory = self.split(xi)
        rigs = self.settings.rig.take(np.zeros(n, dtype=int))
        bank, group = ControllerBank([self.controller]), np.zeros(n, dtype=int)
        no_force, no_noise = np.zeros((n, dynamics.N_U)), np.zeros((n, dynamics.N_Q))
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            y, x_seen, memory = rig.sense(rigs, memory, x, no_noise)
            command = self.controller.output(0.0, y, x_seen, z)
            applied, memory = rig.actuate(rigs, memory, command, self.settings.u_max)
            undefined = ~np.isfinite(command).all(axis=1)
            ended, effort = self.ended(xi) | undefined, memory.effort
            for _ in range(self.settings.control_steps):
                x, z, effort, singular = simulate.rk4_step(bank, group, self.params, x, z, effort, applied, no_force,
                                                           no_force, no_noise, rigs, self.settings.dt)
                undefined |= singular
                ended |= self._ended(x, z, undefined)
            z = self.controller.internal_update(x[:, : dynamics.N_Q], command, applied, z)
        out = self.join(x, z, replace(memory, effort=effort))
        out[ended] = np.nan
        return out

    def start(self, xi: np.ndarray, settings: simulate.SimulationSettings):
        """An engine.Stepper of runs from loop states xi under `settings` (the loop's, another duration), quiet."""
        from spatialpend_cli import engine

        x, z, memory = self.split(xi)
        return engine.start(self.controller, self.params, settings, quiet_disturbances(x), QuietNoise(xi.shape[0]),
                            record=False, initial_internal=z, initial_rig=memory)

    def state_of(self, stepper) -> np.ndarray:
        """xi of a compiled run between control periods (its next instant t_P, P = stepper.period): the kernel's
        x, the rig's memory, and z after the jump the kernel makes at t_P (none at t_0); NaN rows where a run ended."""
        state, memory = stepper.state, stepper.rig_state()
        z = state.z
        if stepper.period:
            with np.errstate(invalid="ignore", over="ignore"):
                z = self.controller.internal_update(state.x[:, : dynamics.N_Q], memory.command, memory.applied, z)
        xi = self.join(state.x, z, memory)
        xi[state.code != simulate.RUNNING_CODE] = np.nan
        return xi

    def compiled_step(self, xi: np.ndarray) -> np.ndarray:
        """F(xi) on the compiled engine: one control period of a Stepper started from xi."""
        one_period = replace(self.settings, n_steps=self.settings.control_steps,
                             record_stride=self.settings.control_steps)
        with np.errstate(invalid="ignore", over="ignore"):
            stepper = self.start(xi, one_period).advance()
        out = self.state_of(stepper)
        out[self.ended(xi)] = np.nan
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
    settings = simulate.settings_from_config(cfg)
    memory, compiled = memory_parts(settings.rig), has_compiled_law(type(controller))
    if not compiled and memory:
        raise ValueError(f"controller {name!r} has no compiled form: the check follows its runs on the numpy engine, "
                         f"whose records hold no rig memory ({memory[0][1][0]}, ...), so its region is computed on "
                         f"the ideal rig only")
    if not compiled and controller.n_internal and not _internal_state_is_estimate(controller):
        raise ValueError(f"controller {name!r} has no compiled form and keeps an internal state that is not its state "
                         f"estimate: the check by simulation on the numpy engine could not follow V along a run")
    return SampledLoop(name, controller, simulate.simulated_plant(cfg), settings,
                       dynamics.equilibrium_state(np.asarray(cfg.equilibrium_q())), memory, compiled,
                       rig_description(cfg))


def _internal_state_is_estimate(controller) -> bool:
    """Is z the deviation of the controller's state estimate from x_e (so a recorded estimate gives z back)?"""
    z = np.random.default_rng(0).standard_normal((2, controller.n_internal))
    estimate = controller.state_estimate(z)
    if estimate is None or controller.n_internal != dynamics.N_X:
        return False
    return bool(np.allclose(estimate - estimate[:1], z - z[:1], rtol=0, atol=1e-12))
