"""The protocol every controller follows, and the pieces they share.

A controller maps what it sees to the actuator command u = [tau2, f5] (dynamics.INPUT_NAMES).
It is evaluated at the control instants t_k = k T and its command is held until the next (the
rig in between: rig.py). It may carry an internal state z (the Kalman filter's estimate, eqs
22-24; the commands a delay-aware law still has in flight), with a continuous part the simulator
integrates inside the same RK4 step as the plant (eqs 28-30) and a discrete part that jumps at
the instants. A controller is a set of pure array functions:

    z_0   = initial_internal(y_0)                          # the internal state at t = 0
    z_k   = internal_update(y_k, c_k-1, u_k-1, z)          # at each instant t_k, k >= 1, before output
    c_k   = output(t_k, y_k, x_k, z_k)                     # (n, 2); NaN rows where the law is undefined
    dz/dt = internal_derivative(y, u, z)                   # between instants (n, n_internal)

y (n, 4) is the measured output [theta2, s5, alpha, beta] (dynamics.OUTPUT_NAMES, after encoder
quantisation) and x (n, 8) the full state as a full-state controller sees it (the measured
positions and the rates of sensors.velocity_source). Output-feedback controllers read only y.
In internal_update, c_k-1 is the command the law computed at the previous instant and u_k-1 the
command applied to the plant over [t_k-1, t_k) (after delay, rate limit and saturation); in
internal_derivative, y is the measurement at the stage's state (with the held noise, quantised)
and u the applied command. A continuous design leaves internal_update the identity, a discrete
one leaves internal_derivative zero. A NaN row of u means the law cannot be evaluated there (a
near-singular M_pa or M_pp); the simulator ends that run as ``left_workspace``.

The compiled engine (sim/compiled_engine.py, sim/kernel.py) runs a controller whose class has a ``compiled_law``: its CompiledLaw,
a function returning it, or ``"package.module:NAME"`` naming it (imported when first run, so
the controller's module need not import numba): the same law for one run at a time, as numba-compiled functions (njit,
``inline="always"``) on its packed data, a tuple of arrays and numbers that `pack(controller)`
makes once per batch:

    output(data, t, y, x, z, out)              # c_k into out (2,), NaN where undefined
    update(data, y, command, applied, z)       # z in place at t_k, k >= 1 (None: the identity)
    derivative(data, y, u, z, out)             # dz/dt into out (n_internal,) (None: zero)
    estimate(data, z, out)                     # the state estimate into out (8,) (None: keeps none)

with the arguments of the numpy contract for one run (y (4,), x (8,), z (n_internal,)). The
initial internal state is the numpy `initial_internal` (once per batch). The kernel is compiled
once per CompiledLaw (about 10 s) and kept in numba's on-disk cache; a class without
compiled_law runs on the numpy engine.
"""
from __future__ import annotations

import importlib
import warnings
from typing import Callable, NamedTuple, Protocol, TypeVar

import numpy as np

Design = TypeVar("Design")


class Controller(Protocol):
    """What the simulator needs from a controller (see the module docstring)."""

    name: str
    n_internal: int
    # optional: integrates_internal = False says internal_derivative is zero (a discrete design), so a
    # batch of several controllers need not call it; updates_internal = False says internal_update is the
    # identity (a continuous design), so the compiled engine skips it

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        """Internal state at t = 0, shape (n, n_internal), from the first measurement y0."""

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        """Actuator command u (n, 2)."""

    def internal_update(self, y: np.ndarray, command: np.ndarray, applied: np.ndarray,
                        internal: np.ndarray) -> np.ndarray:
        """The internal state after the jump at a control instant t_k, k >= 1 (identity if none)."""

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        """Time derivative of the internal state (n, n_internal) between control instants."""

    def state_estimate(self, internal: np.ndarray) -> np.ndarray | None:
        """The controller's estimate of the full state (n, 8), or None if it keeps none."""

    def design(self) -> dict:
        """The designed quantities (gains, closed-loop eigenvalues) as plain lists and floats."""


class CompiledLaw(NamedTuple):
    """A controller's law for the compiled engine (module docstring); the functions numba dispatchers."""

    pack: Callable                       # controller -> data (a tuple of arrays and numbers)
    output: Callable
    update: Callable | None = None
    derivative: Callable | None = None
    estimate: Callable | None = None


class Tunable(NamedTuple):
    """One number of a controller's config that `spatialpend tune` may search (registry.ControllerSpec.tunables).

    name: the config key, ``section.key``, with ``[i]`` for entry i of a list key (``sosmc.Q1[0]``: Q1 on
    alpha); low, high: the range searched, in the key's own unit; log: searched on a log scale (then low > 0).
    """

    name: str
    low: float
    high: float
    log: bool = True


class QuadraticCandidate(NamedTuple):
    """V(xi) = xi^T P xi, a Lyapunov candidate a design offers (registry.ControllerSpec.lyapunov_candidate)."""

    P: np.ndarray       # symmetric, on the loop state of roa/certify.py (used there where its size fits)
    source: str         # its name in roa's tables ("riccati": the LQR's Riccati solution)


LAW_METHODS = ("initial_internal", "output", "internal_update", "internal_derivative", "state_estimate")


def own_law_attribute(cls: type, attribute: str):
    """`cls`'s `attribute` if it describes the class's own law, else None: a subclass that changes a method
    of the numpy law without declaring the attribute again has none (its parent's would describe another law)."""
    for klass in cls.__mro__:
        if attribute in vars(klass):
            return getattr(cls, attribute)
        if any(name in vars(klass) for name in LAW_METHODS):
            return None
    return None


def has_compiled_law(cls: type) -> bool:
    """True if `cls` has a compiled law that is its own (own_law_attribute: a subclass that changes the numpy
    law without giving its own compiled_law has none, its compiled law would be its parent's)."""
    return own_law_attribute(cls, "compiled_law") is not None


def compiled_law_of(cls: type) -> CompiledLaw:
    """The class's CompiledLaw (its ``compiled_law``: the law, a function returning it, or "module:NAME")."""
    law = cls.compiled_law
    if isinstance(law, str):
        module, _, name = law.partition(":")
        return getattr(importlib.import_module(module), name)
    return law if isinstance(law, CompiledLaw) else law()


class StatelessController:
    """Mixin for controllers without internal state."""

    n_internal = 0

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        return np.zeros((y0.shape[0], 0))

    def internal_update(self, y: np.ndarray, command: np.ndarray, applied: np.ndarray,
                        internal: np.ndarray) -> np.ndarray:
        return internal

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return np.zeros((y.shape[0], 0))

    def state_estimate(self, internal: np.ndarray) -> None:
        return None


class DesignError(ValueError):
    """A controller that cannot be designed for a valid config; one line naming the part that failed
    (the design and the config keys it is made from) and why."""


def designed(part: str, design: Callable[[], Design], stabilises: Callable[[Design], bool]) -> Design:
    """``design()`` (a gain from a Riccati solver, say), or DesignError naming ``part`` where the solver
    fails or its result is not finite or does not stabilise (``stabilises``, the check of the result).

    The solver's numerical warnings (an overflow, "the QZ iteration failed") stay inside: the result
    is checked instead, so a design either holds or fails in one line, with no library warning on the way.
    """
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        try:
            result = design()
        except (ValueError, np.linalg.LinAlgError) as exc:
            reason = " ".join(str(exc).split())
            raise DesignError(f"{part}: the solver finds no stabilising solution ({reason})") from None
        if not all(np.all(np.isfinite(r)) for r in (result if isinstance(result, tuple) else (result,))):
            raise DesignError(f"{part}: the solver's gain is not finite") from None
        if not stabilises(result):
            raise DesignError(f"{part}: the solver's gain does not stabilise the linearised plant")
    return result
