"""The built-in controllers' registry lines (BUILT_IN, in the order of control.BUILT_IN_NAMES) and the
registry itself (CONTROLLERS), with what looks a name up in it.

Each line is a registry.ControllerSpec: the name, the class, the config sections its design reads,
the keys that make two runs share a design, its label, its rig designs and its hooks (registry.py's
docstring), the hooks' functions beside the law in its module.
"""
from __future__ import annotations

from spatialpend_cli.control import lqg, sosmc
from spatialpend_cli.control.lqg import LQG, LQR, KalmanConfig, LQRConfig
from spatialpend_cli.control.open_loop import ZeroInput
from spatialpend_cli.control.registry import DEFAULT_DESIGN_KEYS, ControllerError, ControllerSpec, resolve
from spatialpend_cli.control.sosmc import SOSMCConfig, TwistingSOSMC

LQ_DESIGNS = ("continuous", "discrete", "delay_aware")
C_FORMS = "spatialpend_cli.control.export"   # the built-in laws' C forms, named (imported when exported)

BUILT_IN = (
    ControllerSpec("lqr", LQR, {"lqr": LQRConfig}, {"lqr": True, **DEFAULT_DESIGN_KEYS}, "LQR",
                   {d: {"lqr": {"design": d}} for d in LQ_DESIGNS},
                   sampled_linear_loop=LQR.sampled_linear_loop, lyapunov_candidate=LQR.lyapunov_candidate,
                   quadratic_cost=lqg.quadratic_cost, c_form=f"{C_FORMS}.lqg:lqr_c_form",
                   tunables=lqg.LQR_TUNABLES),
    ControllerSpec("lqg", LQG, {"lqr": LQRConfig, "kalman": KalmanConfig},
                   {"lqr": True, "kalman": True, **DEFAULT_DESIGN_KEYS}, "LQG",
                   {d: {"lqr": {"design": d}, "kalman": {"design": "continuous" if d == "continuous" else "discrete"}}
                    for d in LQ_DESIGNS},
                   sampled_linear_loop=LQG.sampled_linear_loop, quadratic_cost=lqg.quadratic_cost,
                   reads_velocity_source=False, c_form=f"{C_FORMS}.lqg:lqg_c_form",
                   tunables=lqg.LQR_TUNABLES + lqg.KALMAN_TUNABLES),
    ControllerSpec("sosmc", TwistingSOSMC, {"sosmc": SOSMCConfig}, {"sosmc": True}, "SOSMC",  # runs sampled as it is
                   c_form=f"{C_FORMS}.sosmc:sosmc_c_form", tunables=sosmc.SOSMC_TUNABLES),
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


def build_controller(name: str, cfg):
    """The controller called `name`, designed from `cfg` (ControllerError, a ValueError, if there is none)."""
    return resolve_controller(name).build(cfg)
