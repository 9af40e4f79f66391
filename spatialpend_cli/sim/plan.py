"""What one batch runs: per run its controller, control period, rig, plant and disturbances (the Plan), and
the settings every run of a batch shares; plans from configs.

A batch's runs share the simulation settings (time step, duration, recording, fall and settle rules,
saturation) and may differ in their disturbances, their plant (a config's `plant_mismatch`), and, in
a mixed batch (the rig sweeps' bisection rounds), their controller's design, control period and rig:
runs that agree on controller_key share one controller, designed from the first of them; each keeps
its own control period and rig (sensors, actuators).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np

from spatialpend_cli.model import dynamics
import spatialpend_cli.sim.rig as rig_model
from spatialpend_cli.sim.disturbances import Disturbances, disturbances_from_configs
from spatialpend_cli.sim.outcome import whole_steps


@dataclass(frozen=True)
class SimulationSettings:
    """What every run of a batch shares (SI), with one control period and rig. u_max is inf where there is
    no saturation."""

    dt: float
    n_steps: int
    control_steps: int             # zero-order hold: the law is evaluated every this many steps
    record_stride: int             # record every this many steps
    fall_angle: float
    settle_tolerance: float
    settle_window: float
    u_max: np.ndarray              # (2,) [tau2_max, f5_max]
    s5_range: tuple[float, float]
    rig: rig_model.RigSettings     # one row: encoders, rates, delay, rate limit, lag (rig.py)

    @property
    def duration(self) -> float:
        return self.n_steps * self.dt

    @property
    def period(self) -> float:
        return self.control_steps * self.dt

    def stabilised_definition(self) -> str:
        return (f"no fall (|alpha|, |beta| <= {np.rad2deg(self.fall_angle):g} deg), s5 within "
                f"[{self.s5_range[0] * 1e3:g}, {self.s5_range[1] * 1e3:g}] mm for the whole run, and both "
                f"|alpha|, |beta| <= {np.rad2deg(self.settle_tolerance):g} deg over the last "
                f"{self.settle_window:g} s of the {self.duration:g} s run")


def settings_from_config(cfg) -> SimulationSettings:
    """SimulationSettings from the `simulation`, `mechanism`, `sensors` and `actuators` sections.

    ValueError if the duration or the control period is not a whole number of steps dt; the
    record interval is rounded to whole steps.
    """
    s = cfg.simulation
    n_steps = whole_steps(s.duration_s, s.dt_s, "simulation.duration_s")
    u_max = np.array([np.inf if s.tau2_max_Nm is None else s.tau2_max_Nm,
                      np.inf if s.f5_max_N is None else s.f5_max_N])
    lo, hi = cfg.mechanism.s5_range_mm
    control_steps = whole_steps(s.control_period_s, s.dt_s, "simulation.control_period_s")
    return SimulationSettings(
        dt=s.dt_s, n_steps=n_steps, control_steps=control_steps,
        record_stride=min(n_steps, max(1, int(round(s.record_interval_s / s.dt_s)))),   # need not be exact
        fall_angle=np.deg2rad(s.fall_angle_deg), settle_tolerance=np.deg2rad(s.settle_tolerance_deg),
        settle_window=s.settle_window_s, u_max=u_max, s5_range=(lo * 1e-3, hi * 1e-3),
        rig=rig_model.rig_from_config(cfg, control_steps * s.dt_s))


def simulated_plant(cfg) -> dynamics.PlantParams:
    """The plant a run of `cfg` integrates: the model (cfg.plant_params()) scaled by its plant_mismatch factors."""
    return dynamics.scaled_plant(cfg.plant_params(), cfg.plant_mismatch.factors)


@dataclass(frozen=True)
class Plan:
    """What one batch runs (module docstring): the designs and the settings (control period, rig) its runs
    use, which of them each run uses, its plant (shared, or per run: dynamics.per_run_plant; the compiled
    engine also takes plant rows, model/dynamics_compiled.plant_rows) and its disturbances. The settings
    agree on everything but the control period and the rig."""

    controllers: tuple
    settings: tuple[SimulationSettings, ...]
    controller_of: np.ndarray      # (n,) index into controllers
    settings_of: np.ndarray        # (n,) index into settings
    plant: dynamics.PlantParams
    disturbances: Disturbances

    @staticmethod
    def single(controller, plant, settings: SimulationSettings, dist: Disturbances) -> "Plan":
        """Every run of `dist` with the one controller and settings."""
        zeros = np.zeros(dist.n_runs, dtype=int)
        return Plan((controller,), (settings,), zeros, zeros.copy(), plant, dist)

    @property
    def n_runs(self) -> int:
        return self.disturbances.n_runs

    @property
    def shared(self) -> SimulationSettings:
        """The settings every run shares (the first set's; their control period and rig are per run)."""
        return self.settings[0]

    @property
    def control_steps(self) -> np.ndarray:
        return np.array([s.control_steps for s in self.settings])[self.settings_of]

    @property
    def rig(self) -> rig_model.RigSettings:
        """The rig of every run, one row each."""
        return rig_model.RigSettings.stack([s.rig for s in self.settings]).take(self.settings_of)

    def parts(self) -> list[tuple[np.ndarray, "Plan"]]:
        """(rows, the plan of those rows) for each set of runs sharing controller and settings."""
        keys = self.controller_of * len(self.settings) + self.settings_of
        if np.all(keys == keys[0]):
            return [(np.arange(self.n_runs), self)]
        return [(rows, self.take(rows)) for key in dict.fromkeys(keys.tolist())
                for rows in [np.flatnonzero(keys == key)]]

    def take(self, rows: np.ndarray) -> "Plan":
        """The plan of runs `rows`, with only the designs and settings they use."""
        used_c, controller_of = np.unique(self.controller_of[rows], return_inverse=True)
        used_s, settings_of = np.unique(self.settings_of[rows], return_inverse=True)
        dist = Disturbances(**{f.name: getattr(self.disturbances, f.name)[rows] for f in fields(Disturbances)})
        plant = self.plant[rows] if isinstance(self.plant, np.ndarray) else self.plant.select(rows)
        return Plan(tuple(self.controllers[i] for i in used_c), tuple(self.settings[i] for i in used_s),
                    controller_of, settings_of, plant, dist)

    def fresh_state(self, layout, bank, measurement0: np.ndarray) -> np.ndarray:
        """The loop state (loop_state.LoopLayout) every run starts from at t = 0: the disturbances' x0, and
        the measurement y_0 = rig.measure(q_0, the first period's noise) starting the controllers' internal
        states and the rig's memory."""
        x0 = np.array(self.disturbances.x0, dtype=float)
        y0 = rig_model.measure(self.rig, x0[:, : dynamics.N_Q], measurement0)
        return layout.start(x0, bank.initial_internal(self.controller_of, y0), y0)



# ---------------------------------------------------------------------------------------------
# Plans from configs


PER_RUN_SECTIONS = frozenset({"disturbance", "plant_mismatch"})   # may differ between the runs of a batch


def batch_key(cfg) -> str:
    """What the runs of one batch must share: every config section but the per-run ones (the
    disturbance and the plant mismatch) and the output section, which no run reads."""
    return json.dumps(cfg.model_dump(mode="json", exclude={*PER_RUN_SECTIONS, "output"}), sort_keys=True)


def per_group_keys() -> dict:
    """Keys in which the runs of a mixed batch may differ beyond the disturbance: every registered controller's
    sections, the sensors, the actuators, the controller and the control period (each group of runs gets
    its own controller, designed from its config, control period and rig)."""
    from spatialpend_cli.control import CONTROLLERS

    sections = {name: True for spec in CONTROLLERS.values() for name in spec.sections}
    return {**sections, "sensors": True, "actuators": True, "simulation": {"controller", "control_period_s"}}


def controller_key(cfg) -> str:
    """What a controller's design reads (its spec's design_keys): runs that agree on it share one controller."""
    from spatialpend_cli.control import resolve_controller

    spec = resolve_controller(cfg.simulation.controller)
    data = {"controller": spec.name}
    for section, keys in spec.design_keys.items():
        values = getattr(cfg, section).model_dump(mode="json")
        data[section] = values if keys is True else {k: values[k] for k in keys}
    return json.dumps(data, sort_keys=True)


def shared_key(cfg) -> str:
    """What the runs of one mixed batch must share: batch_key without the per_group_keys."""
    exclude = {**dict.fromkeys(PER_RUN_SECTIONS, True), "output": True, **per_group_keys()}
    return json.dumps(cfg.model_dump(mode="json", exclude=exclude), sort_keys=True)


def plan_from_configs(configs: Sequence, mixed: bool = False) -> Plan:
    """The plan of one batched run of `configs`.

    Not mixed: the configs must agree on everything but PER_RUN_SECTIONS (batch_key); the controller is
    designed once from configs[0] (simulation.controller) on the model. Mixed: they may differ in
    per_group_keys() too; runs that agree on controller_key share one controller, designed from the
    first of them. Each run integrates its own plant, the model with its plant_mismatch factors.
    ValueError if the configs differ elsewhere or the time settings are not whole multiples of dt.
    """
    from spatialpend_cli.control import build_controller

    if not configs:
        raise ValueError("a batch needs at least one config")
    base = configs[0]
    key = shared_key if mixed else batch_key
    shared = key(base)
    for i, cfg in enumerate(configs[1:], start=1):
        if key(cfg) != shared:
            where = ("the disturbance and plant_mismatch sections and the controller, sensors and actuators settings"
                     if mixed else f"the {' and '.join(sorted(PER_RUN_SECTIONS))} sections")
            raise ValueError(f"config {i} differs from config 0 outside {where}")
    settings, designs = {}, {}      # batch_key -> (index, settings), controller_key -> (index, controller)
    settings_of, controller_of = np.empty(len(configs), dtype=int), np.empty(len(configs), dtype=int)
    for i, cfg in enumerate(configs):
        if (skey := batch_key(cfg)) not in settings:
            settings[skey] = (len(settings), settings_from_config(cfg))
        settings_of[i] = settings[skey][0]
        if (ckey := controller_key(cfg)) not in designs:
            designs[ckey] = (len(designs), build_controller(cfg.simulation.controller, cfg))
        controller_of[i] = designs[ckey][0]
    plant = dynamics.per_run_plant(simulated_plant(cfg) for cfg in configs)
    return Plan(tuple(c for _, c in designs.values()), tuple(s for _, s in settings.values()), controller_of,
                settings_of, plant, disturbances_from_configs(configs, np.asarray(base.equilibrium_q())))
