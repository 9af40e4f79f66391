"""A controller on the compiled engine: its compiled law (control.base.CompiledLaw), its packed data and
the kernel specialised to the law.

`compiled_form(controller)` is (kernel, data, flags, law) for a controller whose class has a
``compiled_law`` of its own (control/base.py), or None (the simulator then runs it on the numpy engine). The engine knows
nothing else of a controller: no names, no kinds, no fields.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from spatialpend_cli.control.base import compiled_law_of, has_compiled_law
import spatialpend_cli.engine.kernel as kernel   # the module alone: the package __init__ is not a dependency

_kernels: dict[int, tuple] = {}     # id(law) -> (law, its kernel); the law kept so its id stays its own


class CompiledForm(NamedTuple):
    """What the kernel runs a controller with."""

    advance: object              # kernel.kernel_for(law): the numba dispatcher
    data: tuple                  # law.pack(controller)
    flags: kernel.LawFlags
    law: object                  # the control.base.CompiledLaw


def kernel_of(law, engine_digest: str):
    """The kernel of `law`, made once per process."""
    entry = _kernels.get(id(law))
    if entry is None:
        entry = _kernels[id(law)] = (law, kernel.kernel_for(law, kernel.law_key(law, engine_digest)))
    return entry[1]


def compiled_form(controller, engine_digest: str) -> CompiledForm | None:
    """The controller's CompiledForm, or None if its class has no compiled law."""
    if not has_compiled_law(type(controller)):
        return None
    law = compiled_law_of(type(controller))
    n_internal = int(controller.n_internal)
    has_estimate = law.estimate is not None and controller.state_estimate(np.zeros((1, n_internal))) is not None
    flags = kernel.LawFlags(updates=law.update is not None and n_internal > 0
                            and bool(getattr(controller, "updates_internal", True)),
                            integrates=law.derivative is not None and n_internal > 0
                            and bool(getattr(controller, "integrates_internal", True)),
                            has_estimate=has_estimate)
    return CompiledForm(kernel_of(law, engine_digest), tuple(law.pack(controller)), flags, law)
