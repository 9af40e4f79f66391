"""The compiled law of the twisting SOSMC (control/sosmc.py for one state at a time, the same operations;
the contract: control/base.py, CompiledLaw). Imported by the compiled engine only (numba).

2 x 2 blocks are row-major tuples (a, b, c, d); the controller's plant model is a plant row
(model/dynamics_compiled.py), its mass matrix and bias the generated code's.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from spatialpend_cli.control.base import CompiledLaw
from spatialpend_cli.control.sosmc import COMBINATIONS
from spatialpend_cli.model import dynamics
from spatialpend_cli.model.dynamics_compiled import JIT, mass_and_bias, plant_row

FLAT_OUTPUT, FLAT_ANGLE_RATE, ACTUATED_OUTER, PENDULUM_ONLY, SWITCHING = (
    COMBINATIONS.index(name) for name in ("flat_output", "flat_angle_rate", "actuated_outer", "pendulum_only",
                                          "switching"))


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


@njit(inline="always", **JIT)
def sosmc_output(g, Z, L, q_eq, combination, switch_angle, tol, model, xm, out):
    """TwistingSOSMC.output for one state (sosmc.py: outer law, lean reference, eq 15 or eq 13); g the gains,
    Z zeta_pendulum, L lean (pack_sosmc)."""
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


def pack_sosmc(c) -> tuple:
    """(gains (8, 2): Q1..Q4 then the lambda-scaled Ka1..Ka4, zeta_pendulum, lean, x_e, combination code,
    switch angle, singular tolerance, the controller's plant row)."""
    x_eq = dynamics.equilibrium_state(c.q_eq)
    arrays = (np.vstack([*c.pendulum_gains, *c.actuated_gains]), c.zeta_pendulum, c.lean, x_eq)
    return (*(np.ascontiguousarray(a, dtype=float) for a in arrays), COMBINATIONS.index(c.combination),
            float(c.switch_angle), float(c.singular_tolerance), plant_row(c.params))


@njit(inline="always", **JIT)
def output(data, t, y, x, z, out):
    gains, zeta_pendulum, lean, x_eq, combination, switch_angle, tol, model = data
    sosmc_output(gains, zeta_pendulum, lean, x_eq, combination, switch_angle, tol, model, x, out)


SOSMC_LAW = CompiledLaw(pack_sosmc, output)
