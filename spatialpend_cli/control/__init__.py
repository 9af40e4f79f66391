"""Controllers, by name: ``lqr``, ``lqg`` (section 3.2), ``sosmc`` (section 3.1), ``none``, and any
controller from outside the package (control/registry.py: ``package.module:Class``,
``path/to/file.py:Class``, the entry-point group ``spatialpend.controllers``).

Every controller follows control.base.Controller and is built from a Config with
``build_controller(name, cfg)``. CONTROLLERS maps each name to its registry.ControllerSpec: its
class, the config sections it reads, the keys that make two runs share a design, its label and its
rig designs. The config's sections, the mixed batches' keys, the report's cache keys, the figure
labels and the rig sweeps' designs are all read from it. A new controller is one module and one
line in BUILT_IN. A spec's ``c_form`` names the law's C form (`spatialpend export`, export/cform.py),
``export:FOLDER`` an exported law run back as a controller (registry.py).
"""
from __future__ import annotations

from spatialpend_cli.control.base import CompiledLaw, Controller
from spatialpend_cli.control.lqg import LQG, LQR, KalmanConfig, LQRConfig
from spatialpend_cli.control.open_loop import ExternalCommand, ZeroInput
from spatialpend_cli.control.policy import Policy
from spatialpend_cli.control.registry import ControllerError, ControllerSpec, entry_points, resolve
from spatialpend_cli.control.sosmc import SOSMCConfig, TwistingSOSMC

_SAMPLED = {"simulation": ("control_period_s",), "sensors": ("delay_samples",)}   # a sampled design's period, delay
_LQ_DESIGNS = ("continuous", "discrete", "delay_aware")
_C_FORMS = "spatialpend_cli.export"      # the built-in laws' C forms (export/lqg.py, export/sosmc.py), by name

BUILT_IN = (
    ControllerSpec("lqr", LQR, {"lqr": LQRConfig}, {"lqr": True, **_SAMPLED}, "LQR",
                   {d: {"lqr": {"design": d}} for d in _LQ_DESIGNS}, c_form=f"{_C_FORMS}.lqg:lqr_c_form"),
    ControllerSpec("lqg", LQG, {"lqr": LQRConfig, "kalman": KalmanConfig}, {"lqr": True, "kalman": True, **_SAMPLED},
                   "LQG", {d: {"lqr": {"design": d}, "kalman": {"design": "continuous" if d == "continuous" else "discrete"}}
                           for d in _LQ_DESIGNS}, c_form=f"{_C_FORMS}.lqg:lqg_c_form"),
    ControllerSpec("sosmc", TwistingSOSMC, {"sosmc": SOSMCConfig}, {"sosmc": True}, "SOSMC",  # runs sampled as it is
                   c_form=f"{_C_FORMS}.sosmc:sosmc_c_form"),
    ControllerSpec("none", ZeroInput),
)

CONTROLLERS: dict[str, ControllerSpec] = {spec.name: spec for spec in BUILT_IN}
"""Every controller by name: the built-ins, and each one from outside once resolved."""


def resolve_controller(reference: str) -> ControllerSpec:
    """The spec of a registered name or a controller from outside (registry.resolve), registering it;
    ControllerError (one line naming it) if there is none."""
    return resolve(reference, CONTROLLERS)


def controller_label(name: str) -> str:
    """The controller's name in figures (its spec's label; the name itself for one not registered)."""
    try:
        return resolve_controller(name).label
    except ControllerError:
        return name


def build_controller(name: str, cfg) -> Controller:
    """The controller called `name`, designed from `cfg` (ControllerError, a ValueError, if there is none)."""
    return resolve_controller(name).build(cfg)


__all__ = ["BUILT_IN", "CONTROLLERS", "CompiledLaw", "Controller", "ControllerError", "ControllerSpec",
           "ExternalCommand", "KalmanConfig", "LQG", "LQR", "LQRConfig", "Policy", "SOSMCConfig", "TwistingSOSMC",
           "ZeroInput", "build_controller", "controller_label", "entry_points", "resolve_controller"]
