"""Nonlinear dynamics of the PRRRR linkage carrying the spatial pendulum (paper section 2.3, eqs 6-11).

Model (NOTES.md "Readings"): the mechanism lies in a horizontal plane, gravity is -z.
Link 2 turns about A = (L1, 0) with its centre of mass at mid-length; link 3 has its centre of
mass at O_j, the midpoint of BC; link 4's is at the midpoint of DC; the slider m5 is a point mass
at D = (0, s5). The pendulum sits on a universal joint at O_j whose base turns with link 3:
R = Rz(theta3) Rx(alpha) Ry(beta) (alpha about the direction B -> C, then beta about the new y
axis), centre of mass at O_j + R [0, 0, pendulum_com_distance], principal inertias
(Ipx, Ipy, Ipz) about that centre of mass in the body frame. An optional lumped point mass
`pivot_mass` at O_j stands for the joint hardware (zero in Table 1; used by calibration).
Actuation: tau2 on theta2, f5 on s5; alpha and beta are passive.

Derivation method: symbolic, generated once. `model/_derive_dynamics.py` (sympy, run by hand, not a
runtime dependency) writes eqs (6)-(7) body by body in the extended coordinates
(theta2, s5, theta3, theta4, alpha, beta), embeds the loop closure exactly through the velocity
coefficients and the velocity-product terms of the passive accelerations, and emits
`model/_dynamics_generated.py` after common-subexpression elimination: about 450 arithmetic operations
for M and C together, with no function calls. Chosen over a numerical Jacobian formulation
because the same straight-line code runs on numpy arrays (about 0.5 us per state at batch
10 000) and on Python floats (a single state in tens of microseconds, where numpy's per-call
overhead would dominate), and because the generated file is readable and diffable. The only
numerical steps here are the loop closure (kinematics.closure_unit_vectors, no inverse
trigonometry) and an unrolled LDL^T solve of the symmetric positive definite 4 x 4 system.

Conventions: q = [theta2, s5, alpha, beta] (rad, m), arrays of shape (..., 4); every function
broadcasts over the leading dimensions. Where the loop cannot close the result rows are NaN: no
exception, no warning.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Literal, NamedTuple

import numpy as np

from . import _dynamics_generated as gen
from .kinematics import LinkLengths, closure_unit_vectors

STATE_NAMES = ("theta2", "s5", "alpha", "beta", "theta2_dot", "s5_dot", "alpha_dot", "beta_dot")
INPUT_NAMES = ("tau2", "f5")
OUTPUT_NAMES = ("theta2", "s5", "alpha", "beta")
N_Q = 4
N_X = 8
N_U = 2
EQUILIBRIUM_Q = (math.pi / 2, 0.0, 0.0, 0.0)
"""x_e's coordinates (NOTES reading of the garbled x_e of section 3.2): crank at 90 deg, s5 = 0, upright."""


def equilibrium_state(q_eq=EQUILIBRIUM_Q) -> np.ndarray:
    """The full state x (8,) in STATE_NAMES order at rest at the coordinates q_eq: rates zero."""
    return np.concatenate([np.asarray(q_eq, dtype=float), np.zeros(N_Q)])


@dataclass(frozen=True)
class Friction:
    """Joint friction of the plant (SI; all zero in Table 1's model). The controllers do not know it.

    Viscous and tanh-smoothed Coulomb friction on theta2 and s5, viscous friction on alpha and beta;
    coulomb_velocity_scale v_s is in rad/s on theta2 and m/s on s5.
    """

    theta2_viscous: float = 0.0       # N m s / rad
    theta2_coulomb: float = 0.0       # N m
    s5_viscous: float = 0.0           # N s / m
    s5_coulomb: float = 0.0           # N
    pendulum_viscous: float = 0.0     # N m s / rad, on alpha and on beta
    coulomb_velocity_scale: float = 1e-3

    @property
    def active(self) -> bool:
        return any((self.theta2_viscous, self.theta2_coulomb, self.s5_viscous, self.s5_coulomb, self.pendulum_viscous))


def friction_force(qd, friction: Friction) -> np.ndarray:
    """Generalised friction force (..., 4) on [theta2, s5, alpha, beta]; its power qd . F is never positive:

    -b2 theta2' - c2 tanh(theta2' / v_s), -b5 s5' - c5 tanh(s5' / v_s), -bp alpha', -bp beta'.
    """
    qd = np.asarray(qd, dtype=float)
    return np.stack(np.broadcast_arrays(*_friction_terms(tuple(np.moveaxis(qd, -1, 0)), friction)), axis=-1)


def _friction_terms(qd_columns: tuple, friction: Friction) -> tuple:
    """friction_force's four entries from the rates' columns (arrays, or floats: forward_dynamics' float path)."""
    theta2_dot, s5_dot, alpha_dot, beta_dot = qd_columns
    f, v_s = friction, friction.coulomb_velocity_scale
    terms = (-(f.theta2_viscous * theta2_dot + f.theta2_coulomb * np.tanh(theta2_dot / v_s)),
             -(f.s5_viscous * s5_dot + f.s5_coulomb * np.tanh(s5_dot / v_s)),
             -(f.pendulum_viscous * alpha_dot), -(f.pendulum_viscous * beta_dot))
    return tuple(map(float, terms)) if isinstance(theta2_dot, float) else terms    # floats in, floats out


_UPPER = [(i, j) for i in range(4) for j in range(i, 4)]  # order of the generated M entries


@dataclass(frozen=True)
class PlantParams:
    """Table 1 and the geometry, SI units. Inertias of the links are about their centres of mass."""

    links: LinkLengths
    branch: int
    m2: float
    m3: float
    m4: float
    m5: float
    I2z: float
    I3z: float
    I4z: float
    pendulum_mass: float
    pendulum_length: float                        # Lp
    pendulum_com_distance: float                  # O_j to the centre of mass (Table 1 reading: Lp/2)
    pendulum_inertia: tuple[float, float, float]  # Ipx, Ipy, Ipz: principal, about the centre of mass
    pivot_mass: float = 0.0                       # lumped point mass at O_j
    gravity: float = 9.81
    friction: Friction = Friction()               # joint friction; forward_dynamics applies it, linearize does not

    def generated_args(self) -> tuple[float, ...]:
        """Parameters in the order of `_dynamics_generated.PARAM_NAMES`."""
        links = self.links
        Ipx, Ipy, Ipz = self.pendulum_inertia
        return (
            links.L2, links.L3, links.L4, self.m2, self.m3 + self.pivot_mass, self.m4, self.m5,
            self.I2z, self.I3z, self.I4z, self.pendulum_mass, self.pendulum_com_distance,
            Ipx, Ipy, Ipz, self.gravity,
        )

    def select(self, rows) -> "PlantParams":
        """The plant of the runs `rows` (indices or a mask) of a per-run plant; a shared plant is returned as is.

        A selection of one run gives plain floats, so a lone run takes the scalar fast path of the
        generated code, as it does with a shared plant.
        """
        if not self.is_per_run:
            return self

        def pick(value):
            if np.ndim(value) == 0:
                return value
            chosen = value[rows]
            return float(chosen[0]) if chosen.size == 1 else chosen

        return _map_parameters(self, lambda name, value: pick(value))

    @functools.cached_property
    def is_per_run(self) -> bool:
        """True if some parameter is an (n,) array, one value per run of a batch (asked at every step, so kept)."""
        return any(np.ndim(v) for v in plant_parameters(self).values())


# Every numerical parameter of PlantParams by name (link lengths L1..L4, pendulum inertias Ipx, Ipy, Ipz).
PARAMETER_NAMES = ("L1", "L2", "L3", "L4", "m2", "m3", "m4", "m5", "I2z", "I3z", "I4z", "pendulum_mass",
                   "pendulum_length", "pendulum_com_distance", "Ipx", "Ipy", "Ipz", "pivot_mass", "gravity")
_LINK_NAMES, _INERTIA_NAMES = ("L1", "L2", "L3", "L4"), ("Ipx", "Ipy", "Ipz")
_PLAIN_NAMES = tuple(n for n in PARAMETER_NAMES if n not in _LINK_NAMES + _INERTIA_NAMES)


def plant_parameters(params: PlantParams) -> dict:
    """{name: value} of every parameter in PARAMETER_NAMES (floats, or (n,) arrays in a per-run plant)."""
    values = {name: getattr(params.links, name) for name in _LINK_NAMES}
    values.update(zip(_INERTIA_NAMES, params.pendulum_inertia))
    values.update({name: getattr(params, name) for name in _PLAIN_NAMES})
    return values


def _map_parameters(params: PlantParams, fn) -> PlantParams:
    """params with every parameter replaced by fn(name, value)."""
    values = {name: fn(name, value) for name, value in plant_parameters(params).items()}
    return replace(params, links=LinkLengths(*(values[n] for n in _LINK_NAMES)),
                   pendulum_inertia=tuple(values[n] for n in _INERTIA_NAMES),
                   **{n: values[n] for n in _PLAIN_NAMES})


def scaled_plant(params: PlantParams, factors) -> PlantParams:
    """params with the parameters named in `factors` ({name: factor}) multiplied by their factors.

    A factor may be an (n,) array (a per-run plant). Factors of exactly 1 leave a value bit-identical.
    """
    unknown = set(factors) - set(PARAMETER_NAMES)
    if unknown:
        raise ValueError(f"unknown plant parameter(s) {sorted(unknown)} (one of {', '.join(PARAMETER_NAMES)})")
    return _map_parameters(params, lambda name, value: value * factors[name] if name in factors else value)


def per_run_plant(plants) -> PlantParams:
    """One PlantParams for a batch of runs with plants `plants`: parameters that differ between runs
    become (n,) arrays in run order, shared ones stay floats (the generated code is elementwise, so
    either broadcasts against the (n,) state columns). ValueError if the assembly branches differ."""
    plants = list(plants)
    if len({p.branch for p in plants}) > 1:
        raise ValueError("runs of one batch must share the linkage's assembly branch")
    columns = [plant_parameters(p) for p in plants]

    def combine(name, value):
        values = np.array([c[name] for c in columns], dtype=float)
        return value if np.all(values == values[0]) else values

    return _map_parameters(plants[0], combine)


def with_pendulum_length(
    params: PlantParams, length: float, scaling: Literal["uniform_rod", "constant"] = "uniform_rod"
) -> PlantParams:
    """The plant with pendulum length `length` (m); the centre of mass moves in proportion.

    uniform_rod: the pendulum is a rod of the same cross-section, so with r = length / Lp the mass
    scales by r, the transverse inertias (Ipx, Ipy) by r^3 and the axial one (Ipz) by r.
    constant: mass and inertias stay as given, only the geometry changes.
    """
    ratio = length / params.pendulum_length
    com = params.pendulum_com_distance * ratio
    if scaling == "constant":
        return replace(params, pendulum_length=length, pendulum_com_distance=com)
    if scaling != "uniform_rod":
        raise ValueError(f"scaling must be 'uniform_rod' or 'constant', got {scaling!r}")
    Ipx, Ipy, Ipz = params.pendulum_inertia
    return replace(
        params,
        pendulum_length=length,
        pendulum_com_distance=com,
        pendulum_mass=params.pendulum_mass * ratio,
        pendulum_inertia=(Ipx * ratio**3, Ipy * ratio**3, Ipz * ratio),
    )


class Partition(NamedTuple):
    """Blocks of eq (9): a = (theta2, s5) actuated, p = (alpha, beta) passive."""

    M_aa: np.ndarray  # (..., 2, 2)
    M_ap: np.ndarray
    M_pa: np.ndarray
    M_pp: np.ndarray
    C_a: np.ndarray   # (..., 2)
    C_p: np.ndarray


class BodyPose(NamedTuple):
    """Centre-of-mass position (..., 3) and orientation (..., 3, 3) of one body in the world frame."""

    position: np.ndarray
    rotation: np.ndarray


# ---------------------------------------------------------------------------------------------
# Evaluation of the generated terms


def _common_batch(*arrays) -> list[np.ndarray]:
    """Broadcast the leading (batch) dimensions of arrays whose last axes differ."""
    arrays = [np.asarray(a, dtype=float) for a in arrays]
    if len({a.shape[:-1] for a in arrays}) == 1:  # the same batch already (one state, or a simulated batch)
        return arrays
    batch = np.broadcast_shapes(*(a.shape[:-1] for a in arrays))
    return [np.broadcast_to(a, batch + a.shape[-1:]) for a in arrays]


# Up to this many states of one plant, forward_dynamics, _mass_and_bias and configuration_valid take each on the
# float path (`_columns`): 2.6x faster than numpy on arrays of two, 1.7x on three (the numpy reference engine's small
# batches): the same formulas on floats.
FLOAT_PATH_STATES = 4


def _columns(x: np.ndarray) -> tuple:
    """Split the last axis; a single state (shape (n,), (1, n), ...) becomes Python floats, which the
    generated code evaluates 5x faster than numpy scalars or length-1 arrays."""
    if x.size == x.shape[-1]:
        return tuple(x.reshape(-1).tolist())
    return tuple(np.moveaxis(x, -1, 0))


def _stack(values: tuple, batch: tuple[int, ...]) -> np.ndarray:
    """Inverse of `_columns`: (*batch, n) from n arrays or floats."""
    if isinstance(values[0], float):
        return np.array(values).reshape(batch + (len(values),))
    return np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in values)), axis=-1)


def _trig(q_cols: tuple, params: PlantParams) -> tuple:
    """(s2, c2, s3, c3, s4, c4, sa, ca, sb, cb); NaN where the loop of eqs (1)-(2) cannot close."""
    theta2, s5, alpha, beta = q_cols
    if isinstance(theta2, float):
        c2, s2 = math.cos(theta2), math.sin(theta2)
        u = closure_unit_vectors(c2, s2, np.float64(s5), params.links, params.branch)
        return (s2, c2, float(u.s3), float(u.c3), float(u.s4), float(u.c4),
                math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta))
    u = closure_unit_vectors(np.cos(theta2), np.sin(theta2), s5, params.links, params.branch)
    return (u.s2, u.c2, u.s3, u.c3, u.s4, u.c4, np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta))


def _assemble_matrix(upper: tuple, batch: tuple[int, ...]) -> np.ndarray:
    """Symmetric (*batch, 4, 4) from the 10 upper-triangle entries (arrays of the batch shape or floats)."""
    upper = np.broadcast_arrays(*(np.reshape(np.asarray(v, dtype=float), batch) for v in upper))
    M = np.empty(batch + (4, 4))
    for (i, j), value in zip(_UPPER, upper):
        M[..., i, j] = value
        M[..., j, i] = value
    return M


def _evaluate(function, *groups: tuple) -> tuple:
    """Generated code on (tuples of) floats or arrays. Python floats raise OverflowError where numpy
    overflows to inf (a diverging single run): then redo it in numpy and hand back floats."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        try:
            return function(*groups)
        except OverflowError:
            return tuple(float(v) for v in function(*(tuple(map(np.float64, g)) for g in groups)))


def _mass_and_bias(q: np.ndarray, qd: np.ndarray, params: PlantParams):
    """Generated (M upper triangle, C) at broadcast-compatible (q, qd), as tuples of arrays or floats; two to
    FLOAT_PATH_STATES states of one plant each on the float path (the SOSMC law's partition on the reference
    engine's small batches: 2.2x faster on two states)."""
    if q.ndim == 2 and 1 < q.shape[0] <= FLOAT_PATH_STATES and not params.is_per_run:
        states = [sum(_mass_and_bias(q[i], qd[i], params), ()) for i in range(q.shape[0])]
        columns = tuple(np.array(values) for values in zip(*states))
        return columns[:10], columns[10:]
    out = _evaluate(gen.mass_and_bias_terms, _trig(_columns(q), params), _columns(qd), params.generated_args())
    return out[:10], out[10:]


def _ldl_solve(m, r):
    """Solve M x = r for symmetric positive definite 4 x 4 M (upper triangle m), unrolled LDL^T.

    Elementwise, so it runs on floats and on arrays of any batch shape without a batched LAPACK
    call; about 60 operations.
    """
    m11, m12, m13, m14, m22, m23, m24, m33, m34, m44 = m
    r1, r2, r3, r4 = r
    d1 = m11
    l21, l31, l41 = m12 / d1, m13 / d1, m14 / d1
    d2 = m22 - l21 * m12
    e32, e42 = m23 - l31 * m12, m24 - l41 * m12      # l32 d2, l42 d2
    l32, l42 = e32 / d2, e42 / d2
    d3 = m33 - l31 * m13 - l32 * e32
    e43 = m34 - l41 * m13 - l42 * e32                # l43 d3
    l43 = e43 / d3
    d4 = m44 - l41 * m14 - l42 * e42 - l43 * e43
    z2 = r2 - l21 * r1
    z3 = r3 - l31 * r1 - l32 * z2
    z4 = r4 - l41 * r1 - l42 * z2 - l43 * z3
    x4 = z4 / d4
    x3 = z3 / d3 - l43 * x4
    x2 = z2 / d2 - l32 * x3 - l42 * x4
    x1 = r1 / d1 - l21 * x2 - l31 * x3 - l41 * x4
    return x1, x2, x3, x4


# ---------------------------------------------------------------------------------------------
# Public interface


def mass_matrix(q, params: PlantParams) -> np.ndarray:
    """M(q) of eq (8), shape (..., 4, 4), symmetric positive definite where the loop closes."""
    q = np.asarray(q, dtype=float)
    upper = _evaluate(gen.mass_matrix_terms, _trig(_columns(q), params), params.generated_args())
    return _assemble_matrix(upper, q.shape[:-1])


def bias_forces(q, qd, params: PlantParams) -> np.ndarray:
    """C(q, q') of eq (8): Coriolis, centrifugal and gravity terms, shape (..., 4)."""
    q, qd = _common_batch(q, qd)
    return _stack(_mass_and_bias(q, qd, params)[1], q.shape[:-1])


def forward_dynamics(q, qd, tau, params: PlantParams, joint_torque=None) -> np.ndarray:
    """q'' = M^-1 ([tau2, f5, t_alpha, t_beta] + F_friction - C), eqs (8) and (16). NaN rows off the loop.

    tau (..., 2) are the actuator inputs; joint_torque (..., 2), optional, a torque on the passive
    pendulum joints (the impulsive disturbance of section 4, zero in the paper's model);
    F_friction = friction_force(qd, params.friction) (zero in the paper's model).
    """
    if joint_torque is None:
        q, qd, tau = _common_batch(q, qd, tau)
        t_alpha = t_beta = 0.0
    else:
        q, qd, tau, joint_torque = _common_batch(q, qd, tau, joint_torque)
        t_alpha, t_beta = _columns(joint_torque)
    if q.ndim == 2 and 1 < q.shape[0] <= FLOAT_PATH_STATES and not params.is_per_run:
        return np.stack([forward_dynamics(q[i], qd[i], tau[i], params, None if joint_torque is None else joint_torque[i])
                         for i in range(q.shape[0])])
    m, c = _mass_and_bias(q, qd, params)
    tau2, f5 = _columns(tau)
    if params.friction.active:
        c = tuple(c_i - f_i for c_i, f_i in zip(c, _friction_terms(_columns(qd), params.friction)))
    rhs = (tau2 - c[0], f5 - c[1], t_alpha - c[2], t_beta - c[3])
    try:
        with np.errstate(invalid="ignore", divide="ignore"):
            qdd = _ldl_solve(m, rhs)
    except ZeroDivisionError:     # float path only: a zero pivot of M (degenerate parameters)
        qdd = (math.nan,) * 4
    return _stack(qdd, q.shape[:-1])


def energy(q, qd, params: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """(kinetic, potential) in J: T = 1/2 q'^T M q', V = m_pen g d cos(alpha) cos(beta) (eq 6's gravity work).

    The linkage is horizontal, so only the pendulum's centre of mass changes height. Both are NaN
    where the loop cannot close.
    """
    q, qd = _common_batch(q, qd)
    kinetic = 0.5 * np.einsum("...i,...ij,...j->...", qd, mass_matrix(q, params), qd)
    potential = (params.pendulum_mass * params.gravity * params.pendulum_com_distance
                 * np.cos(q[..., 2]) * np.cos(q[..., 3]))
    return kinetic, np.where(np.isnan(kinetic), np.nan, potential)


def partition(q, qd, params: PlantParams) -> Partition:
    """M_aa, M_ap, M_pa, M_pp, C_a, C_p of eqs (9)-(11) from one evaluation of M and C."""
    q, qd = _common_batch(q, qd)
    m, c = _mass_and_bias(q, qd, params)
    M = _assemble_matrix(m, q.shape[:-1])
    C = _stack(c, q.shape[:-1])
    return Partition(M[..., :2, :2], M[..., :2, 2:], M[..., 2:, :2], M[..., 2:, 2:], C[..., :2], C[..., 2:])


def configuration_valid(q, params: PlantParams, loop_sin_tol: float = 0.1) -> np.ndarray:
    """True where the loop closes with |sin(theta3 - theta4)| >= loop_sin_tol.

    Near the tangent assembly (sin(theta3 - theta4) -> 0) the velocity coefficients, and with them
    M and C, grow like 1/sin(theta3 - theta4); the default matches the workspace threshold.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 2 and 1 < q.shape[0] <= FLOAT_PATH_STATES and not params.is_per_run:   # classify's small batches
        return np.array([configuration_valid(state, params, loop_sin_tol) for state in q])
    theta2, s5 = q[..., 0], q[..., 1]
    u = closure_unit_vectors(np.cos(theta2), np.sin(theta2), s5, params.links, params.branch)
    with np.errstate(invalid="ignore"):
        sin34 = u.s3 * u.c4 - u.c3 * u.s4
        return np.asarray(u.valid & (np.abs(sin34) >= loop_sin_tol))


def potential_hessian(q, params: PlantParams) -> np.ndarray:
    """d2V/dq2 (..., 4, 4) of V = m_pen g d cos(alpha) cos(beta); only the pendulum block is non-zero.

    At rest C(q, 0) = dV/dq, so this is also dC/dq at q' = 0 (the gravity stiffness is its negative).
    """
    q = np.asarray(q, dtype=float)
    ca, sa, cb, sb = np.cos(q[..., 2]), np.sin(q[..., 2]), np.cos(q[..., 3]), np.sin(q[..., 3])
    k = params.pendulum_mass * params.gravity * params.pendulum_com_distance
    hessian = np.zeros(q.shape[:-1] + (N_Q, N_Q))
    hessian[..., 2, 2] = hessian[..., 3, 3] = -k * ca * cb
    hessian[..., 2, 3] = hessian[..., 3, 2] = k * sa * sb
    return hessian


def linearize(params: PlantParams, q_eq=EQUILIBRIUM_Q) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of eq (17) at x_e = (q_eq, 0), tau_e = 0; x in STATE_NAMES order, u in INPUT_NAMES order.

    Exact, not a finite difference. At rest C(q, 0) is the gravity term dV/dq, and C is
    quadratic in q', so d(q'')/d(q') = 0 at q' = 0. At an equilibrium dV/dq = 0, hence
    d(q'')/dq = -M^-1 d2V/dq2 with V = m_pen g d cos(alpha) cos(beta), and d(q'')/du = M^-1 S,
    S = [[1, 0], [0, 1], [0, 0], [0, 0]]. Batches of q_eq (..., 4) give (..., 8, 8), (..., 8, 2).
    Raises ValueError if q_eq is not an equilibrium with tau = 0 (a tilted pendulum) or the loop
    cannot close there.
    """
    q_eq = np.asarray(q_eq, dtype=float)
    alpha, beta = q_eq[..., 2], q_eq[..., 3]
    if np.any(np.abs(np.sin(alpha) * np.cos(beta)) > 1e-12) or np.any(np.abs(np.cos(alpha) * np.sin(beta)) > 1e-12):
        raise ValueError("linearize: q_eq must be an equilibrium with tau = 0 (sin(alpha) = sin(beta) = 0)")
    if not np.all(configuration_valid(q_eq, params)):
        raise ValueError("the linkage cannot close (or is at its tangent assembly) at the equilibrium; choose "
                         "another equilibrium or link lengths")
    hessian_V = potential_hessian(q_eq, params)
    M = mass_matrix(q_eq, params)
    with np.errstate(invalid="ignore"):
        M_inv = np.linalg.inv(M)
    A = np.zeros(q_eq.shape[:-1] + (N_X, N_X))
    A[..., :N_Q, N_Q:] = np.eye(N_Q)
    A[..., N_Q:, :N_Q] = -M_inv @ hessian_V
    B = np.zeros(q_eq.shape[:-1] + (N_X, N_U))
    B[..., N_Q:, :] = M_inv[..., :, :N_U]
    return A, B


def loop_rates(q, qd, params: PlantParams) -> tuple:
    """(a3, b3, a4, b4, k3, k4) as used by the generated code: theta3' = a3 s5' + b3 theta2',
    theta3'' = a3 s5'' + b3 theta2'' + k3, likewise for theta4 (cross-checked against kinematics)."""
    q, qd = _common_batch(q, qd)
    rates = _evaluate(gen.loop_terms, _trig(_columns(q), params), _columns(qd), params.generated_args())
    return tuple(np.reshape(r, q.shape[:-1]) for r in rates)


def body_poses(q, params: PlantParams) -> dict[str, BodyPose]:
    """World poses of every body's centre of mass (for checks by finite differences and plots).

    Keys: link2, link3, link4, slider, pendulum (the pivot mass sits at link3's position).
    """
    q = np.asarray(q, dtype=float)
    s2, c2, s3, c3, s4, c4, sa, ca, sb, cb = (np.reshape(v, q.shape[:-1]) for v in _trig(_columns(q), params))
    links = params.links
    zero = np.zeros_like(s2)
    one = np.ones_like(s2)

    def planar_rotation(c, s):
        return np.stack([np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1),
                         np.stack([zero, zero, one], -1)], -2)

    def point(x, y, z=zero):
        return np.stack(np.broadcast_arrays(x, y, z), axis=-1)

    bx, by = links.L1 + links.L2 * c2, links.L2 * s2
    ox, oy = bx + 0.5 * links.L3 * c3, by + 0.5 * links.L3 * s3
    s5 = q[..., 1]
    Rx = np.stack([np.stack([one, zero, zero], -1), np.stack([zero, ca, -sa], -1),
                   np.stack([zero, sa, ca], -1)], -2)
    Ry = np.stack([np.stack([cb, zero, sb], -1), np.stack([zero, one, zero], -1),
                   np.stack([-sb, zero, cb], -1)], -2)
    R_pen = planar_rotation(c3, s3) @ Rx @ Ry
    pen = point(ox, oy) + params.pendulum_com_distance * R_pen[..., :, 2]
    identity = np.broadcast_to(np.eye(3), s2.shape + (3, 3))
    return {
        "link2": BodyPose(point(links.L1 + 0.5 * links.L2 * c2, 0.5 * links.L2 * s2), planar_rotation(c2, s2)),
        "link3": BodyPose(point(ox, oy), planar_rotation(c3, s3)),
        "link4": BodyPose(point(0.5 * links.L4 * c4, s5 + 0.5 * links.L4 * s4), planar_rotation(c4, s4)),
        "slider": BodyPose(point(zero, s5), identity),
        "pendulum": BodyPose(pen, R_pen),
    }
