"""The tasks every environment of the rig shares: the config resolved for a policy, the spaces, the
reward and the draws of an episode (docs/gymnasium.md).

A task is a preset of the options below (TASKS): ``paper`` (the default) is the paper's system
under a rig's 1 kHz loop, the config's own episode and the actions in N m and N; ``balance`` is
sized for a learner: a 10 ms control period and 3 s episodes (300 steps, within a discount of
0.99's horizon), actions normalised to [-1, 1] over bounds of 1 N m and 10 N (where the config
sets none; the LQR needs at most 0.75 N m and 5.9 N from the scorecard's corners), float32
spaces and a bounded reward (an alive bonus less the upright error). Every option given overrides its preset's value.

- Control period: one environment step is one control period. ``control_period_s`` None: a
  config whose `simulation.control_period_s` is the shipped default's 0.1 ms (a rate for the
  paper's continuous laws, no policy rate) steps at DEFAULT_CONTROL_PERIOD_S, the rig's 1 kHz;
  any other period is kept. The plant still steps at `simulation.dt_s`.
- Episode: ``episode_s`` s (None: the config's `simulation.duration_s`), whole control periods.
- Action [tau2, f5]: the command in N m and N, or with ``normalised_actions`` that command
  divided by the action bounds (a Box of [-1, 1]). The bounds are ``action_bounds`` if given, else
  the config's actuator saturation (`simulation.tau2_max_Nm`, `simulation.f5_max_N`), else the
  preset's; the env applies them as the rig's saturation, so the config it runs (`task.config`)
  carries them.
- Observation: what the rig measures, y = [theta2, s5, alpha, beta] after noise and quantisation,
  then the rates the config's `sensors.velocity_source` gives (dynamics.STATE_NAMES order, SI), as
  ``dtype`` (float64 or float32).
- Reward per step: -T [(x' - x_e)^T Q (x' - x_e) + u^T R u], x' the true state at the end of the
  step, u the command applied over it in N m and N (after delay, slew limit and saturation), Q and
  R the weights of the first registered design that minimises a quadratic cost (its spec's
  quadratic_cost: the LQR's lqr.rho, lqr.gamma, eq 18) unless given, T the control period; a step
  that ends the episode with `fell`, `left_workspace` or `diverged` also pays
  ``termination_penalty`` (per s) times the time the episode had left (the same returns, but for
  a constant, as an alive bonus of that rate). None: the largest cost rate of a running episode
  (both angles at the fall angle, both actuators at their bounds), so surviving longer always
  pays while the angles and efforts stay within those (the cost alone would be least for an episode
  that ends at once).
- Reward with ``alive_bonus`` b (per s): T [b - min(c, b)], c the cost rate above, and no fall
  penalty unless given: dense and bounded in [0, T b], so a step survived always pays. The balance
  task's b is BALANCE_ALIVE_BONUS and its c the upright error alone, b [(alpha/a_f)^2 + (beta/a_f)^2]
  (a_f the fall angle: `upright_weights`), whatever the bounds. Under the LQR's cost (which has no
  bound and charges the crank's rate and the effort), PPO learnt to stop acting: doing nothing falls
  in 0.6 s at a return of -5.8, exploring costs down to -288, and no policy of 300k steps balanced
  (docs/gymnasium.md).
- Episode draws (`draw_episode`): the initial tilt, alpha_0 and beta_0 each uniform in
  +- initial_tilt_deg; with plant_spread > 0 the plant-mismatch factors of `randomised_parameters`
  (the benchmark's parameters by default) each uniform in 1 +- spread, as the benchmark's Monte
  Carlo draws them, drawn again where the loop cannot close at x_e; and the seed of the episode's
  actuator and measurement noise. `reset(options=...)` may fix any of them.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spatialpend_cli import config as config_module, sim
from spatialpend_cli.config.sections import MISMATCH_PARAMETERS
from spatialpend_cli.model import dynamics

DEFAULT_CONTROL_PERIOD_S = 1e-3
DEFAULT_TILT_DEG = 3.0
BALANCE_ALIVE_BONUS = 2.0         # 1/s: above the balance task's largest running cost rate of the LQR (0.55)
OPTION_KEYS = ("alpha0_deg", "beta0_deg", "plant_factors", "noise_seed")
DTYPES = ("float64", "float32")
RUNNING = sim.RUNNING
ENDS_EPISODE = np.isin(np.arange(len(sim.STATUSES) + 1) + RUNNING, [sim.STATUS_CODES[s] for s in sim.ENDING_STATUSES])
_MAX_PLANT_DRAWS = 100


@dataclass(frozen=True)
class TaskPreset:
    """A named task's options (module docstring); None where the config decides."""

    control_period_s: float | None
    episode_s: float | None
    action_bounds: tuple[float, float]      # N m, N: where the config sets no saturation
    normalised_actions: bool
    dtype: str
    termination_penalty: float | None
    alive_bonus: float | None
    upright_reward: bool                    # the cost of upright_weights, else the LQR's (quadratic_cost)


TASKS = {
    "paper": TaskPreset(None, None, (10.0, 50.0), False, "float64", None, None, False),
    "balance": TaskPreset(1e-2, 3.0, (1.0, 10.0), True, "float32", 0.0, BALANCE_ALIVE_BONUS, True),
}


@dataclass(frozen=True)
class Episode:
    """What one episode starts from: the state x0 (8,), the plant-mismatch factors and the noise seed."""

    x0: np.ndarray
    plant_factors: dict
    noise_seed: int


@dataclass(frozen=True)
class RigTask:
    """A config made ready for a policy (module docstring): the config it runs, its settings, the
    action bounds, the spaces' form and the reward's weights."""

    name: str
    config: config_module.Config
    settings: sim.SimulationSettings
    action_bound: np.ndarray          # (2,) [tau2_max, f5_max]
    normalised_actions: bool
    dtype: str
    Q: np.ndarray                     # (8, 8)
    R: np.ndarray                     # (2, 2)
    termination_penalty: float
    initial_tilt_deg: float
    plant_spread: float
    randomised_parameters: tuple[str, ...]
    alive_bonus: float | None = None
    x_e: np.ndarray = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "x_e", dynamics.equilibrium_state(self.config.equilibrium_q()))

    @property
    def period(self) -> float:
        return self.settings.control_steps * self.settings.dt

    @property
    def max_episode_steps(self) -> int:
        return -(-self.settings.n_steps // self.settings.control_steps)

    def commands(self, actions: np.ndarray) -> np.ndarray:
        """The commands (N m, N) of checked actions (the action bounds' units where normalised)."""
        return actions * self.action_bound if self.normalised_actions else actions

    def outcomes(self, code: np.ndarray, k: np.ndarray, x_next: np.ndarray, applied: np.ndarray,
                 stepped: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(u, terminated, truncated, rewards) of one step of n runs: their status codes, steps since their start
        and states after the step, the commands applied over it (n, 2); for the runs marked in `stepped`, u is
        that command, terminated whether the status ends the episode, truncated whether it is out of time
        instead, and the reward the module docstring's; 0, False, False, 0 in the other rows. One compiled call
        (step_outcomes; an env's EpisodeBatch makes it into arrays of its own)."""
        n = len(code)
        out = (np.empty((n, dynamics.N_U)), np.empty(n, dtype=bool), np.empty(n, dtype=bool), np.empty(n))
        compiled_step_outcomes()(np.asarray(code, dtype=np.int64), np.asarray(k, dtype=np.int64),
                                 np.asarray(x_next, dtype=float), np.asarray(applied, dtype=float),
                                 np.asarray(stepped, dtype=bool), *self.outcome_constants, *out)
        return out

    @functools.cached_property
    def outcome_constants(self) -> tuple:
        """step_outcomes' arguments that are the task's own."""
        return (ENDS_EPISODE, self.settings.n_steps, self.settings.dt, self.x_e, self.Q, self.R, self.period,
                np.nan if self.alive_bonus is None else self.alive_bonus, self.termination_penalty)

    def draw_episode(self, rng: np.random.Generator, options: Mapping | None = None) -> Episode:
        """The start of an episode from `rng` (module docstring); `options` fixes any of OPTION_KEYS.

        The draws are made in one order whatever the options fix, so a seed gives the same
        episode in a single env and in a sub-environment of the vector env."""
        options = dict(options or {})
        unknown = set(options) - set(OPTION_KEYS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)} (one of {', '.join(OPTION_KEYS)})")
        tilt = rng.uniform(-self.initial_tilt_deg, self.initial_tilt_deg, 2)
        factors = self._draw_factors(rng)
        seed = int(rng.integers(0, 2**31))
        alpha0, beta0 = (float(options.get(key, value)) for key, value in zip(("alpha0_deg", "beta0_deg"), tilt))
        factors = dict(options.get("plant_factors", factors))
        unknown = set(factors) - set(MISMATCH_PARAMETERS)
        if unknown:
            raise ValueError(f"unknown plant factor(s) {sorted(unknown)} (one of {', '.join(MISMATCH_PARAMETERS)})")
        x0 = self.x_e.copy()
        x0[2] += np.deg2rad(alpha0)
        x0[3] += np.deg2rad(beta0)
        return Episode(x0, factors, int(options.get("noise_seed", seed)))

    def _draw_factors(self, rng: np.random.Generator) -> dict:
        if self.plant_spread == 0:
            return {}
        model, q_e = self.config.plant_params(), np.asarray(self.config.equilibrium_q())
        for _ in range(_MAX_PLANT_DRAWS):
            values = 1.0 + self.plant_spread * rng.uniform(-1.0, 1.0, len(self.randomised_parameters))
            factors = dict(zip(self.randomised_parameters, values.tolist()))
            if dynamics.configuration_valid(q_e, dynamics.scaled_plant(model, factors)):
                return factors
        raise ValueError(f"plant_spread {self.plant_spread:g}: no plant of {_MAX_PLANT_DRAWS} draws closes its loop at x_e")

    def plant(self, factors: Mapping) -> dynamics.PlantParams:
        """The plant an episode integrates: the config's simulated plant times the episode's factors."""
        return dynamics.scaled_plant(sim.simulated_plant(self.config), factors)


def step_outcomes(code, k, x_next, applied, stepped, ends_episode, n_steps, dt, x_e, Q, R, period, alive_bonus,
                  termination_penalty, u, terminated, truncated, rewards):
    """RigTask.outcomes into (u, terminated, truncated, rewards), a loop over the runs (compiled: a step's
    bookkeeping then costs a fraction of its kernel period, not numpy's calls); ends_episode indexed by status
    code - sim.RUNNING; alive_bonus NaN: none."""
    for r in range(code.shape[0]):
        ended = stepped[r] and ends_episode[code[r] - RUNNING]
        terminated[r] = ended
        truncated[r] = stepped[r] and not ended and k[r] >= n_steps
        if not stepped[r]:
            u[r, 0], u[r, 1], rewards[r] = 0.0, 0.0, 0.0
            continue
        u[r, 0], u[r, 1] = applied[r, 0], applied[r, 1]
        cost = 0.0
        for i in range(x_e.shape[0]):
            for j in range(x_e.shape[0]):
                cost += (x_next[r, i] - x_e[i]) * Q[i, j] * (x_next[r, j] - x_e[j])
        for i in range(2):
            for j in range(2):
                cost += u[r, i] * R[i, j] * u[r, j]
        if not math.isnan(alive_bonus):
            cost = min(cost, alive_bonus) - alive_bonus
        time_left = max(n_steps - k[r], 0) * dt
        rewards[r] = -period * cost - (termination_penalty * time_left if ended else 0.0)


@functools.cache
def compiled_step_outcomes():
    """step_outcomes compiled (numba on first use, cached on disk: importing the envs does not import numba)."""
    from numba import njit

    return njit(cache=True, error_model="numpy")(step_outcomes)


def quadratic_cost(cfg) -> tuple[np.ndarray, np.ndarray]:
    """(Q, R) of the first registered controller whose design minimises a quadratic cost (module docstring)."""
    from spatialpend_cli.control import CONTROLLERS

    return next(spec.quadratic_cost(cfg) for spec in CONTROLLERS.values() if spec.quadratic_cost is not None)


def upright_weights(alive_bonus: float, fall_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """(Q, R) of the cost rate alive_bonus [(alpha/fall_angle)^2 + (beta/fall_angle)^2]: the pendulum's angles
    alone, an angle at the fall angle costing the whole bonus (module docstring)."""
    Q = np.zeros((dynamics.N_X, dynamics.N_X))
    Q[2, 2] = Q[3, 3] = alive_bonus / fall_angle**2
    return Q, np.zeros((dynamics.N_U, dynamics.N_U))


def _resolved_config(config, overrides: Sequence[str]) -> config_module.Config:
    """A Config from a Config, a path or a shipped config's name (config.config_file), or None: the default."""
    if config is None or isinstance(config, (str, Path)):
        path = config_module.DEFAULT_CONFIG if config is None else config_module.config_file(config)
        return config_module.load_config(path, list(overrides))
    return config_module.with_overrides(config, list(overrides), "env config") if overrides else config


def _finite_at_least(name: str, value, low: float, strict: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(number) or number < low or (strict and number == low):
        raise ValueError(f"{name} must be finite and {'>' if strict else '>='} {low:g}, got {value!r}")
    return number


def rig_task(config=None, overrides: Sequence[str] = (), *, task: str = "paper", control_period_s: float | None = None,
             episode_s: float | None = None, action_bounds: Sequence[float] | None = None,
             normalised_actions: bool | None = None, dtype: str | None = None,
             initial_tilt_deg: float = DEFAULT_TILT_DEG, plant_spread: float = 0.0,
             randomised_parameters: Sequence[str] = MISMATCH_PARAMETERS, reward_weights=None,
             termination_penalty: float | None = None, alive_bonus: float | None = None) -> RigTask:
    """The RigTask `task` (a name of TASKS) of `config` (a path, a shipped config's name, a Config or None for
    the default) with `overrides` (--set style) applied, the preset's options replaced by those given;
    ValueError (config.ConfigError for the config) naming what is out of range."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r} (one of {', '.join(TASKS)})")
    preset = TASKS[task]
    cfg = _resolved_config(config, overrides)
    shipped = config_module.load_config().simulation.control_period_s
    s = cfg.simulation
    control_period_s = preset.control_period_s if control_period_s is None else control_period_s
    if control_period_s is None:
        control_period_s = DEFAULT_CONTROL_PERIOD_S if s.control_period_s == shipped else s.control_period_s
    if action_bounds is None:
        bounds = [preset.action_bounds[0] if s.tau2_max_Nm is None else s.tau2_max_Nm,
                  preset.action_bounds[1] if s.f5_max_N is None else s.f5_max_N]
    elif len(action_bounds) != 2:
        raise ValueError(f"action_bounds must be (tau2 N m, f5 N), got {action_bounds!r}")
    else:
        bounds = [_finite_at_least(f"action_bounds[{i}]", b, 0.0, strict=True) for i, b in enumerate(action_bounds)]
    episode_s = preset.episode_s if episode_s is None else _finite_at_least("episode_s", episode_s, 0.0, strict=True)
    update = {"control_period_s": control_period_s, "tau2_max_Nm": bounds[0], "f5_max_N": bounds[1]}
    cfg = config_module.with_sections(cfg, {"simulation": update | ({} if episode_s is None else
                                                                   {"duration_s": episode_s})}, "env config")
    dtype = preset.dtype if dtype is None else str(dtype)
    if dtype not in DTYPES:
        raise ValueError(f"dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
    initial_tilt_deg = _finite_at_least("initial_tilt_deg", initial_tilt_deg, 0.0)
    termination_penalty = preset.termination_penalty if termination_penalty is None else _finite_at_least(
        "termination_penalty", termination_penalty, 0.0)
    alive_bonus = preset.alive_bonus if alive_bonus is None else _finite_at_least("alive_bonus", alive_bonus, 0.0, strict=True)
    if not 0 <= plant_spread <= 0.9:
        raise ValueError(f"plant_spread must be within [0, 0.9], got {plant_spread!r}")
    unknown = set(randomised_parameters) - set(MISMATCH_PARAMETERS)
    if unknown:
        raise ValueError(f"unknown randomised parameter(s) {sorted(unknown)} (one of {', '.join(MISMATCH_PARAMETERS)})")
    if reward_weights is not None:
        Q, R = map(np.asarray, reward_weights)
    elif preset.upright_reward:
        Q, R = upright_weights(alive_bonus, np.deg2rad(cfg.simulation.fall_angle_deg))
    else:
        Q, R = quadratic_cost(cfg)
    if Q.shape != (dynamics.N_X, dynamics.N_X) or R.shape != (dynamics.N_U, dynamics.N_U):
        raise ValueError(f"reward_weights: Q must be 8 x 8 and R 2 x 2, got {Q.shape} and {R.shape}")
    settings, bound = sim.settings_from_config(cfg), np.array(bounds, dtype=float)
    if settings.n_steps % settings.control_steps:
        raise ValueError(f"simulation.duration_s = {cfg.simulation.duration_s:g} s is not a whole number of control "
                         f"periods of {control_period_s:g} s (an episode is whole environment steps)")
    if termination_penalty is None:               # the largest running cost rate (module docstring)
        fallen = np.zeros(dynamics.N_X)
        fallen[2:4] = settings.fall_angle
        termination_penalty = fallen @ Q @ fallen + bound @ R @ bound
    normalised = preset.normalised_actions if normalised_actions is None else bool(normalised_actions)
    return RigTask(task, cfg, settings, bound, normalised, dtype, np.array(Q, dtype=float), np.array(R, dtype=float),
                   float(termination_penalty), initial_tilt_deg, float(plant_spread), tuple(randomised_parameters),
                   alive_bonus)
