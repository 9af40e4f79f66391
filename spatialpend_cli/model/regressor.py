"""The dynamics in regressor form, Y(q, q', q'') pi = [tau2, f5, 0, 0], and its base parameters.

Eq (8) with friction, M q'' + C = tau + F_friction, is linear in the standard parameters

    pi = (m2, m30, m4, m5, I2z, I3z, I4z, mp, hp, Jpx, Jpy, Jpz,
          theta2_viscous, theta2_coulomb, s5_viscous, s5_coulomb, pendulum_viscous)

(the inertial ones are derived symbolically in `model/_derive_regressor.py`; m30 = m3 + pivot mass,
hp = mp d, Jpx = Ipx + mp d^2, Jpy = Ipy + mp d^2, Jpz = Ipz; the friction columns are those of
dynamics.friction_force with its fixed v_s). The lengths and gravity are geometry, inputs of Y.

Not every standard parameter moves the dynamics on its own: link 2 turns about a fixed axis, so
m2 enters only as I2z + m2 L2^2 / 4, and the pendulum's mass sits at O_j like link 3's, so mp
enters the translational terms only as m30 + mp. `base_parameters` finds such combinations
numerically (QR with column pivoting of Y stacked over random states), so it stays right when
the model changes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _regressor_generated as gen, dynamics
from .dynamics import PlantParams

FRICTION_STANDARD = ("theta2_viscous", "theta2_coulomb", "s5_viscous", "s5_coulomb", "pendulum_viscous")
STANDARD_NAMES = gen.STANDARD_NAMES + FRICTION_STANDARD
N_STANDARD = len(STANDARD_NAMES)
PHYSICAL_NAMES = ("m2", "m3", "m4", "m5", "I2z", "I3z", "I4z", "pendulum_mass", "pendulum_com_distance", "Ipx", "Ipy",
                  "Ipz", "pivot_mass") + FRICTION_STANDARD
"""The plant's parameters an identification may fit (dynamics.PlantParams and Friction names, SI)."""


def physical_values(params: PlantParams) -> dict[str, float]:
    """{name: SI value} of every PHYSICAL_NAMES parameter of params."""
    values = dynamics.plant_parameters(params)
    values.update({name: getattr(params.friction, name) for name in FRICTION_STANDARD})
    return {name: values[name] for name in PHYSICAL_NAMES}


def standard_parameters(values) -> np.ndarray:
    """pi (N_STANDARD,) from {physical name: SI value} (all PHYSICAL_NAMES)."""
    v = values
    mp, d = v["pendulum_mass"], v["pendulum_com_distance"]
    return np.array([v["m2"], v["m3"] + v["pivot_mass"], v["m4"], v["m5"], v["I2z"], v["I3z"], v["I4z"], mp, mp * d,
                     v["Ipx"] + mp * d * d, v["Ipy"] + mp * d * d, v["Ipz"], *(v[n] for n in FRICTION_STANDARD)])


def with_physical_values(params: PlantParams, values) -> PlantParams:
    """params with the {physical name: SI value} entries of values set."""
    from dataclasses import replace

    plain = {k: v for k, v in values.items() if k in ("m2", "m3", "m4", "m5", "I2z", "I3z", "I4z", "pivot_mass")}
    inertia = tuple(values.get(k, old) for k, old in zip(("Ipx", "Ipy", "Ipz"), params.pendulum_inertia))
    friction = replace(params.friction, **{k: v for k, v in values.items() if k in FRICTION_STANDARD})
    return replace(params, **plain, pendulum_inertia=inertia, friction=friction,
                   pendulum_mass=values.get("pendulum_mass", params.pendulum_mass),
                   pendulum_com_distance=values.get("pendulum_com_distance", params.pendulum_com_distance))


def regressor(q, qd, qdd, params: PlantParams) -> np.ndarray:
    """Y (n, 4, N_STANDARD) at (n, 4) positions, rates and accelerations: Y pi = [tau2, f5, t_alpha, t_beta].

    Geometry (lengths, branch, gravity) and the Coulomb velocity scale come from params; NaN rows
    where the loop cannot close.
    """
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
    n = q.shape[0]
    links = params.links
    trig = dynamics._trig(tuple(q.T), params)
    with np.errstate(invalid="ignore", divide="ignore"):
        entries = gen.regressor_terms(trig, tuple(qd.T), tuple(qdd.T), (links.L2, links.L3, links.L4, params.gravity))
    Y = np.zeros((n, 4, N_STANDARD))
    n_inertial = len(gen.STANDARD_NAMES)
    Y[:, :, :n_inertial] = np.stack(np.broadcast_arrays(*entries), axis=-1).reshape(n, 4, n_inertial)
    v_s = params.friction.coulomb_velocity_scale
    friction = {name: n_inertial + i for i, name in enumerate(FRICTION_STANDARD)}
    Y[:, 0, friction["theta2_viscous"]] = qd[:, 0]
    Y[:, 0, friction["theta2_coulomb"]] = np.tanh(qd[:, 0] / v_s)
    Y[:, 1, friction["s5_viscous"]] = qd[:, 1]
    Y[:, 1, friction["s5_coulomb"]] = np.tanh(qd[:, 1] / v_s)
    Y[:, 2, friction["pendulum_viscous"]] = qd[:, 2]
    Y[:, 3, friction["pendulum_viscous"]] = qd[:, 3]
    return Y


def standard_jacobian(values) -> np.ndarray:
    """d pi / d(physical) (N_STANDARD, len(PHYSICAL_NAMES)) at {physical name: SI value}, exact."""
    J = np.zeros((N_STANDARD, len(PHYSICAL_NAMES)))
    col = {name: i for i, name in enumerate(PHYSICAL_NAMES)}
    row = {name: i for i, name in enumerate(STANDARD_NAMES)}
    for name in ("m2", "m4", "m5", "I2z", "I3z", "I4z", *FRICTION_STANDARD):
        J[row[name], col[name]] = 1.0
    J[row["m30"], col["m3"]] = J[row["m30"], col["pivot_mass"]] = 1.0
    J[row["Jpz"], col["Ipz"]] = 1.0
    mp, d = values["pendulum_mass"], values["pendulum_com_distance"]
    J[row["mp"], col["pendulum_mass"]] = 1.0
    J[row["hp"], col["pendulum_mass"]], J[row["hp"], col["pendulum_com_distance"]] = d, mp
    for inertia, standard in (("Ipx", "Jpx"), ("Ipy", "Jpy")):
        J[row[standard], col[inertia]] = 1.0
        J[row[standard], col["pendulum_mass"]], J[row[standard], col["pendulum_com_distance"]] = d * d, 2 * mp * d
    return J


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of the standard parameters: beta = pi[independent] + K pi[dependent]."""

    independent: tuple[str, ...]
    dependent: tuple[str, ...]
    K: np.ndarray          # (len(independent), len(dependent)), SI

    def combinations(self) -> list[str]:
        """Each base parameter as text, e.g. 'I2z + 0.0025 m2' (coefficients in SI)."""
        out = []
        for i, name in enumerate(self.independent):
            terms = [f"{'+' if k > 0 else '-'} {abs(k):.6g} {dep}" for k, dep in zip(self.K[i], self.dependent)
                     if abs(k) > 1e-9]
            out.append(" ".join([name, *terms]))
        return out


def sample_states(params: PlantParams, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd) (m, 4) of random valid states around x_e (m <= n): for structural rank checks."""
    rng = np.random.default_rng(seed)
    q = np.column_stack([math.pi / 2 + rng.uniform(-0.6, 0.6, n), rng.uniform(-0.1, 0.1, n),
                         rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n)])
    q = q[dynamics.configuration_valid(q, params)]
    return q, rng.standard_normal(q.shape), rng.standard_normal(q.shape)


def base_parameters(params: PlantParams, n_samples: int = 200, seed: int = 0, tol: float = 1e-9) -> BaseParameters:
    """The base parameters of the standard set at params' geometry (QR with column pivoting of Y
    stacked over random states, columns scaled to unit norm so the rank test is unit-free)."""
    import scipy.linalg  # here, not at the top: what imports this module without fitting pays no scipy

    Y = regressor(*sample_states(params, n_samples, seed), params).reshape(-1, N_STANDARD)
    scale = np.linalg.norm(Y, axis=0)
    _, R, pivots = scipy.linalg.qr(Y / scale, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > tol * diag[0]))
    independent, dependent = pivots[:rank], pivots[rank:]
    K_scaled = scipy.linalg.solve_triangular(R[:rank, :rank], R[:rank, rank:])
    K = K_scaled * scale[dependent] / scale[independent][:, None]     # back to SI columns
    order = np.argsort(independent)
    return BaseParameters(tuple(STANDARD_NAMES[i] for i in independent[order]),
                          tuple(STANDARD_NAMES[i] for i in dependent), K[order])
