"""Kinematics of the PRRRR actuation mechanism (paper section 2.1, eqs 1-4 and the Appendix).

Geometry (NOTES.md "Readings"): A = (L1, 0) is the fixed crank pivot, B = A + L2 e(theta2),
C = B + L3 e(theta3) = D + L4 e(theta4), the slider D = (0, s5) moves along the y axis, and the
pendulum pivot O_j is the midpoint of link 3; e(phi) = (cos phi, sin phi).

Everything is SI (rad, m) and vectorised over broadcastable arrays: a whole 360 x 601 input grid
is one call. The fields of `LinkLengths` may themselves be arrays (a GA population with a
trailing grid axis broadcast against it). Inputs where the loop cannot close come back as NaN
with `valid == False`; nothing here raises or warns for such points.

Internally the loop closure is solved as a two-circle intersection that yields the unit vectors
e(theta3), e(theta4) directly, so the grid maps and the GA fitness need no inverse trigonometry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

BRANCH_POSITIVE = +1
"""Assembly branch with sin(theta3 - theta4) > 0: the paper's branch (NOTES.md)."""
BRANCH_NEGATIVE = -1
"""The mirror assembly, sin(theta3 - theta4) < 0."""


@dataclass(frozen=True)
class LinkLengths:
    """Link lengths in metres (floats, or arrays broadcastable against the joint arrays)."""

    L1: float
    L2: float
    L3: float
    L4: float


class LoopClosure(NamedTuple):
    """Passive joint angles of eqs (1)-(2); NaN where `valid` is False."""

    theta3: np.ndarray
    theta4: np.ndarray
    valid: np.ndarray  # bool: the loop closes at a regular (non-tangent) configuration


class UnitVectors(NamedTuple):
    """cos/sin of theta2, theta3, theta4 for one set of inputs (NaN where the loop is open)."""

    c2: np.ndarray
    s2: np.ndarray
    c3: np.ndarray
    s3: np.ndarray
    c4: np.ndarray
    s4: np.ndarray
    valid: np.ndarray


class PivotCondition(NamedTuple):
    """Pivot position (eqs 3-4), its local condition index and the loop's sin(theta3 - theta4)."""

    x: np.ndarray
    y: np.ndarray
    lci: np.ndarray
    sin34: np.ndarray
    valid: np.ndarray


def _check_branch(branch: int) -> None:
    if branch not in (BRANCH_POSITIVE, BRANCH_NEGATIVE):
        raise ValueError(f"branch must be {BRANCH_POSITIVE} or {BRANCH_NEGATIVE}, got {branch!r}")


def closure_unit_vectors(
    cos2: np.ndarray, sin2: np.ndarray, s5: np.ndarray, links: LinkLengths, branch: int = BRANCH_POSITIVE
) -> UnitVectors:
    """Solve eqs (1)-(2) in closed form as the intersection of two circles.

    C lies on the circle of radius L3 about B and on the circle of radius L4 about D. With
    d = D - B, C - B = p d + sigma q perp(d), p = (L3^2 - L4^2 + |d|^2) / (2 |d|^2),
    q = sqrt(L3^2 / |d|^2 - p^2), perp(d) = (-d_y, d_x). Then
    sin(theta3 - theta4) = cross(e4, e3) = -sigma q |d|^2 / (L3 L4), so the paper's branch
    (sin(theta3 - theta4) > 0) is sigma = -1, i.e. sigma = -branch.
    The loop closes where q^2 > 0, i.e. |L3 - L4| < |D - B| < L3 + L4 (tangent assemblies,
    q = 0, are excluded: the passive rates are undefined there).
    """
    _check_branch(branch)
    L1, L2, L3, L4 = links.L1, links.L2, links.L3, links.L4
    with np.errstate(invalid="ignore", divide="ignore"):
        bx = L1 + L2 * cos2
        by = L2 * sin2
        dx = -bx
        dy = s5 - by
        dist2 = dx * dx + dy * dy
        p = (L3 * L3 - L4 * L4 + dist2) / (2.0 * dist2)
        q2 = L3 * L3 / dist2 - p * p
        valid = q2 > 0.0
        q = np.sqrt(np.where(valid, q2, np.nan)) if getattr(valid, "ndim", 0) else np.sqrt(q2 if valid else np.nan)
        sigma_q = -branch * q
        cbx = p * dx - sigma_q * dy  # C - B
        cby = p * dy + sigma_q * dx
        c3 = cbx / L3
        s3 = cby / L3
        c4 = (cbx - dx) / L4  # C - D = (C - B) - (D - B)
        s4 = (cby - dy) / L4
    shape = getattr(valid, "shape", ())
    if getattr(cos2, "shape", ()) != shape or getattr(sin2, "shape", ()) != shape:     # s5 broadcast them
        cos2, sin2 = np.broadcast_to(cos2, shape), np.broadcast_to(sin2, shape)
    return UnitVectors(cos2, sin2, c3, s3, c4, s4, valid)


def loop_closure(theta2, s5, links: LinkLengths, branch: int = BRANCH_POSITIVE) -> LoopClosure:
    """Passive angles theta3, theta4 in (-pi, pi] from the inputs (theta2, s5), eqs (1)-(2)."""
    theta2 = np.asarray(theta2, dtype=float)
    u = closure_unit_vectors(np.cos(theta2), np.sin(theta2), np.asarray(s5, dtype=float), links, branch)
    return LoopClosure(np.arctan2(u.s3, u.c3), np.arctan2(u.s4, u.c4), u.valid)


def pivot_position(theta2, theta3, links: LinkLengths) -> tuple[np.ndarray, np.ndarray]:
    """Pivot O_j, the midpoint of link 3: eqs (3)-(4)."""
    x = links.L1 + links.L2 * np.cos(theta2) + 0.5 * links.L3 * np.cos(theta3)
    y = links.L2 * np.sin(theta2) + 0.5 * links.L3 * np.sin(theta3)
    return x, y


def _angles_to_unit_vectors(theta2, theta3, theta4) -> UnitVectors:
    theta2, theta3, theta4 = (np.asarray(a, dtype=float) for a in (theta2, theta3, theta4))
    valid = np.isfinite(theta3) & np.isfinite(theta4)
    return UnitVectors(np.cos(theta2), np.sin(theta2), np.cos(theta3), np.sin(theta3),
                       np.cos(theta4), np.sin(theta4), valid)


def _velocity_coefficients(u: UnitVectors, links: LinkLengths):
    """(a3, b3, a4, b4, sin(theta3 - theta4)) from unit vectors; see `velocity_coefficients`."""
    with np.errstate(invalid="ignore", divide="ignore"):
        sin34 = u.s3 * u.c4 - u.c3 * u.s4
        sin24 = u.s2 * u.c4 - u.c2 * u.s4
        sin23 = u.s2 * u.c3 - u.c2 * u.s3
        regular = sin34 != 0.0
        inv = np.where(regular, 1.0 / np.where(regular, sin34, 1.0), np.nan)
        a3 = -u.s4 * inv / links.L3
        b3 = -links.L2 * sin24 * inv / links.L3
        a4 = -u.s3 * inv / links.L4
        b4 = -links.L2 * sin23 * inv / links.L4
    return a3, b3, a4, b4, sin34


def velocity_coefficients(theta2, theta3, theta4, links: LinkLengths):
    """Velocity coefficients of the Appendix: theta3' = a3 s5' + b3 theta2', theta4' = a4 s5' + b4 theta2'.

    Projecting the differentiated loop (eqs 1-2) on e(theta4) and e(theta3):
    a3 = -sin(theta4) / (L3 sin(theta3 - theta4)),  b3 = -L2 sin(theta2 - theta4) / (L3 sin(theta3 - theta4)),
    a4 = -sin(theta3) / (L4 sin(theta3 - theta4)),  b4 = -L2 sin(theta2 - theta3) / (L4 sin(theta3 - theta4)).
    Units: a3, a4 in rad/m; b3, b4 dimensionless. NaN where sin(theta3 - theta4) = 0.
    """
    a3, b3, a4, b4, _ = _velocity_coefficients(_angles_to_unit_vectors(theta2, theta3, theta4), links)
    return a3, b3, a4, b4


def acceleration_terms(theta2, theta3, theta4, theta2_dot, s5_dot, links: LinkLengths):
    """Velocity-product terms (c3, c4) of the passive accelerations.

    theta3'' = a3 s5'' + b3 theta2'' + c3 and theta4'' = a4 s5'' + b4 theta2'' + c4, with
    c3 = -(L2 cos(theta2 - theta4) theta2'^2 + L3 cos(theta3 - theta4) theta3'^2 - L4 theta4'^2) / (L3 sin(theta3 - theta4)),
    c4 = -(L2 cos(theta2 - theta3) theta2'^2 + L3 theta3'^2 - L4 cos(theta3 - theta4) theta4'^2) / (L4 sin(theta3 - theta4)).
    c3 is the Appendix's k_c1; the Appendix's k_c2 has the opposite overall sign (a misprint,
    checked against finite differences in the tests).
    """
    u = _angles_to_unit_vectors(theta2, theta3, theta4)
    a3, b3, a4, b4, sin34 = _velocity_coefficients(u, links)
    with np.errstate(invalid="ignore", divide="ignore"):
        w3 = a3 * s5_dot + b3 * theta2_dot
        w4 = a4 * s5_dot + b4 * theta2_dot
        cos24 = u.c2 * u.c4 + u.s2 * u.s4
        cos23 = u.c2 * u.c3 + u.s2 * u.s3
        cos34 = u.c3 * u.c4 + u.s3 * u.s4
        c3 = -(links.L2 * cos24 * theta2_dot**2 + links.L3 * cos34 * w3**2 - links.L4 * w4**2) / (links.L3 * sin34)
        c4 = -(links.L2 * cos23 * theta2_dot**2 + links.L3 * w3**2 - links.L4 * cos34 * w4**2) / (links.L4 * sin34)
    return c3, c4


def _pivot_jacobian(u: UnitVectors, links: LinkLengths):
    """Entries (j11, j12, j21, j22) of d(x, y)/d(theta2, s5) and sin(theta3 - theta4)."""
    a3, b3, _, _, sin34 = _velocity_coefficients(u, links)
    half = 0.5 * links.L3
    with np.errstate(invalid="ignore"):
        j11 = -links.L2 * u.s2 - half * u.s3 * b3
        j12 = -half * u.s3 * a3
        j21 = links.L2 * u.c2 + half * u.c3 * b3
        j22 = half * u.c3 * a3
    return j11, j12, j21, j22, sin34


def pivot_jacobian(theta2, theta3, theta4, links: LinkLengths) -> np.ndarray:
    """Jacobian of O_j (eqs 3-4) w.r.t. (theta2, s5), shape (..., 2, 2), columns theta2 (m/rad), s5 (m/m).

    det J = (L2 L3 / 2) a3 sin(theta3 - theta2): it vanishes where link 4 is horizontal (a3 = 0)
    or links 2 and 3 are in line (NOTES item 7), inside an otherwise complete joint space.
    """
    j11, j12, j21, j22, _ = _pivot_jacobian(_angles_to_unit_vectors(theta2, theta3, theta4), links)
    j11, j12, j21, j22 = np.broadcast_arrays(j11, j12, j21, j22)
    return np.stack([np.stack([j11, j12], axis=-1), np.stack([j21, j22], axis=-1)], axis=-2)


def _lci_2x2(j11, j12, j21, j22):
    """1/kappa of a 2x2 matrix without an SVD.

    sigma1 sigma2 = |det J| and sigma1^2 + sigma2^2 = ||J||_F^2 = F, so
    1/kappa = sigma2/sigma1 = |det J| / sigma1^2 = 2 |det J| / (F + sqrt(F^2 - 4 det^2)),
    a form without cancellation near singularity.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        det = np.abs(j11 * j22 - j12 * j21)
        frob2 = j11 * j11 + j12 * j12 + j21 * j21 + j22 * j22
        disc = np.sqrt(np.maximum(frob2 * frob2 - 4.0 * det * det, 0.0))
        return 2.0 * det / (frob2 + disc)


def local_condition_index(jacobian) -> np.ndarray:
    """Local condition index 1/kappa, kappa = ||J||_2 ||J^-1||_2 (section 2.2, below eq 5), in [0, 1].

    `jacobian` has shape (..., 2, 2). The value depends on the units of J; with SI inputs the
    theta2 column is in m/rad and the s5 column in m/m (a characteristic length of 1 m).
    NaN entries give NaN; a singular J gives 0.
    """
    J = np.asarray(jacobian, dtype=float)
    return _lci_2x2(J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1])


def pivot_condition(
    cos2: np.ndarray, sin2: np.ndarray, s5: np.ndarray, links: LinkLengths, branch: int = BRANCH_POSITIVE
) -> PivotCondition:
    """Pivot position, LCI and sin(theta3 - theta4) straight from the inputs (fast path of the maps and eq 5).

    Takes cos/sin of theta2 so that callers that evaluate many designs on one grid compute them once.
    """
    u = closure_unit_vectors(cos2, sin2, s5, links, branch)
    j11, j12, j21, j22, sin34 = _pivot_jacobian(u, links)
    with np.errstate(invalid="ignore"):
        x = links.L1 + links.L2 * u.c2 + 0.5 * links.L3 * u.c3
        y = links.L2 * u.s2 + 0.5 * links.L3 * u.s3
    return PivotCondition(x, y, _lci_2x2(j11, j12, j21, j22), sin34, u.valid)


# ---------------------------------------------------------------------------------------------
# Input grid, workspace (Figure 3) and joint space (Figure 4)


class InputGrid(NamedTuple):
    """1-D input axes: theta2 (rad), s5 (m). Grid arrays are (n_theta2, n_s5) with 'ij' indexing."""

    theta2: np.ndarray
    s5: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return (self.theta2.size, self.s5.size)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        return np.meshgrid(self.theta2, self.s5, indexing="ij")


def _axis(lo: float, hi: float, step: float, include_end: bool) -> np.ndarray:
    if not (step > 0 and hi > lo):
        raise ValueError(f"need step > 0 and an increasing range, got [{lo}, {hi}] step {step}")
    # round() so that e.g. 600 mm / 1 mm gives exactly 600 intervals despite floating point
    n = int(round((hi - lo) / step))
    return lo + step * np.arange(n + 1 if include_end else n)


def input_grid(theta2_min: float, theta2_max: float, theta2_step: float,
               s5_min: float, s5_max: float, s5_step: float) -> InputGrid:
    """The paper's finite input set (section 2.2): theta2 on [min, max) (a full turn must not count
    0 and 2 pi twice), s5 on [min, max] inclusive. SI units.

    The paper's grid, theta2 in [0, 360) deg and s5 in [-300, 300] mm with steps 1 deg and 1 mm,
    has 360 x 601 points.
    """
    return InputGrid(_axis(theta2_min, theta2_max, theta2_step, include_end=False),
                     _axis(s5_min, s5_max, s5_step, include_end=True))


class WorkspaceMap(NamedTuple):
    """Per input point (shape (n_theta2, n_s5)): inputs, pivot, LCI and masks."""

    theta2: np.ndarray
    s5: np.ndarray
    x: np.ndarray
    y: np.ndarray
    lci: np.ndarray
    sin34: np.ndarray
    valid: np.ndarray
    near_singular: np.ndarray


def near_singular_mask(lci, sin34, valid, lci_tol: float, loop_sin_tol: float) -> np.ndarray:
    """Valid points close to a singularity.

    Two kinds: the pivot Jacobian is ill-conditioned (LCI < lci_tol; NOTES item 7, where the
    pendulum pivot loses a direction of motion) or the loop itself is close to its tangent
    assembly (|sin(theta3 - theta4)| < loop_sin_tol, where the passive rates blow up).
    """
    with np.errstate(invalid="ignore"):
        return valid & ((lci < lci_tol) | (np.abs(sin34) < loop_sin_tol))


def workspace_map(grid: InputGrid, links: LinkLengths, branch: int = BRANCH_POSITIVE,
                  lci_tol: float = 0.02, loop_sin_tol: float = 0.1) -> WorkspaceMap:
    """Pivot points, LCI and reachability over the whole input grid (Figures 3 and 4)."""
    theta2, s5 = grid.mesh()
    pc = pivot_condition(np.cos(theta2), np.sin(theta2), s5, links, branch)
    return WorkspaceMap(theta2, s5, pc.x, pc.y, pc.lci, pc.sin34, pc.valid,
                        near_singular_mask(pc.lci, pc.sin34, pc.valid, lci_tol, loop_sin_tol))


UNREACHABLE = 0
REACHABLE = 1
NEAR_SINGULAR = 2
JOINT_CLASS_NAMES = {UNREACHABLE: "unreachable", REACHABLE: "reachable", NEAR_SINGULAR: "near_singular"}


def joint_space_classes(wmap: WorkspaceMap) -> np.ndarray:
    """Joint-space classification (Figure 4), int8 codes UNREACHABLE / REACHABLE / NEAR_SINGULAR."""
    classes = np.where(wmap.valid, REACHABLE, UNREACHABLE).astype(np.int8)
    classes[wmap.near_singular] = NEAR_SINGULAR
    return classes


def reachable_fraction(wmap: WorkspaceMap) -> float:
    """Fraction of the input grid where the loop closes (near-singular points count as reachable)."""
    return float(np.mean(wmap.valid))


class Density(NamedTuple):
    """Binned pivot points: counts and mean LCI per bin (NaN in empty bins); edges in metres."""

    counts: np.ndarray  # (n_x_bins, n_y_bins)
    mean_lci: np.ndarray
    x_edges: np.ndarray
    y_edges: np.ndarray


MAX_DENSITY_BINS = 10_000_000    # the default 5 mm bins cut the paper's workspace into ~8 000


def workspace_density(wmap: WorkspaceMap, bin_size: float) -> Density:
    """Density of the reachable pivot points in the plane (Figure 3), square bins of `bin_size` m."""
    x, y, lci = wmap.x[wmap.valid], wmap.y[wmap.valid], wmap.lci[wmap.valid]
    if x.size == 0:
        edges = np.array([0.0, bin_size])
        return Density(np.zeros((1, 1)), np.full((1, 1), np.nan), edges, edges)
    x_bins = np.ceil(x.max() / bin_size) - np.floor(x.min() / bin_size) + 1.0
    y_bins = np.ceil(y.max() / bin_size) - np.floor(y.min() / bin_size) + 1.0
    if x_bins * y_bins > MAX_DENSITY_BINS:
        raise ValueError(f"bins of {bin_size * 1e3:g} mm would cut the workspace into {x_bins * y_bins:.3g} bins; "
                         f"at most {MAX_DENSITY_BINS:.0e} are allowed (raise workspace.density_bin_mm)")
    x_edges = np.arange(np.floor(x.min() / bin_size), np.ceil(x.max() / bin_size) + 1.0) * bin_size
    y_edges = np.arange(np.floor(y.min() / bin_size), np.ceil(y.max() / bin_size) + 1.0) * bin_size
    counts, _, _ = np.histogram2d(x, y, bins=(x_edges, y_edges))
    lci_sum, _, _ = np.histogram2d(x, y, bins=(x_edges, y_edges), weights=lci)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_lci = np.where(counts > 0, lci_sum / counts, np.nan)
    return Density(counts, mean_lci, x_edges, y_edges)
