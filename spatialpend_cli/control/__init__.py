"""Controllers, by name: ``lqr``, ``lqg`` (section 3.2), ``sosmc`` (section 3.1), ``none``, and any
controller from outside the package (control/registry.py: ``package.module:Class``,
``path/to/file.py:Class``, the entry-point group ``spatialpend.controllers``, and ``export:FOLDER``,
a law `spatialpend export` wrote, run back through its C code).

Every controller follows control.base.Controller and is built from a Config with
``build_controller(name, cfg)``. CONTROLLERS maps each name to its registry.ControllerSpec: its
class, the config sections it reads, the keys that make two runs share a design, its label, its
rig designs and its hooks (the sampled linear loop, a Lyapunov candidate, its quadratic cost, what
MuJoCo does not model, whether it reads sensors.velocity_source, its law in C, the numbers `tune` searches). The config's
sections, the mixed batches' keys, the report's cache keys, the figure labels, the rig sweeps'
designs, the advisories, the region-of-attraction candidates, the env's reward and the export are
all read from it; nothing outside this package names a controller (the paper's own experiments
name the paper's two, through model/paper.py). A new controller is one module, one line in
built_in.BUILT_IN and its name in BUILT_IN_NAMES.

This module itself loads nothing: the built-ins' names are here, so that what only names them (the
command line's help, the sweep specs' default ``controllers:``) loads no controller; every other name
(CONTROLLERS, build_controller, the classes, ...) is built_in.py's, imported the first time it is asked for.
"""
from __future__ import annotations

import importlib

BUILT_IN_NAMES = ("lqr", "lqg", "sosmc", "none")   # built_in.BUILT_IN's, in its order (tests/test_startup.py)
OPEN_LOOP = "none"                                  # the zero command: no feedback law
FEEDBACK_BUILT_INS = tuple(name for name in BUILT_IN_NAMES if name != OPEN_LOOP)
"""The built-in feedback laws in registry order: every default ``controllers:`` list but the paper's experiments'."""

_HOME = {   # every other name -> the module of this package that holds it
    **dict.fromkeys(("BUILT_IN", "CONTROLLERS", "build_controller", "controller_label", "resolve_controller"), "built_in"),
    **dict.fromkeys(("CompiledLaw", "Controller", "QuadraticCandidate", "Tunable"), "base"),
    **dict.fromkeys(("ControllerError", "ControllerSpec", "entry_points"), "registry"),
    "ZeroInput": "open_loop",
    **dict.fromkeys(("KalmanConfig", "LQG", "LQR", "LQRConfig"), "lqg"),
    **dict.fromkeys(("SOSMCConfig", "TwistingSOSMC"), "sosmc"),
    "Policy": "policy",
    "NetworkPolicy": "network",
}


def __getattr__(name: str):
    """Every other name, loaded on first use (module docstring)."""
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)


__all__ = ["BUILT_IN", "BUILT_IN_NAMES", "CONTROLLERS", "CompiledLaw", "Controller", "ControllerError",
           "ControllerSpec", "FEEDBACK_BUILT_INS", "KalmanConfig", "LQG", "LQR", "LQRConfig",
           "NetworkPolicy", "OPEN_LOOP", "Policy", "QuadraticCandidate", "SOSMCConfig", "Tunable", "TwistingSOSMC",
           "ZeroInput",
           "build_controller", "controller_label", "entry_points", "resolve_controller"]
