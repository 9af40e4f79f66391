"""The compiled laws of the open-loop controllers (control/open_loop.py; the contract: control/base.py,
CompiledLaw). Imported by the compiled engine only (numba)."""
from __future__ import annotations

from numba import njit

from spatialpend_cli.control.base import CompiledLaw
from spatialpend_cli.model.dynamics_compiled import JIT


def pack_nothing(c) -> tuple:
    return (0.0,)


@njit(inline="always", **JIT)
def zero_output(data, t, y, x, z, out):
    out[0], out[1] = 0.0, 0.0


ZERO_LAW = CompiledLaw(pack_nothing, zero_output)
