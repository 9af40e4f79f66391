"""Controllers, by name: ``lqr``, ``lqg`` (section 3.2), ``sosmc`` (section 3.1), ``none``.

Every controller follows control.base.Controller and is built from a Config with
``build_controller(name, cfg)``.
"""
from __future__ import annotations

from spatialpend_cli.control.base import Controller
from spatialpend_cli.control.lqg import LQG, LQR
from spatialpend_cli.control.open_loop import ZeroInput
from spatialpend_cli.control.sosmc import TwistingSOSMC

CONTROLLERS = {"lqr": LQR, "lqg": LQG, "sosmc": TwistingSOSMC, "none": ZeroInput}


def build_controller(name: str, cfg) -> Controller:
    """The controller called `name`, designed from `cfg` (ValueError for an unknown name)."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r} (one of {', '.join(CONTROLLERS)})") from None
    return cls.from_config(cfg)


__all__ = ["CONTROLLERS", "Controller", "build_controller", "LQR", "LQG", "TwistingSOSMC", "ZeroInput"]
