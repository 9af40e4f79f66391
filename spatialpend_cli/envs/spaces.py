"""The spaces of the rig's environments and the check of the actions a policy hands them."""
from __future__ import annotations

import math

import numpy as np
from gymnasium import error, spaces

from spatialpend_cli.model import dynamics

from .task import RigTask


def observation_space(task: RigTask) -> spaces.Box:
    """[y, rates] in dynamics.STATE_NAMES order, SI, as the task's dtype; unbounded (theta2 is an angle of
    any turn, the rates have no limit of their own)."""
    return spaces.Box(-np.inf, np.inf, (dynamics.N_X,), dtype=task.dtype)


def action_space(task: RigTask) -> spaces.Box:
    """[tau2, f5] within the actuator limits (N m, N), or [-1, 1] where the task normalises its actions."""
    bound = (np.ones(dynamics.N_U) if task.normalised_actions else task.action_bound).astype(task.dtype)
    return spaces.Box(-bound, bound, dtype=task.dtype)


def checked_commands(actions, n: int | None, used: np.ndarray | None = None) -> np.ndarray:
    """`actions` as float64 commands, (2,) for n None, else (n, 2); gymnasium.error.InvalidAction if
    the shape is wrong or a value that will be used (the rows of the mask `used`; all by default) is
    not finite. Values beyond the bounds are the rig's to saturate, as a controller's command is."""
    try:
        commands = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error.InvalidAction(f"action {actions!r} is not an array of numbers ({exc})") from None
    shape = (dynamics.N_U,) if n is None else (n, dynamics.N_U)
    if commands.shape != shape:
        raise error.InvalidAction(f"action of shape {commands.shape}, expected {shape} ([tau2, f5] in N m, N)")
    if n is None and math.isfinite(commands[0]) and math.isfinite(commands[1]):
        return commands                         # a single env's step: the usual case, without numpy's reductions
    rows = commands.reshape(-1, dynamics.N_U)
    bad = ~np.isfinite(rows).all(axis=1) & (True if used is None else used)
    if bad.any():
        where = "" if n is None else f" of sub-environment(s) {np.flatnonzero(bad).tolist()}"
        raise error.InvalidAction(f"action{where} is not finite: {rows[bad].tolist()}")
    return commands
