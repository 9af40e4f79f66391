"""LQR (full state) and LQG (LQR on a Kalman-filter estimate), section 3.2.

Both act on the linearisation of the nonlinear plant about the upright equilibrium x_e
(dynamics.linearize at the configured q_e), in deviations from x_e:

- LQR, eqs 18-21: K_r = R^-1 B^T L from the Riccati equation (19), u = -K_r (x - x_e), with
  Q = diag(1, 1, 1, 1, 1, 1, rho, rho) and R = gamma I. The paper prints a Q that is not
  symmetric; this is the symmetric reading of NOTES item 3. K_r is computed here with
  python-control's `lqr` on *our* A, B; the paper's printed K_r is not used (NOTES item 2).
- Kalman filter, eqs 22-27: d(x_hat)/dt = A x_hat + B u + K_f (y - C x_hat), with the gain
  K_f = P C^T R_se^-1 (eq 27 misprints C as B, NOTES item 4) from python-control's `lqe`.
  Two noise models (NOTES item 11):
    * ``input`` (default): process noise is a generalised force, as the disturbances the paper
      injects are: actuator noise on tau2, f5 (entering through B) and torque on the pendulum
      joints (where the impulse enters), G = [0; M^-1] at x_e, Q_se = diag(sigma_tau2^2,
      sigma_f5^2, sigma_p^2, sigma_p^2), R_se = diag of the measurement noise variances. With
      sigma_p = 0 this is process noise through B alone; that filter has four slow error poles
      (about -5.5 rad/s, the unstable pendulum poles mirrored: noise through B does not excite
      the pendulum's own mode), so it follows an impulse on alpha slowly even though alpha is
      measured. The default sigma_p = 0.01 N m puts all error poles beyond -28 rad/s.
    * ``full``: the paper's words, G = I, Q_se = Q (the LQR state weight); R_se = gamma I_4 is
      our reading of "R_se the same as the LQR weight" for four outputs.
  The estimate starts from the first measurement (positions measured, rates zero; option
  ``initial_estimate: measured``) or at x_e (``equilibrium``: the filter does not know the
  initial tilt), and the controller feeds back u = -K_r x_hat (eq 30). The simulator integrates
  x_hat inside the plant's RK4 step.

With Table 1 and the paper's weights the LQR loop has a pole near -2.6e3 rad/s (the crank rate:
gamma is small and the crank light), so under a zero-order hold the control period must stay
below about 0.5 ms; at 1 ms the sampled loop is unstable.
"""
from __future__ import annotations

import control as ct
import numpy as np

from spatialpend_cli import dynamics
from spatialpend_cli.control.base import StatelessController
from spatialpend_cli.linearize import complex_list

OUTPUT_MATRIX = np.hstack([np.eye(dynamics.N_Q), np.zeros((dynamics.N_Q, dynamics.N_Q))])  # C of eq 17


def lqr_weights(rho: float, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Q = diag(1, 1, 1, 1, 1, 1, rho, rho) and R = gamma I (eq 18, NOTES item 3)."""
    Q = np.diag([1.0] * 6 + [rho, rho])
    R = gamma * np.eye(dynamics.N_U)
    return Q, R


def lqr_gain(A: np.ndarray, B: np.ndarray, rho: float, gamma: float) -> np.ndarray:
    """K_r = R^-1 B^T L (2, 8) of eqs 19-20, from python-control's `lqr`."""
    Q, R = lqr_weights(rho, gamma)
    K, _, _ = ct.lqr(A, B, Q, R)
    return np.asarray(K)


def kalman_noise_model(A: np.ndarray, M_eq: np.ndarray, noise_model: str, *, rho: float, gamma: float,
                       process_std: np.ndarray, measurement_std: np.ndarray):
    """(G, Q_se, R_se) of the Kalman design (eqs 25-26) for the chosen noise model (module docstring).

    M_eq is the mass matrix at x_e; process_std the std of the generalised-force noise on
    [tau2, f5, alpha, beta] (input model).
    """
    if noise_model == "input":
        G = np.vstack([np.zeros((dynamics.N_Q, dynamics.N_Q)), np.linalg.inv(M_eq)])
        return G, np.diag(np.square(process_std)), np.diag(np.square(measurement_std))
    if noise_model == "full":
        Q, _ = lqr_weights(rho, gamma)
        return np.eye(A.shape[0]), Q, gamma * np.eye(dynamics.N_Q)
    raise ValueError(f"unknown Kalman noise model {noise_model!r} (input | full)")


def kalman_gain(A: np.ndarray, G: np.ndarray, Q_se: np.ndarray, R_se: np.ndarray) -> np.ndarray:
    """K_f = P C^T R_se^-1 (8, 4), P from the filter Riccati equation (26), via python-control's `lqe`."""
    W = G @ Q_se @ G.T
    W = 0.5 * (W + W.T)            # exactly symmetric: python-control rejects round-off asymmetry
    # Solve in outputs normalised to unit noise (C_n = L^-1 C, R_se = L L^T): the same Riccati
    # equation, but a measurement noise of 1e-3 rad beside process noise on 1e2-scale entries of
    # M^-1 makes the unscaled pencil too ill-conditioned for the Schur reordering (at Lp/2).
    L = np.linalg.cholesky(R_se)
    K_normalised, _, _ = ct.lqe(A, np.eye(A.shape[0]), np.linalg.solve(L, OUTPUT_MATRIX), W, np.eye(len(R_se)))
    return np.asarray(K_normalised) @ np.linalg.inv(L)


def plant_linearisation(cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, q_e): the nonlinear plant linearised about the configured equilibrium."""
    q_eq = np.asarray(cfg.equilibrium_q())
    A, B = dynamics.linearize(cfg.plant_params(), q_eq)
    return np.asarray(A, dtype=float), np.asarray(B, dtype=float), q_eq


def kalman_design_from_config(cfg, A: np.ndarray, q_eq: np.ndarray) -> np.ndarray:
    """K_f from the `kalman` section (noise model and the design noise levels)."""
    k = cfg.kalman
    M_eq = dynamics.mass_matrix(q_eq, cfg.plant_params())
    process_std = np.array([k.process_noise_tau2_Nm, k.process_noise_f5_N,
                            k.process_noise_pendulum_Nm, k.process_noise_pendulum_Nm])
    angle = np.deg2rad(k.measurement_noise_angle_deg)
    measurement_std = np.array([angle, k.measurement_noise_s5_mm * 1e-3, angle, angle])
    G, Q_se, R_se = kalman_noise_model(A, M_eq, k.noise_model, rho=cfg.lqr.rho, gamma=cfg.lqr.gamma,
                                       process_std=process_std, measurement_std=measurement_std)
    return kalman_gain(A, G, Q_se, R_se)


class LQR(StatelessController):
    """Full-state LQR, u = -K_r (x - x_e) (eq 21)."""

    name = "lqr"

    def __init__(self, K_r: np.ndarray, A: np.ndarray, B: np.ndarray, q_eq: np.ndarray):
        self.K_r = np.asarray(K_r, dtype=float)
        self.A, self.B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        self.x_eq = dynamics.equilibrium_state(q_eq)

    @classmethod
    def from_config(cls, cfg) -> "LQR":
        A, B, q_eq = plant_linearisation(cfg)
        return cls(lqr_gain(A, B, cfg.lqr.rho, cfg.lqr.gamma), A, B, q_eq)

    def design(self) -> dict:
        return {"K_r": self.K_r.tolist(),
                "closed_loop_eigenvalues": complex_list(np.linalg.eigvals(self.A - self.B @ self.K_r))}

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return -(x - self.x_eq) @ self.K_r.T


class LQG:
    """LQR on the Kalman estimate (eqs 22-24, 28-30). Internal state: x_hat - x_e (n, 8)."""

    name = "lqg"
    n_internal = dynamics.N_X

    def __init__(self, regulator: LQR, K_f: np.ndarray, initial_estimate: str = "measured"):
        if initial_estimate not in ("measured", "equilibrium"):
            raise ValueError(f"unknown initial estimate {initial_estimate!r} (measured | equilibrium)")
        self.initial_estimate = initial_estimate
        self.regulator = regulator
        self.K_r, self.A, self.B, self.x_eq = regulator.K_r, regulator.A, regulator.B, regulator.x_eq
        self.K_f = np.asarray(K_f, dtype=float)
        self.y_eq = self.x_eq[: dynamics.N_Q]

    @classmethod
    def from_config(cls, cfg) -> "LQG":
        regulator = LQR.from_config(cfg)
        K_f = kalman_design_from_config(cfg, regulator.A, regulator.x_eq[: dynamics.N_Q])
        return cls(regulator, K_f, cfg.kalman.initial_estimate)

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        z0 = np.zeros((y0.shape[0], dynamics.N_X))
        if self.initial_estimate == "measured":
            z0[:, : dynamics.N_Q] = y0 - self.y_eq
        return z0

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return -internal @ self.K_r.T

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        innovation = (y - self.y_eq) - internal[:, : dynamics.N_Q]          # eq 24 with C = [I 0]
        return internal @ self.A.T + u @ self.B.T + innovation @ self.K_f.T  # eq 22

    def state_estimate(self, internal: np.ndarray) -> np.ndarray:
        return internal + self.x_eq

    def design(self) -> dict:
        return {**self.regulator.design(), "K_f": self.K_f.tolist(), "initial_estimate": self.initial_estimate,
                "estimator_eigenvalues": complex_list(np.linalg.eigvals(self.A - self.K_f @ OUTPUT_MATRIX))}
