"""Linear model at x_e and its comparison with the paper's published A, B (section 3.2, eqs 16-17).

Our (A, B) come from `dynamics.linearize` with Table 1. The paper's matrices are transcribed
below as data for comparison only; they never enter the model. NOTES item 1: they match every
sign and zero of ours but not the magnitudes, and they are self-consistent with different
effective pendulum parameters. `calibrate` finds such parameters by least squares, starting from
Table 1, so that a separate, named parameter set reproduces the published matrices.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import NamedTuple, Sequence

import numpy as np

from . import paper
from .dynamics import EQUILIBRIUM_Q, INPUT_NAMES, N_Q, N_U, N_X, STATE_NAMES, PlantParams, linearize

# The paper's A, B at x_e (section 3.2), used only for comparison and calibration.
PAPER_A, PAPER_B = paper.A, paper.B

INERTIA_NAMES = ("Ipx", "Ipy", "Ipz")
"""Fit names for the pendulum's principal inertias (the entries of PlantParams.pendulum_inertia)."""
DEFAULT_FIT = ("pendulum_mass", "pendulum_com_distance", "pivot_mass")


class LinearModel(NamedTuple):
    """x' = A x + B u, y = C x + D u (eq 17); x = STATE_NAMES, u = INPUT_NAMES, y = (theta2, s5, alpha, beta)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


class Calibration(NamedTuple):
    """Result of `calibrate`."""

    params: PlantParams               # Table 1 with the fitted values substituted
    initial: dict[str, float]         # starting values (Table 1)
    fitted: dict[str, float]          # SI
    rows: list[dict]                  # comparison_rows of the fitted model against the paper
    rms_relative: float               # root mean square of the fitted relative differences
    success: bool
    message: str


def linear_model(params: PlantParams, q_eq=EQUILIBRIUM_Q) -> LinearModel:
    """A, B from the dynamics; C picks the measured (theta2, s5, alpha, beta); D = 0."""
    A, B = linearize(params, q_eq)
    C = np.hstack([np.eye(N_Q), np.zeros((N_Q, N_X - N_Q))])
    return LinearModel(A, B, C, np.zeros((N_Q, N_U)))


def compared_entries() -> list[tuple[str, int, int]]:
    """(matrix, row, column) of the entries that the dynamics determine and the paper prints non-zero.

    The first four rows of A (q' = q') are kinematic identities; the acceleration rows of A
    against the rates and against (theta2, s5) are exact zeros in both (no damping, and the
    linkage is horizontal), which `structural_zeros_agree` checks separately.
    """
    entries = [("A", i, j) for i in range(N_Q, N_X) for j in range(N_X) if PAPER_A[i, j] != 0]
    entries += [("B", i, j) for i in range(N_Q, N_X) for j in range(N_U) if PAPER_B[i, j] != 0]
    return entries


def _entry_label(matrix: str, i: int, j: int) -> str:
    column = STATE_NAMES[j] if matrix == "A" else INPUT_NAMES[j]
    return f"{matrix}[{STATE_NAMES[i]}, {column}]"


def relative_differences(A: np.ndarray, B: np.ndarray, target_A=PAPER_A, target_B=PAPER_B) -> np.ndarray:
    """(ours - target) / |target| over `compared_entries` (target: the paper's matrices)."""
    mats = {"A": (A, target_A), "B": (B, target_B)}
    return np.array([(mats[m][0][i, j] - mats[m][1][i, j]) / abs(mats[m][1][i, j])
                     for m, i, j in compared_entries()])


def comparison_rows(A: np.ndarray, B: np.ndarray) -> list[dict]:
    """Entry-by-entry table: entry, ours, paper, relative_difference ((ours - paper) / |paper|)."""
    mats = {"A": (A, PAPER_A), "B": (B, PAPER_B)}
    rows = []
    for (m, i, j), rel in zip(compared_entries(), relative_differences(A, B)):
        rows.append({"entry": _entry_label(m, i, j), "ours": float(mats[m][0][i, j]),
                     "paper": float(mats[m][1][i, j]), "relative_difference": float(rel)})
    return rows


def structural_zeros_agree(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> bool:
    """Every entry the paper prints as 0 is zero in ours, and the identity block of A is the same."""
    scale_A, scale_B = np.abs(A).max(), np.abs(B).max()
    zeros_A = np.all(np.abs(A[PAPER_A == 0]) <= tol * scale_A)
    zeros_B = np.all(np.abs(B[PAPER_B == 0]) <= tol * scale_B)
    identity = np.allclose(A[:N_Q], PAPER_A[:N_Q])
    return bool(zeros_A and zeros_B and identity)


def signs_agree(A: np.ndarray, B: np.ndarray) -> bool:
    return bool(np.all(np.sign(A) == np.sign(PAPER_A)) and np.all(np.sign(B) == np.sign(PAPER_B)))


def controllability_rank(A: np.ndarray, B: np.ndarray) -> int:
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return int(np.linalg.matrix_rank(np.hstack(blocks)))


def observability_rank(A: np.ndarray, C: np.ndarray) -> int:
    return controllability_rank(A.T, C.T)


def gravity_stiffness_from_matrices(A: np.ndarray, B: np.ndarray) -> float:
    """Gravity stiffness m g l implied by (A, B) at x_e, in N m/rad.

    At x_e, A[a'', p] = m g l (M^-1)[a, p] for an actuated a and a pendulum angle p, and
    B[p'', a] = (M^-1)[p, a]; M^-1 is symmetric, so each of the four (a, p) pairs gives m g l
    (least squares over them). NOTES item 1: about 0.162 for the paper's matrices, where Table 1
    gives m_pen g Lp/2 = 0.112.
    """
    ours = np.array([A[N_Q + a, 2 + p] for a in range(2) for p in range(2)])
    inverse_mass = np.array([B[N_Q + 2 + p, a] for a in range(2) for p in range(2)])
    return float(ours @ inverse_mass / (inverse_mass @ inverse_mass))


def complex_list(values: np.ndarray) -> list[list[float]]:
    """Eigenvalues as [[re, im], ...] sorted by real part (JSON has no complex numbers)."""
    values = np.sort_complex(np.asarray(values))
    return [[float(v.real), float(v.imag)] for v in values]


def matrix_records(matrix: np.ndarray, row_names: Sequence[str], column_names: Sequence[str]) -> list[dict]:
    """A matrix as one record per row, the first field naming the row (what A.csv ... hold)."""
    return [{"row": row, **{column: float(v) for column, v in zip(column_names, values)}}
            for row, values in zip(row_names, np.asarray(matrix, dtype=float))]


def linearization_summary(model: LinearModel, q_eq) -> dict:
    """Eigenvalues, ranks and the comparison with the paper's A, B (section 3.2, NOTES item 1)."""
    rows = comparison_rows(model.A, model.B)
    return {
        "equilibrium_q": [float(v) for v in q_eq],
        "eigenvalues": complex_list(np.linalg.eigvals(model.A)),                     # [re, im]
        "paper_eigenvalues": complex_list(np.linalg.eigvals(PAPER_A)),
        "controllability_rank": controllability_rank(model.A, model.B),
        "observability_rank": observability_rank(model.A, model.C),
        "signs_agree_with_paper": signs_agree(model.A, model.B),
        "zeros_agree_with_paper": structural_zeros_agree(model.A, model.B),
        "gravity_stiffness_Nm_per_rad": gravity_stiffness_from_matrices(model.A, model.B),
        "paper_gravity_stiffness_Nm_per_rad": gravity_stiffness_from_matrices(PAPER_A, PAPER_B),
        "max_abs_relative_difference": max(abs(r["relative_difference"]) for r in rows),
    }


def get_parameter(params: PlantParams, name: str) -> float:
    if name in INERTIA_NAMES:
        return float(params.pendulum_inertia[INERTIA_NAMES.index(name)])
    return float(getattr(params, name))


def set_parameters(params: PlantParams, values: dict[str, float]) -> PlantParams:
    """Copy of params with fit values substituted (names: PlantParams float fields or Ipx, Ipy, Ipz)."""
    inertia = list(params.pendulum_inertia)
    plain = {}
    for name, value in values.items():
        if name in INERTIA_NAMES:
            inertia[INERTIA_NAMES.index(name)] = float(value)
        else:
            plain[name] = float(value)
    return replace(params, pendulum_inertia=tuple(inertia), **plain)


def fittable_names() -> tuple[str, ...]:
    """Masses, inertias, the CoM distance and the pivot mass: what the linear model depends on.

    (pendulum_length enters only through with_pendulum_length, gravity is not a design parameter.)
    """
    floats = tuple(f.name for f in fields(PlantParams)
                   if f.type in ("float", float) and f.name not in ("pendulum_length", "gravity"))
    return floats + INERTIA_NAMES


_TYPICAL_SCALE = {"pivot_mass": 0.05}  # kg: a start value of zero gives no scale of its own


def calibrate(
    params: PlantParams, fit: Sequence[str] = DEFAULT_FIT, q_eq=EQUILIBRIUM_Q,
    target_A: np.ndarray = PAPER_A, target_B: np.ndarray = PAPER_B,
) -> Calibration:
    """Least-squares fit of `fit` so that linearize(params, q_eq) reproduces PAPER_A, PAPER_B.

    (Other targets with the same non-zero pattern can be given, e.g. to check that the fit
    recovers known parameters.)

    Residuals: the relative differences over `compared_entries` (16 printed non-zero entries; the
    paper prints 2-3 significant digits, so each entry counts alike). Starts from `params`
    (Table 1); every fitted parameter is kept non-negative. Does not change `params`.
    """
    unknown = [name for name in fit if name not in fittable_names()]
    if unknown or not fit:
        raise ValueError(f"calibrate: cannot fit {unknown or 'nothing'}; choose from {', '.join(fittable_names())}")
    initial = {name: get_parameter(params, name) for name in fit}
    scale = np.array([abs(v) or _TYPICAL_SCALE.get(name, 1.0) for name, v in initial.items()])

    def residuals(x):
        trial = set_parameters(params, dict(zip(fit, x * scale)))
        A, B = linearize(trial, q_eq)
        return relative_differences(A, B, target_A, target_B)

    from scipy.optimize import least_squares  # here: what imports this module without fitting pays no scipy

    result = least_squares(residuals, np.array(list(initial.values())) / scale, bounds=(0.0, np.inf),
                           x_scale=1.0, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    fitted = dict(zip(fit, (float(v) for v in result.x * scale)))
    fitted_params = set_parameters(params, fitted)
    A, B = linearize(fitted_params, q_eq)
    rel = relative_differences(A, B, target_A, target_B)
    return Calibration(fitted_params, initial, fitted, comparison_rows(A, B),
                       float(np.sqrt(np.mean(rel**2))), bool(result.success), str(result.message))
