"""The C form of a control law: what a controller's spec gives the exporter (export/__init__.py's contract).

A C form is a function ``c_form(controller, c) -> CLaw``: from the designed controller and a
:class:`CWriter` (the precision: its type, literals and math functions) it returns the law's
constant data, its internal state and the C statements of three functions, which the exporter
wraps into ``init``, ``update``, ``output`` and ``step`` (export/source.py). It raises
:class:`ExportError` (one line) for a design it cannot export, such as a continuous design.

The statements are the bodies of these functions, with these names in scope (``real`` is the
build's floating-point type, every array in SI units):

    init     state (P_state *), y0 (const real[4])          after every state field is set to zero
    update   state, y (const real[4]), command (const real[2], c_k-1)
             and applied (const real[2], u_k-1) when the law reads it (``reads_applied``)
    output   state (const P_state *), y (const real[4]), x (const real[8]), out (real[2])

``update`` is the jump of the internal state at t_k, k >= 1, before ``output`` computes c_k, as in
control/base.py. ``applied`` is what the actuators applied over [t_k-1, t_k): the exporter models it
from the law's own commands through the configured delay, rate limit and saturation (the firmware
knows no more), reading the delayed command from the law's own commands in flight where it keeps
them (``in_flight``). The constants are ``static const`` arrays named as given; the state fields are
``state->NAME[i]``. The internal state must be zero at the equilibrium (x = x_e at rest, the region
of attraction's fixed point: roa/loop.py) and in SI deviations; an estimate of the state kept as its
deviation from x_e is named by ``estimate_at`` (the simulator records it).

To reproduce a compiled law to the last bit, keep the order of its floating-point operations:
the same sums in the same order, ``a * a`` for numba's ``a ** 2``; numba's ``max(a, b)`` is
``b > a ? b : a``. Literals go through ``c.lit`` (a ``f`` suffix in the float build: a bare
double literal would make the float build compute in double) and math functions through ``c.fn``.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

PRECISIONS = ("double", "float")
MATH_FUNCTIONS = ("sin", "cos", "tan", "tanh", "cosh", "sinh", "exp", "log", "sqrt", "fabs", "atan2", "pow")
IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class ExportError(ValueError):
    """A controller or design that cannot be exported; the message is one line naming why."""


@dataclass(frozen=True)
class CArray:
    """A constant of the law: ``static const real NAME[...] = {...};`` (a scalar for shape ()), its unit
    and meaning in ``comment``."""

    name: str
    values: np.ndarray
    comment: str


@dataclass(frozen=True)
class StateField:
    """One field of the law's internal state: ``real NAME[size];``."""

    name: str
    size: int
    comment: str


@dataclass(frozen=True)
class CLaw:
    """A law in C (module docstring)."""

    description: str                          # one line: which law and design
    output: str                               # C statements of output
    constants: Sequence[CArray] = ()
    state: Sequence[StateField] = ()
    init: str = ""
    update: str = ""
    helpers: str = ""                         # static functions the bodies call, placed before them
    reads_applied: bool = False               # update reads applied (u_k-1)
    uses_math: bool = False                   # the code calls <math.h> (c.fn, NAN)
    estimate_at: int | None = None            # state offset of an estimate of x - x_e (8 values), if any
    in_flight: str | None = None              # a state field holding c_k-1-d .. c_k-2 when update starts (the
    # commands in flight, oldest first, 2 d values): the model of the actuators reads the delayed command there
    # instead of keeping a copy of its own
    notes: Sequence[str] = field(default_factory=tuple)   # lines for the README (what x must hold, ...)

    @property
    def n_state(self) -> int:
        return sum(f.size for f in self.state)


class CWriter:
    """What a C form writes with, for one precision: the type, literals, math functions, constants."""

    def __init__(self, precision: str):
        if precision not in PRECISIONS:
            raise ExportError(f"precision {precision!r}: one of {', '.join(PRECISIONS)}")
        self.precision = precision
        self.single = precision == "float"
        self.ctype = precision

    def lit(self, value: float) -> str:
        """``value`` as a C literal of the build's type (exact in double: the shortest round-trip decimal)."""
        value = float(value)
        if not math.isfinite(value):
            raise ExportError(f"a constant of the law is {value}: the exported law's data must be finite")
        if self.single:
            text = str(np.float32(value))
            text = text if any(ch in text for ch in ".en") else f"{text}.0"
            text += "f"
        else:
            text = repr(value)
        return f"({text})" if text.startswith("-") else text

    def fn(self, name: str) -> str:
        """The <math.h> function `name` for the build's type (tanh -> tanhf in single precision)."""
        if name not in MATH_FUNCTIONS:
            raise ValueError(f"unknown math function {name!r}")
        return f"{name}f" if self.single else name

    def nan(self) -> str:
        return "((real)NAN)"

    def array(self, name: str, values, comment: str) -> CArray:
        """A constant of the law (values finite; a scalar, a vector or a matrix)."""
        if not IDENTIFIER.fullmatch(name):
            raise ValueError(f"{name!r} is not a C identifier")
        values = np.asarray(values, dtype=float)
        if values.ndim > 2:
            raise ValueError(f"constant {name}: at most 2 dimensions, got {values.shape}")
        if values.size == 0:
            raise ValueError(f"constant {name}: empty (C has no zero-length arrays)")
        if not np.all(np.isfinite(values)):
            raise ExportError(f"constant {name} of the law is not finite: the exported law's data must be")
        return CArray(name, values.copy(), comment)

    def initializer(self, values: np.ndarray) -> str:
        """The C initializer of a constant's values (nested braces for a matrix)."""
        if values.ndim == 0:
            return self.lit(values)
        if values.ndim == 1:
            return "{" + ", ".join(self.lit(v) for v in values) + "}"
        rows = ",\n    ".join(self.initializer(row) for row in values)
        return "{\n    " + rows + "\n}"

    def declaration(self, constant: CArray) -> str:
        dims = "".join(f"[{n}]" for n in constant.values.shape)
        return (f"/* {constant.comment} */\n"
                f"static const real {constant.name}{dims} = {self.initializer(constant.values)};")
