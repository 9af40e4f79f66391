"""The compiled laws of LQR and LQG (control/lqg.py for one run at a time, the same operations; the
contract: control/base.py, CompiledLaw). Imported by the compiled engine only (numba).

Internal states as in lqg.py: LQR [commands in flight (2 d)], LQG [x_hat - x_e (8), commands in
flight (2 d)]; the filter gain is K_f of eq 27 or the filter-form M of the discrete filter.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from spatialpend_cli.control.base import CompiledLaw
from spatialpend_cli.model.dynamics_compiled import JIT


def _held_gain(regulator) -> np.ndarray:
    """The feedback of the commands in flight (delay-aware designs), else none (2, 0)."""
    return np.zeros((2, 0)) if regulator.K_held is None else np.ascontiguousarray(regulator.K_held, dtype=float)


def _arrays(*values):
    return tuple(np.ascontiguousarray(v, dtype=float) for v in values)


@njit(inline="always", **JIT)
def _linear_command(K, K_held, x_eq, from_estimate, x, z, held_at, out):
    """c_k = -K_r (x - x_e) - K_held (commands in flight z[held_at:]), x - x_e the seen state's deviation
    (LQR) or the estimate z[:8] (LQG)."""
    n_held = K_held.shape[1]
    for i in range(2):
        acc = 0.0
        for j in range(8):
            acc += z[j] * K[i, j] if from_estimate else (x[j] - x_eq[j]) * K[i, j]
        held = 0.0
        for j in range(n_held):
            held += z[held_at + j] * K_held[i, j]
        out[i] = -acc - held if n_held else -acc


@njit(inline="always", **JIT)
def _shift_held(n_held, held_at, command, z):
    """c_k-1 joins the n_held / 2 commands in flight at z[held_at:] (the oldest leaves)."""
    if n_held:
        for j in range(held_at, held_at + n_held - 2):
            z[j] = z[j + 2]
        z[held_at + n_held - 2], z[held_at + n_held - 1] = command[0], command[1]


def pack_lqr(c) -> tuple:
    return (*_arrays(c.K_r), _held_gain(c), *_arrays(c.x_eq))


@njit(inline="always", **JIT)
def lqr_output(data, t, y, x, z, out):
    K, K_held, x_eq = data
    _linear_command(K, K_held, x_eq, False, x, z, 0, out)


@njit(inline="always", **JIT)
def lqr_update(data, y, command, applied, z):
    _shift_held(data[1].shape[1], 0, command, z)


def pack_lqg(c) -> tuple:
    discrete = c.filter_design == "discrete"
    Ad, Bd = (c.Ad, c.Bd) if discrete else (np.zeros((8, 8)), np.zeros((8, 2)))
    return (*_arrays(c.K_r), _held_gain(c.regulator), *_arrays(c.x_eq, c.A, c.B, c.K_f), discrete, *_arrays(Ad, Bd))


@njit(inline="always", **JIT)
def lqg_output(data, t, y, x, z, out):
    K, K_held, x_eq = data[0], data[1], data[2]
    _linear_command(K, K_held, x_eq, True, x, z, 8, out)


@njit(inline="always", **JIT)
def lqg_update(data, y, command, applied, z):
    """The discrete filter's predict x- = Ad x+ + Bd u_k-1 and correct x+ = x- + M (y_k - C x-), then the
    commands in flight shift (LQG.internal_update)."""
    K_held, x_eq, M, discrete, Ad, Bd = data[1], data[2], data[5], data[6], data[7], data[8]
    if discrete:
        predicted = np.empty(8)
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += Ad[i, j] * z[j]
            predicted[i] = acc + (Bd[i, 0] * applied[0] + Bd[i, 1] * applied[1])
        for i in range(8):
            acc = 0.0
            for j in range(4):
                acc += M[i, j] * ((y[j] - x_eq[j]) - predicted[j])
            z[i] = predicted[i] + acc
    _shift_held(K_held.shape[1], 8, command, z)


@njit(inline="always", **JIT)
def lqg_derivative(data, y, u, z, out):
    """d(x_hat)/dt of the continuous filter, eq 22: A x_hat + B u + K_f (y - C x_hat) (deviations); the
    commands in flight do not move between instants."""
    x_eq, A, B, K_f = data[2], data[3], data[4], data[5]
    for i in range(8):
        acc = 0.0
        for j in range(8):
            acc += A[i, j] * z[j]
        acc += B[i, 0] * u[0] + B[i, 1] * u[1]
        for j in range(4):
            acc += K_f[i, j] * ((y[j] - x_eq[j]) - z[j])
        out[i] = acc
    for i in range(8, z.shape[0]):
        out[i] = 0.0


@njit(inline="always", **JIT)
def lqg_estimate(data, z, out):
    """x_hat = x_e + z[:8]."""
    x_eq = data[2]
    for i in range(8):
        out[i] = z[i] + x_eq[i]


LQR_LAW = CompiledLaw(pack_lqr, lqr_output, update=lqr_update)
LQG_LAW = CompiledLaw(pack_lqg, lqg_output, update=lqg_update, derivative=lqg_derivative, estimate=lqg_estimate)
