"""Section 3.2: the linearisation about x_e, the calibrated parameter set, the LQG design (Figure 5)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from ..config import Config, with_sections
from ..figures.plots import Plot
from ..model.linearize import matrix_records
from .engine import StageResult


def _spectral_abscissa(matrix: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvals(matrix).real))


def lqg_structure(A: np.ndarray, B: np.ndarray, C: np.ndarray, K_r: np.ndarray, K_f: np.ndarray,
                  noise_model: str, impulse_duration_s: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Blocks and signals of the LQG loop (eqs 17, 22-24, 28-30), sized from the design matrices.

    The plant is the nonlinear one (eq 8) the simulator integrates; A, B, C are its linearisation,
    used by the filter. Returns (blocks, signals) for :func:`figures.lqg_block_diagram`.
    """
    n_x, n_u, n_y = A.shape[0], B.shape[1], C.shape[0]
    blocks = pd.DataFrame([
        ("gain", f"LQR gain (eq 20)\nu = -K_r x_hat\nK_r: {K_r.shape[0]}x{K_r.shape[1]}\n"
                 f"Re eig(A-BK_r) <= {_spectral_abscissa(A - B @ K_r):.2f}"),
        ("sum_u", "+"),
        ("plant", f"nonlinear plant (eq 8)\n{n_x} states, inputs tau2, f5\n"
                  f"max Re eig(A) = {_spectral_abscissa(A):+.2f} 1/s"),
        ("sum_y", "+"),
        ("kalman", f"Kalman filter (eqs 22-24)\nx_hat' = A x_hat + B u + K_f (y - C x_hat)\n"
                   f"K_f: {K_f.shape[0]}x{K_f.shape[1]}, noise model '{noise_model}'\n"
                   f"max Re eig(A - K_f C) = {_spectral_abscissa(A - K_f @ C):+.2f} 1/s"),
        ("w_d", "w_d\nactuator noise on tau2, f5"),
        ("impulse", f"impulse\n{impulse_duration_s * 1e3:g} ms torque on alpha or beta"),
        ("w_n", "w_n\nmeasurement noise on y"),
    ], columns=["block", "label"])
    signals = pd.DataFrame([
        ("gain", "sum_u", f"u [{n_u}]"),
        ("w_d", "sum_u", f"w_d [{n_u}]"),
        ("sum_u", "plant", "u + w_d"),
        ("impulse", "plant", "[1]"),
        ("plant", "sum_y", f"y = C x [{n_y}]"),
        ("w_n", "sum_y", f"w_n [{n_y}]"),
        ("sum_y", "kalman", f"y + w_n [{n_y}]"),
        ("gain", "kalman", "u"),
        ("kalman", "gain", f"x_hat [{n_x}]"),
    ], columns=["source", "target", "label"])
    return blocks, signals


def _matrix_table(matrix: np.ndarray, rows: Sequence[str], columns: Sequence[str]) -> pd.DataFrame:
    return pd.DataFrame(matrix_records(matrix, rows, columns))


def _entries(name: str, matrix: np.ndarray) -> dict[str, float]:
    return {f"{name}[{i},{j}]": float(v) for (i, j), v in np.ndenumerate(matrix)}


def stage_linearize(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Section 3.2: A, B of the nonlinear plant about x_e, derived from Table 1."""
    from ..model import dynamics

    q_eq = np.asarray(cfg.equilibrium_q())
    A, B = (np.asarray(m, dtype=float) for m in dynamics.linearize(cfg.plant_params(), q_eq))
    eigenvalues = np.linalg.eigvals(A)
    unstable = np.sort(eigenvalues.real[eigenvalues.real > 1e-9])[::-1]
    return StageResult(
        tables={"linearization_A": _matrix_table(A, dynamics.STATE_NAMES, dynamics.STATE_NAMES),
                "linearization_B": _matrix_table(B, dynamics.STATE_NAMES, dynamics.INPUT_NAMES)},
        values={**_entries("A", A), **_entries("B", B)},
        notes=[f"x_e: theta2 = {cfg.equilibrium.theta2_deg:g} deg, s5 = {cfg.equilibrium.s5_mm:g} mm, pendulum upright "
               "(NOTES reading); A, B from the derived dynamics with Table 1, not tuned to the paper (NOTES item 1)",
               "open-loop unstable eigenvalues of A: " + ", ".join(f"{v:.3f}" for v in unstable) + " 1/s"],
    )


def _calibrated_settings(path: Path) -> Callable[[Config, bool], dict[str, Any]]:
    """The calibrated config's plant keys (``spatialpend calibrate --write-config`` writes them)."""
    def settings(cfg: Config, quick: bool) -> dict[str, Any]:
        from ..config import read_config_sections

        return {"file": Path(path).name, "plant": read_config_sections(Path(path)).get("plant", {})}
    return settings


def stage_calibrated(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Section 3.2, NOTES item 1: A, B from Table 1 and from the calibrated parameters, beside the paper's."""
    from ..model import linearize as lin

    calibrated = with_sections(cfg, {"plant": settings["plant"]}, "report stage settings")
    q_eq = np.asarray(cfg.equilibrium_q())
    models = {"table1": lin.linear_model(cfg.plant_params(), q_eq), "calibrated": lin.linear_model(calibrated.plant_params(), q_eq)}
    rows = []
    for name, model in models.items():
        for row in lin.comparison_rows(model.A, model.B):
            rows.append({"parameters": name, **row})
    table = pd.DataFrame(rows)
    rms = {name: float(np.sqrt(np.mean(np.square(lin.relative_differences(m.A, m.B))))) for name, m in models.items()}
    stiffness = {name: lin.gravity_stiffness_from_matrices(m.A, m.B) for name, m in models.items()}
    fitted = ", ".join(f"{key} = {value:.4g}" for key, value in settings["plant"].items())
    return StageResult(
        tables={"calibration_A_B": table},
        notes=[f"Table 1: A, B entries differ from the paper's by {100 * rms['table1']:.1f} % (rms); gravity stiffness "
               f"m g l = {stiffness['table1']:.3f} N m/rad",
               f"calibrated parameters ({settings['file']}: {fitted}): {100 * rms['calibrated']:.2f} % (rms), "
               f"m g l = {stiffness['calibrated']:.3f} N m/rad; the paper's matrices imply "
               f"{lin.gravity_stiffness_from_matrices(lin.PAPER_A, lin.PAPER_B):.3f} N m/rad",
               "every figure of this report uses the configured (Table 1) parameters, not the calibrated ones"],
    )


def stage_lqg(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """Section 3.2, Figure 5: K_r (eqs 18-21), the Kalman gain (eqs 22-27) and the loop's block diagram."""
    from ..control import lqg
    from ..model import dynamics

    design = lqg.LQG.from_config(cfg)  # the controller the simulations run
    A, B, K_r, K_f, C = design.A, design.B, design.K_r, design.K_f, lqg.OUTPUT_MATRIX
    blocks, signals = lqg_structure(A, B, C, K_r, K_f, cfg.kalman.noise_model, cfg.disturbance.impulse_duration_s)
    diagram = pd.concat([blocks.assign(kind="block"), signals.assign(kind="signal")], ignore_index=True)
    return StageResult(
        tables={"fig05_lqg_diagram": diagram[["kind", "block", "source", "target", "label"]],
                "lqg_K_r": _matrix_table(K_r, dynamics.INPUT_NAMES, dynamics.STATE_NAMES),
                "lqg_K_f": _matrix_table(K_f, dynamics.STATE_NAMES, dynamics.OUTPUT_NAMES)},
        figures={"fig05_lqg_diagram": Plot(diagram, lambda _: _block_diagram(blocks, signals),
                                           "The paper's Figure 5: the LQG loop as simulated, sized from this "
                                           "design (gain, plant and filter eigenvalues in the blocks).")},
        values=_entries("K_r", K_r),
        notes=[f"Q = diag(1, 1, 1, 1, 1, 1, rho, rho), rho = {cfg.lqr.rho:g}; R = gamma I, gamma = {cfg.lqr.gamma:g} "
               "(symmetric reading of the printed Q, NOTES item 3)",
               f"closed loop: max Re eig(A - B K_r) = {_spectral_abscissa(A - B @ K_r):.3f} 1/s, "
               f"max Re eig(A - K_f C) = {_spectral_abscissa(A - K_f @ C):.3f} 1/s; "
               f"Kalman noise model '{cfg.kalman.noise_model}' (NOTES item 11)"],
    )



def _block_diagram(blocks: pd.DataFrame, signals: pd.DataFrame):
    from ..figures import paper as figures

    return figures.lqg_block_diagram(blocks, signals)
