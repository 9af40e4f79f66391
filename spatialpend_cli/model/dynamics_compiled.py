"""The plant of eq 16 for the compiled loop: one state at a time, parameters as a flat row.

The equations are not written again here: `mass_and_bias_terms` and `_ldl_solve` are the very
functions of the sympy-generated `model/_dynamics_generated.py` and of model/dynamics.py, compiled by numba
as they are (they use nothing but + - * / on tuples). Only the loop closure is restated for a
single state, because kinematics.closure_unit_vectors is written for broadcast arrays; it keeps
that function's operations in the same order.

A plant row (float64, PLANT_ROW_NAMES order) holds the generated parameters, L1, the assembly
branch and the friction coefficients of the rig model (docs/RIG.md, all zero by default), so a batch
can give every run its own plant as an (n_runs, n_params) array.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from spatialpend_cli.model import _dynamics_generated as gen, dynamics

FRICTION_NAMES = ("theta2_viscous", "theta2_coulomb", "s5_viscous", "s5_coulomb", "pendulum_viscous",
                  "coulomb_velocity_scale")
PLANT_ROW_NAMES = gen.PARAM_NAMES + ("L1", "branch") + FRICTION_NAMES
N_GENERATED = len(gen.PARAM_NAMES)
assert N_GENERATED == 16, "mass_and_bias passes the generated parameters as a 16-tuple"
_L1, _BRANCH = N_GENERATED, N_GENERATED + 1
_FRICTION = N_GENERATED + 2
LOOP_SIN_TOLERANCE = 0.1           # dynamics.configuration_valid's default

JIT = dict(cache=True, error_model="numpy")   # numpy semantics: 1/0 is inf, never an exception

mass_and_bias_terms = njit(**JIT)(gen.mass_and_bias_terms)
ldl_solve = njit(**JIT)(dynamics._ldl_solve)


def _columns(params: dynamics.PlantParams) -> list:
    """The plant row's entries of `params` (floats, or (n,) arrays where the runs' plants differ)."""
    friction = [getattr(params.friction, name) for name in FRICTION_NAMES]      # dynamics.Friction
    return [*params.generated_args(), params.links.L1, params.branch, *friction]


def plant_row(params: dynamics.PlantParams) -> np.ndarray:
    """The plant row of `params` (with its friction where the plant has one)."""
    return np.array(_columns(params), dtype=float)


def plant_rows(params, n_runs: int) -> np.ndarray:
    """(n_runs, n_params): from one PlantParams (its fields floats, or (n_runs,) arrays for a plant per
    run), a sequence of n_runs PlantParams, or such rows already."""
    if isinstance(params, np.ndarray):
        rows = params
    elif isinstance(params, dynamics.PlantParams):
        rows = np.empty((n_runs, len(PLANT_ROW_NAMES)))
        for j, column in enumerate(_columns(params)):
            rows[:, j] = column                 # a float, or the (n_runs,) values of a plant per run
    else:
        rows = np.array([plant_row(p) for p in params])
    if rows.shape != (n_runs, len(PLANT_ROW_NAMES)):
        raise ValueError(f"plant parameters of shape {rows.shape} for {n_runs} runs")
    return np.ascontiguousarray(rows, dtype=float)


@njit(inline="always", **JIT)
def closure(c2, s2, s5, row):
    """(c3, s3, c4, s4, valid) of eqs 1-2 for one state: kinematics.closure_unit_vectors, scalar."""
    L2, L3, L4 = row[0], row[1], row[2]
    L1, branch = row[_L1], row[_BRANCH]
    bx = L1 + L2 * c2
    by = L2 * s2
    dx = -bx
    dy = s5 - by
    dist2 = dx * dx + dy * dy
    p = (L3 * L3 - L4 * L4 + dist2) / (2.0 * dist2)
    q2 = L3 * L3 / dist2 - p * p
    valid = q2 > 0.0
    q = math.sqrt(q2) if valid else math.nan
    sigma_q = -branch * q
    cbx = p * dx - sigma_q * dy
    cby = p * dy + sigma_q * dx
    return cbx / L3, cby / L3, (cbx - dx) / L4, (cby - dy) / L4, valid


@njit(inline="always", **JIT)
def trig(q, row):
    """(s2, c2, s3, c3, s4, c4, sa, ca, sb, cb) as the generated code takes them (q: the first four
    entries of q or x); NaN off the loop."""
    c2, s2 = math.cos(q[0]), math.sin(q[0])
    c3, s3, c4, s4, _ = closure(c2, s2, q[1], row)
    return (s2, c2, s3, c3, s4, c4, math.sin(q[2]), math.cos(q[2]), math.sin(q[3]), math.cos(q[3]))


@njit(**JIT)
def configuration_valid(q, row):
    """dynamics.configuration_valid for one state: the loop closes with |sin(theta3 - theta4)| >= 0.1."""
    c3, s3, c4, s4, valid = closure(math.cos(q[0]), math.sin(q[0]), q[1], row)
    return valid and abs(s3 * c4 - c3 * s4) >= LOOP_SIN_TOLERANCE


@njit(inline="always", **JIT)
def mass_and_bias(x, row):
    """Generated (M upper triangle (10,), C (4,)) at one state x = [q, q'] (8,)."""
    p = row   # as tuples: numba unpacks them without the size checks of an array
    out = mass_and_bias_terms(trig(x, row), (x[4], x[5], x[6], x[7]),
                              (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12],
                               p[13], p[14], p[15]))
    return out[:10], out[10:]


@njit(inline="always", **JIT)
def friction_force(x, row):
    """dynamics.friction_force at x = [q, q']: the generalised friction force on q (docs/RIG.md, step 7)."""
    b2, c2, b5, c5, bp, vs = row[_FRICTION:]
    return (-(b2 * x[4] + c2 * math.tanh(x[4] / vs)), -(b5 * x[5] + c5 * math.tanh(x[5] / vs)),
            -(bp * x[6]), -(bp * x[7]))


@njit(**JIT)
def has_friction(row):
    """Friction.active: any non-zero coefficient (the velocity scale does not count)."""
    for i in range(_FRICTION, _FRICTION + 5):
        if row[i] != 0.0:
            return True
    return False


@njit(inline="always", **JIT)
def accelerations(x, tau2, f5, t_alpha, t_beta, row, with_friction):
    """q'' = M^-1 (Q - C) (eq 16) at x = [q, q'] as a 4-tuple; Q = [tau2, f5, t_alpha, t_beta] (+ friction)."""
    m, c = mass_and_bias(x, row)
    if with_friction:           # as dynamics.forward_dynamics: C less the friction force, then Q - C
        f = friction_force(x, row)
        rhs = (tau2 - (c[0] - f[0]), f5 - (c[1] - f[1]), t_alpha - (c[2] - f[2]), t_beta - (c[3] - f[3]))
    else:
        rhs = (tau2 - c[0], f5 - c[1], t_alpha - c[2], t_beta - c[3])
    return ldl_solve(m, rhs)
