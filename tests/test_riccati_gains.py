"""The continuous LQR and Kalman gains, computed without python-control, are python-control's
`lqr` and `lqe` to the last bit: on the default, rig and calibrated configs and the length study
(issue: every CSV and PNG of the report unchanged)."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from spatialpend_cli.config import DEFAULT_CONFIG, SHIPPED_CONFIGS_DIR, load_config
from spatialpend_cli.control.lqg import (
    LQG,
    OUTPUT_MATRIX,
    kalman_gain,
    kalman_noise_model,
    lqr_gain,
    lqr_weights,
    plant_linearisation,
    quadratic_cost,
)
from spatialpend_cli.model import dynamics

CASES = [("default.yaml", []), ("rig.yaml", []), ("paper_calibrated.yaml", []),
         ("sosmc_printed.yaml", []), ("default.yaml", ["kalman.noise_model=full"]),
         ("default.yaml", ["kalman.process_noise_pendulum_Nm=0"]), ("default.yaml", ["plant.pendulum_length_mm=1200"]),
         ("default.yaml", ["lqr.rho=0.2", "lqr.gamma=0.5"])]


def python_control_lqr(A, B, rho, gamma):
    Q, R = lqr_weights(rho, gamma)
    return np.asarray(ct.lqr(A, B, Q, R, method="scipy")[0])


def python_control_lqe(A, G, Q_se, R_se):
    """kalman_gain as it was written with python-control's lqe."""
    W = G @ Q_se @ G.T
    W = 0.5 * (W + W.T)
    L = np.linalg.cholesky(R_se)
    K_normalised, _, _ = ct.lqe(A, np.eye(A.shape[0]), np.linalg.solve(L, OUTPUT_MATRIX), W, np.eye(len(R_se)),
                                method="scipy")
    return np.asarray(K_normalised) @ np.linalg.inv(L)


def noise_model(cfg, A, q_eq):
    k = cfg.kalman
    angle = np.deg2rad(k.measurement_noise_angle_deg)
    return kalman_noise_model(A, dynamics.mass_matrix(q_eq, cfg.plant_params()), k.noise_model, state_weight=quadratic_cost(cfg)[0],
                              gamma=cfg.lqr.gamma,
                              process_std=np.array([k.process_noise_tau2_Nm, k.process_noise_f5_N,
                                                    k.process_noise_pendulum_Nm, k.process_noise_pendulum_Nm]),
                              measurement_std=np.array([angle, k.measurement_noise_s5_mm * 1e-3, angle, angle]))


@pytest.mark.parametrize("name, overrides", CASES)
def test_lqr_and_kalman_gains_are_python_control_s_bit_for_bit(name, overrides):
    cfg = load_config(SHIPPED_CONFIGS_DIR / name, overrides)
    A, B, q_eq = plant_linearisation(cfg)
    K_r = lqr_gain(A, B, cfg.lqr.rho, cfg.lqr.gamma)
    assert K_r.tobytes() == python_control_lqr(A, B, cfg.lqr.rho, cfg.lqr.gamma).tobytes()
    G, Q_se, R_se = noise_model(cfg, A, q_eq)
    assert kalman_gain(A, G, Q_se, R_se).tobytes() == python_control_lqe(A, G, Q_se, R_se).tobytes()


def test_the_default_lqg_controller_carries_those_gains():
    cfg = load_config(DEFAULT_CONFIG)
    lqg = LQG.from_config(cfg)
    A, B, q_eq = plant_linearisation(cfg)
    assert lqg.regulator.K_r.tobytes() == python_control_lqr(A, B, cfg.lqr.rho, cfg.lqr.gamma).tobytes()
    assert lqg.K_f.tobytes() == python_control_lqe(A, *noise_model(cfg, A, q_eq)).tobytes()
