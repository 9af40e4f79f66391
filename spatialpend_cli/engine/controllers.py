"""Compiled forms of the registered controllers: their designed arrays packed once, their laws in numba.

`compiled_form(controller)` packs a Python controller (control.CONTROLLERS) into ControllerData,
or returns None when its class has no compiled law (the simulator then runs it on the numpy
engine). The laws below restate control/lqg.py and control/sosmc.py for one state at a time,
with the same operations; tests/test_engine.py holds both engines to 1e-10.
A new compiled controller: a KIND code, a packing function in PACKERS, its law here and a branch
on its KIND in the kernel's control instant (and in `internal_derivative` / `state_estimate` if it
keeps a state).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from spatialpend_cli import dynamics
from spatialpend_cli.control import LQG, LQR, TwistingSOSMC, ZeroInput
from spatialpend_cli.engine.plant import JIT, PLANT_ROW_NAMES, mass_and_bias, plant_row

NONE, LQR_KIND, LQG_KIND, SOSMC_KIND = range(4)
COMPILED_COMBINATIONS = ("flat_output", "flat_angle_rate", "actuated_outer", "pendulum_only", "switching")
COMBINATION_CODES = {name: i for i, name in enumerate(COMPILED_COMBINATIONS)}   # sosmc.COMBINATIONS readings
FLAT_OUTPUT, FLAT_ANGLE_RATE, ACTUATED_OUTER, PENDULUM_ONLY, SWITCHING = range(len(COMPILED_COMBINATIONS))


class ControllerData(NamedTuple):
    """Everything a compiled law reads (unused fields are zero-filled, fixed shapes keep one signature)."""

    kind: int
    has_estimate: bool
    K_r: np.ndarray              # (2, 8) state feedback
    K_held: np.ndarray           # (2, 2 d) feedback of the commands in flight (delay-aware designs), else (2, 0)
    x_eq: np.ndarray             # (8,)
    A: np.ndarray                # (8, 8) continuous filter model
    B: np.ndarray                # (8, 2)
    K_f: np.ndarray              # (8, 4) filter gain: K_f of eq 27, or the filter-form M of the discrete filter
    discrete_filter: bool        # the estimate jumps at the control instants (filter form) instead of eq 22
    Ad: np.ndarray               # (8, 8) zero-order-hold model of the discrete filter
    Bd: np.ndarray               # (8, 2)
    gains: np.ndarray            # (8, 2) SOSMC Q1..Q4, then the lambda-scaled Ka1..Ka4 (diagonals)
    lean: np.ndarray             # (2, 2) G^-1 M_pa at x_e
    zeta_pendulum: np.ndarray    # (2, 2) M_pa^-1 M_pp at x_e
    combination: int
    switch_angle: float
    singular_tolerance: float
    model: np.ndarray            # the controller's plant model (plant row) for the SOSMC law


def _data(kind: int, x_eq, **fields) -> ControllerData:
    base = dict(has_estimate=False, K_r=np.zeros((2, 8)), K_held=np.zeros((2, 0)), A=np.zeros((8, 8)),
                B=np.zeros((8, 2)), K_f=np.zeros((8, 4)), discrete_filter=False, Ad=np.zeros((8, 8)), Bd=np.zeros((8, 2)),
                gains=np.zeros((8, 2)), lean=np.zeros((2, 2)), zeta_pendulum=np.zeros((2, 2)),
                combination=0, switch_angle=0.0, singular_tolerance=0.0, model=np.zeros(len(PLANT_ROW_NAMES)))
    base.update(fields)
    arrays = {k: np.ascontiguousarray(v, dtype=float) if isinstance(v, np.ndarray) else v for k, v in base.items()}
    return ControllerData(kind=kind, x_eq=np.ascontiguousarray(x_eq, dtype=float), **arrays)


def _pack_none(c: ZeroInput) -> ControllerData:
    return _data(NONE, np.zeros(8))


def _held_gain(regulator: LQR) -> np.ndarray:
    """The feedback of the commands in flight (delay-aware designs), else none."""
    return np.zeros((2, 0)) if regulator.K_held is None else regulator.K_held


def _pack_lqr(c: LQR) -> ControllerData:
    return _data(LQR_KIND, c.x_eq, K_r=c.K_r, K_held=_held_gain(c))


def _pack_lqg(c: LQG) -> ControllerData:
    discrete = c.filter_design == "discrete"
    return _data(LQG_KIND, c.x_eq, has_estimate=True, K_r=c.K_r, K_held=_held_gain(c.regulator), A=c.A, B=c.B,
                 K_f=c.K_f, discrete_filter=discrete, Ad=c.Ad if discrete else np.zeros((8, 8)),
                 Bd=c.Bd if discrete else np.zeros((8, 2)))


def _pack_sosmc(c: TwistingSOSMC) -> ControllerData | None:
    if c.combination not in COMPILED_COMBINATIONS:      # a reading added later without its compiled law
        return None
    x_eq = dynamics.equilibrium_state(c.q_eq)
    return _data(SOSMC_KIND, x_eq, gains=np.vstack([*c.pendulum_gains, *c.actuated_gains]), lean=c.lean,
                 zeta_pendulum=c.zeta_pendulum, combination=COMBINATION_CODES[c.combination],
                 switch_angle=c.switch_angle, singular_tolerance=c.singular_tolerance, model=plant_row(c.params))


PACKERS = {ZeroInput: _pack_none, LQR: _pack_lqr, LQG: _pack_lqg, TwistingSOSMC: _pack_sosmc}


def compiled_form(controller) -> ControllerData | None:
    """The controller's ControllerData, or None if its class (exactly) has no compiled law."""
    packer = PACKERS.get(type(controller))
    return None if packer is None else packer(controller)


def internal_layout(data: ControllerData, internal: np.ndarray) -> np.ndarray:
    """The kernel's z (n, 8 + 2 d) from the controller's own internal state (n, n_internal):
    [estimate, commands in flight] for LQG, [commands in flight] for LQR, nothing otherwise."""
    z = np.zeros((internal.shape[0], 8 + data.K_held.shape[1]))
    if data.has_estimate:
        z[:, : internal.shape[1]] = internal
    else:
        z[:, 8 : 8 + internal.shape[1]] = internal
    return z


# ---------------------------------------------------------------------------------------------
# Compiled laws (one state; 2 x 2 blocks as row-major tuples (a, b, c, d))


@njit(**JIT)
def _twisting(s, s_dot, k1, k2, k3, k4):
    return k1 * s + k2 * math.tanh(s) + k3 * s_dot + k4 * math.tanh(s_dot)


@njit(**JIT)
def _mul(P, Q):
    return (P[0] * Q[0] + P[1] * Q[2], P[0] * Q[1] + P[1] * Q[3],
            P[2] * Q[0] + P[3] * Q[2], P[2] * Q[1] + P[3] * Q[3])


@njit(**JIT)
def _vec(P, v0, v1):
    return P[0] * v0 + P[1] * v1, P[2] * v0 + P[3] * v1


@njit(**JIT)
def _guarded_inverse(M, tol):
    """sosmc.guarded_inverse_2x2 for one block: NaN where |det| < tol * max|entry|^2."""
    a, b, c, d = M
    det = a * d - b * c
    scale = max(max(abs(a), abs(b)), max(abs(c), abs(d)))
    inv_det = 1.0 / det if abs(det) > tol * scale**2 else math.nan
    return d * inv_det, -b * inv_det, -c * inv_det, a * inv_det


@njit(**JIT)
def _twisting_rate(s, s_dot, s_ddot, k1, k2, k3, k4):
    """sosmc.twisting_rate: d/dt of the twisting law, (k1 + k2 sech^2 s) s' + (k3 + k4 sech^2 s') s''."""
    return (k1 + k2 / math.cosh(s) ** 2) * s_dot + (k3 + k4 / math.cosh(s_dot) ** 2) * s_ddot


@njit(**JIT)
def _flat_angle_rate_output(g, Z, L, q_eq, tol, q, qd, M_aa, M_ap, M_pa, M_pp, C, out):
    """flat_angle_rate (TwistingSOSMC.angle_reference, then eq 15): the K_a law on z = G^-1 M_pa (zeta - qa_e)
    sets the lean and its rate, which the pendulum twisting law tracks."""
    zeta0, zeta1 = q[0] + (q[2] * Z[0, 0] + q[3] * Z[0, 1]), q[1] + (q[2] * Z[1, 0] + q[3] * Z[1, 1])
    zd0, zd1 = qd[0] + (qd[2] * Z[0, 0] + qd[3] * Z[0, 1]), qd[1] + (qd[2] * Z[1, 0] + qd[3] * Z[1, 1])
    d0, d1 = zeta0 - q_eq[0], zeta1 - q_eq[1]
    z0, z1 = d0 * L[0, 0] + d1 * L[0, 1], d0 * L[1, 0] + d1 * L[1, 1]
    v0, v1 = zd0 * L[0, 0] + zd1 * L[0, 1], zd0 * L[1, 0] + zd1 * L[1, 1]
    a0, a1 = q[2] - q_eq[2], q[3] - q_eq[3]                     # z'' = qp - qp_e
    lean0 = _twisting(-z0, -v0, g[4, 0], g[5, 0], g[6, 0], g[7, 0])
    lean1 = _twisting(-z1, -v1, g[4, 1], g[5, 1], g[6, 1], g[7, 1])
    rate0 = _twisting_rate(-z0, -v0, -a0, g[4, 0], g[5, 0], g[6, 0], g[7, 0])
    rate1 = _twisting_rate(-z1, -v1, -a1, g[4, 1], g[5, 1], g[6, 1], g[7, 1])
    p0 = _twisting(q_eq[2] + lean0 - q[2], rate0 - qd[2], g[0, 0], g[1, 0], g[2, 0], g[3, 0])
    p1 = _twisting(q_eq[3] + lean1 - q[3], rate1 - qd[3], g[0, 1], g[1, 1], g[2, 1], g[3, 1])
    _pendulum_torque(M_aa, M_ap, M_pa, M_pp, C, tol, p0, p1, out)


@njit(inline="always", **JIT)
def _pendulum_torque(M_aa, M_ap, M_pa, M_pp, C, tol, a0, a1, out):
    """eq 15: tau = Mbar_p qp'' + Cbar_p for the pendulum acceleration (a0, a1), with G = M_aa M_pa^-1,
    Mbar_p = M_ap - G M_pp and Cbar_p = C_a - G C_p."""
    G = _mul(M_aa, _guarded_inverse(M_pa, tol))
    GM = _mul(G, M_pp)
    Mbar = (M_ap[0] - GM[0], M_ap[1] - GM[1], M_ap[2] - GM[2], M_ap[3] - GM[3])
    _torque(G, Mbar, C, a0, a1, out)


@njit(inline="always", **JIT)
def _torque(G, Mbar, C, a0, a1, out):
    """tau = Mbar a + C_a - G C_p (eqs 13 and 15)."""
    gc0, gc1 = _vec(G, C[2], C[3])
    t0, t1 = _vec(Mbar, a0, a1)
    out[0], out[1] = t0 + (C[0] - gc0), t1 + (C[1] - gc1)


@njit(**JIT)
def sosmc_output(g, Z, L, q_eq, combination, switch_angle, tol, model, xm, out):
    """TwistingSOSMC.output for one state (sosmc.py: outer law, lean reference, eq 15 or eq 13); g the gains,
    Z zeta_pendulum, L lean (ControllerData)."""
    q, qd = xm[:4], xm[4:]
    m, C = mass_and_bias(xm, model)
    m11, m12, m13, m14, m22, m23, m24, m33, m34, m44 = m
    M_aa, M_ap, M_pa, M_pp = (m11, m12, m12, m22), (m13, m14, m23, m24), (m13, m23, m14, m24), (m33, m34, m34, m44)
    if combination == FLAT_ANGLE_RATE:
        _flat_angle_rate_output(g, Z, L, q_eq, tol, q, qd, M_aa, M_ap, M_pa, M_pp, C, out)
        return
    o0, o1, od0, od1 = q[0], q[1], qd[0], qd[1]
    if combination == FLAT_OUTPUT:
        o0, o1 = q[0] + (q[2] * Z[0, 0] + q[3] * Z[0, 1]), q[1] + (q[2] * Z[1, 0] + q[3] * Z[1, 1])
        od0, od1 = qd[0] + (qd[2] * Z[0, 0] + qd[3] * Z[0, 1]), qd[1] + (qd[2] * Z[1, 0] + qd[3] * Z[1, 1])
    w0 = _twisting(q_eq[0] - o0, -od0, g[4, 0], g[5, 0], g[6, 0], g[7, 0])
    w1 = _twisting(q_eq[1] - o1, -od1, g[4, 1], g[5, 1], g[6, 1], g[7, 1])
    r0, r1 = q_eq[2] + 0.0, q_eq[3] + 0.0
    if combination == FLAT_OUTPUT or combination == ACTUATED_OUTER:
        r0, r1 = q_eq[2] + (w0 * L[0, 0] + w1 * L[0, 1]), q_eq[3] + (w0 * L[1, 0] + w1 * L[1, 1])
    if (combination == SWITCHING and abs(q[2] - q_eq[2]) < switch_angle
            and abs(q[3] - q_eq[3]) < switch_angle):
        # eq 13: tau = Mbar_a qa'' + Cbar_a
        G = _mul(M_ap, _guarded_inverse(M_pp, tol))
        GM = _mul(G, M_pa)
        Mbar = (M_aa[0] - GM[0], M_aa[1] - GM[1], M_aa[2] - GM[2], M_aa[3] - GM[3])
        _torque(G, Mbar, C, w0, w1, out)
    else:
        # eq 15 with the pendulum twisting law
        a0 = _twisting(r0 - q[2], -qd[2], g[0, 0], g[1, 0], g[2, 0], g[3, 0])
        a1 = _twisting(r1 - q[3], -qd[3], g[0, 1], g[1, 1], g[2, 1], g[3, 1])
        _pendulum_torque(M_aa, M_ap, M_pa, M_pp, C, tol, a0, a1, out)


# The kernel binds a ControllerData's fields to locals once per run and hands the laws below arrays and
# numbers: a tuple of arrays passed into a function in the step loop costs a reference count per array
# (tens of nanoseconds a step for each such call).


@njit(inline="always", **JIT)
def linear_output(K, K_held, x_eq, from_estimate, seen, z, out):
    """LQR / LQG: c_k = -K_r (x - x_e) - K_held (commands in flight), x - x_e the seen state's deviation
    (LQR) or the estimate z (LQG)."""
    n_held = K_held.shape[1]
    for i in range(2):
        acc = 0.0
        for j in range(8):
            acc += z[j] * K[i, j] if from_estimate else (seen[j] - x_eq[j]) * K[i, j]
        held = 0.0
        for j in range(n_held):
            held += z[8 + j] * K_held[i, j]
        out[i] = -acc - held if n_held else -acc


@njit(inline="always", **JIT)
def internal_update(discrete_filter, Ad, Bd, M, x_eq, n_held, y, last_command, applied, z, scratch):
    """The jump of z at an instant t_k, k >= 1 (lqg.LQG / LQR.internal_update): the discrete filter's
    predict x- = Ad x+ + Bd u_k-1 and correct x+ = x- + M (y_k - C x-) (M: ControllerData.K_f), then
    c_k-1 joins the n_held / 2 commands in flight (the oldest leaves)."""
    if discrete_filter:
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += Ad[i, j] * z[j]
            scratch[i] = acc + (Bd[i, 0] * applied[0] + Bd[i, 1] * applied[1])
        for i in range(8):
            acc = 0.0
            for j in range(4):
                acc += M[i, j] * ((y[j] - x_eq[j]) - scratch[j])
            z[i] = scratch[i] + acc
    if n_held:
        for j in range(8, 6 + n_held):
            z[j] = z[j + 2]
        z[6 + n_held], z[7 + n_held] = last_command[0], last_command[1]


@njit(inline="always", **JIT)
def internal_derivative(A, B, K_f, x_eq, y, u, z, out):
    """d(estimate)/dt of the continuous filter, eq 22: A x_hat + B u + K_f (y - C x_hat) (deviations)."""
    for i in range(8):
        acc = 0.0
        for j in range(8):
            acc += A[i, j] * z[j]
        acc += B[i, 0] * u[0] + B[i, 1] * u[1]
        for j in range(4):
            acc += K_f[i, j] * ((y[j] - x_eq[j]) - z[j])
        out[i] = acc


@njit(inline="always", **JIT)
def state_estimate(x_eq, z, out):
    """The controller's estimate of the full state (LQG: x_e + z)."""
    for i in range(8):
        out[i] = z[i] + x_eq[i]
