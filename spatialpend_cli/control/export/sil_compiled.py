"""The compiled law of an exported controller (export/sil.py): the kernel calls the C law itself.

numba calls a C function from compiled code through its address; the address is a number in the
law's packed data (not a constant of the compiled code), so the kernel is compiled once for every
export and kept in numba's on-disk cache like the built-in laws' (control/base.py, CompiledLaw).
The internal state z is the run's own (n_internal,) array, the C state struct's fields as float64,
which the shim converts in the build's precision: each run of a batch has its own struct, and the
C code keeps no state of its own (reentrant: the kernel's threads call it at once).
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.errors import TypingError
from numba.extending import intrinsic

from spatialpend_cli.control.base import CompiledLaw
from spatialpend_cli.model.dynamics_compiled import JIT


@intrinsic
def _call_c(typingctx, address, first, second, third, fourth):
    """address(first.data, second.data, third.data, fourth.data) for a C function of four double pointers;
    `fourth` may be None for a function of three. The arrays must be C-contiguous float64."""
    arrays = [a for a in (first, second, third, fourth) if not isinstance(a, types.NoneType)]
    for array in arrays:
        if not (isinstance(array, types.Array) and array.dtype == types.float64 and array.layout == "C"):
            raise TypingError(f"_call_c takes C-contiguous float64 arrays, not {array}")
    if not isinstance(address, types.Integer):
        raise TypingError(f"_call_c takes the function's address as an integer, not {address}")

    def codegen(context, builder, signature, args):
        pointer = ir.DoubleType().as_pointer()
        function_type = ir.FunctionType(ir.VoidType(), [pointer] * len(arrays))
        function = builder.inttoptr(args[0], function_type.as_pointer())
        data = [context.make_array(ty)(context, builder, value).data
                for ty, value in zip(signature.args[1:], args[1:]) if not isinstance(ty, types.NoneType)]
        builder.call(function, data)
        return context.get_dummy_value()

    return types.void(address, first, second, third, fourth), codegen


def pack_exported(controller) -> tuple:
    """(output address, update address, x_e, where the state holds an estimate (-1: none))."""
    library = controller.library
    at = -1 if controller.estimate_at is None else int(controller.estimate_at)
    return (int(library.output_address), int(library.update_address), np.ascontiguousarray(controller.x_eq), at)


@njit(inline="always", **JIT)
def exported_output(data, t, y, x, z, out):
    _call_c(data[0], z, y, x, out)


@njit(inline="always", **JIT)
def exported_update(data, y, command, applied, z):
    _call_c(data[1], z, y, command, None)


@njit(inline="always", **JIT)
def exported_estimate(data, z, out):
    x_eq, at = data[2], data[3]
    for i in range(8):
        out[i] = z[at + i] + x_eq[i]


EXPORTED_LAW = CompiledLaw(pack_exported, exported_output, update=exported_update, estimate=exported_estimate)
