"""Batches whose runs differ in controller, design, control period and rig (the rig sweeps' bisection rounds).

simulate.simulate_batch integrates such runs together when it is handed a control.bank.ControllerBank
and a simulate.RunPlan; this module builds both from configs. Runs that agree on controller_key share
one controller; each run keeps its own control period and rig (sensors, actuators).
"""
from __future__ import annotations

import json
from typing import Sequence

import numpy as np

from spatialpend_cli import rig
from spatialpend_cli.control import CONTROLLERS, build_controller, resolve_controller
from spatialpend_cli.control.bank import ControllerBank
from spatialpend_cli.model import dynamics
from spatialpend_cli.simulate import (
    PER_RUN_SECTIONS,
    BatchResult,
    NoiseStreams,
    RunPlan,
    batch_key,
    disturbances_from_configs,
    settings_from_config,
    simulate_batch,
    simulated_plant,
)


def per_group_keys() -> dict:
    """Keys in which the runs of one batch may differ beyond the disturbance: every registered controller's
    sections, the sensors, the actuators, the controller and the control period (each group of runs gets
    its own controller, designed from its config, control period and rig)."""
    sections = {name: True for spec in CONTROLLERS.values() for name in spec.sections}
    return {**sections, "sensors": True, "actuators": True, "simulation": {"controller", "control_period_s"}}


def controller_key(cfg) -> str:
    """What a controller's design reads (its spec's design_keys): runs that agree on it share one controller
    of the bank."""
    spec = resolve_controller(cfg.simulation.controller)
    data = {"controller": spec.name}
    for section, keys in spec.design_keys.items():
        values = getattr(cfg, section).model_dump(mode="json")
        data[section] = values if keys is True else {k: values[k] for k in keys}
    return json.dumps(data, sort_keys=True)


def shared_key(cfg) -> str:
    """What the runs of one simulate_groups call must share: batch_key without the PER_GROUP_KEYS."""
    exclude = {**dict.fromkeys(PER_RUN_SECTIONS, True), "output": True, **per_group_keys()}
    return json.dumps(cfg.model_dump(mode="json", exclude=exclude), sort_keys=True)


def simulate_groups(configs: Sequence, record: bool = True) -> BatchResult:
    """One batched run of `configs`, which may differ in simulate.PER_RUN_SECTIONS and in per_group_keys().

    Each run gets the control period and rig of its own config; runs that agree on controller_key
    share one controller, designed from the first of them (result.group indexes result.designs);
    all are integrated together. ValueError if the configs differ elsewhere (shared_key) or the
    time settings are not whole multiples of dt.
    """
    if not configs:
        raise ValueError("simulate_groups needs at least one config")
    base = configs[0]
    shared = shared_key(base)
    rigs, designs = {}, {}          # batch_key -> the runs' settings, controller_key -> its controller
    group, settings = np.empty(len(configs), dtype=int), []
    for i, cfg in enumerate(configs):
        if i and shared_key(cfg) != shared:
            raise ValueError(f"config {i} differs from config 0 outside the disturbance and plant_mismatch sections "
                             "and the controller, sensors and actuators settings")
        key = batch_key(cfg)
        if key not in rigs:
            rigs[key] = settings_from_config(cfg)
        settings.append(rigs[key])
        if (ckey := controller_key(cfg)) not in designs:
            designs[ckey] = (len(designs), build_controller(cfg.simulation.controller, cfg))
        group[i] = designs[ckey][0]
    controllers = [controller for _, controller in designs.values()]
    dist = disturbances_from_configs(configs, np.asarray(base.equilibrium_q()))
    plant = dynamics.per_run_plant(simulated_plant(cfg) for cfg in configs)
    if base.simulation.engine == "compiled":        # the compiled loop (engine/), one call per controller and rig
        from spatialpend_cli import engine
        fields = engine.simulate_groups(controllers, settings, group, plant, dist, NoiseStreams, record)
        if fields is not None:                      # None: no compiled form (the engine warned), run on numpy
            return BatchResult(**fields)
    plan = RunPlan(group, np.array([s.control_steps for s in settings]), rig.RigSettings.stack([s.rig for s in settings]))
    return simulate_batch(ControllerBank(controllers), plant, settings[0], dist, record=record, plan=plan)
