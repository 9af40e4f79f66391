"""Sampled-data designs: zero-order-hold discretisation, discrete LQR, the delay-aware augmented
model, the discrete Kalman filter in filter form, and the sampled closed loop for eigenvalue checks.

A digital controller samples at t_k = k T and holds its command over [t_k, t_k+1). The linearised
plant (eq 17) seen at the instants is x_k+1 = Ad x_k + Bd u_k with the zero-order hold

    [Ad Bd; 0 I] = expm([A B; 0 0] T).

With d samples of computation delay the command applied from t_k is c_k-d; the delay-aware design
works on the state xi_k = [x_k, c_k-d, ..., c_k-1] (the d held commands, oldest first), whose
model is again linear in the new command c_k, and `control.dlqr` on it with zero weight on the
held commands gives c_k = -K_x x_k - K_h [c_k-d, ..., c_k-1].

Kalman filter: python-control's `dlqe` returns the *predictor* gain L_p = Ad P C^T (C P C^T + V)^-1
(estimator poles eig(Ad - L_p C), the estimate of x_k from y up to k-1). The rig runs the
*filter* (current-estimate) form, which uses y_k before computing c_k:

    predict   x-_k = Ad x+_k-1 + Bd u_k-1
    correct   x+_k = x-_k + M (y_k - C x-_k),   M = P C^T (C P C^T + V)^-1,

with P the same prior covariance (the DARE solution `dlqe` returns), so L_p = Ad M.
"""
from __future__ import annotations

import numpy as np


def zero_order_hold(A: np.ndarray, B: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of x' = A x + B u with u held over each `period` (block-matrix exponential)."""
    from scipy.linalg import expm   # here: what imports this module without designing pays no scipy

    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    phi = expm(block * period)
    return phi[:n, :n], phi[:n, n:]


def delay_augmented(Ad: np.ndarray, Bd: np.ndarray, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """(A_aug, B_aug) on xi = [x, c_k-d, ..., c_k-1] with input c_k; delay = 0 gives (Ad, Bd)."""
    n, m = Bd.shape
    size = n + delay * m
    A_aug, B_aug = np.zeros((size, size)), np.zeros((size, m))
    A_aug[:n, :n] = Ad
    if delay == 0:
        B_aug[:n] = Bd
        return A_aug, B_aug
    A_aug[:n, n : n + m] = Bd                              # the oldest held command acts now
    for j in range(delay - 1):                             # the buffer shifts by one command
        A_aug[n + j * m : n + (j + 1) * m, n + (j + 1) * m : n + (j + 2) * m] = np.eye(m)
    B_aug[n + (delay - 1) * m :] = np.eye(m)               # the new command enters last
    return A_aug, B_aug


def dlqr_gain(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray, delay: int = 0) -> np.ndarray:
    """K (m, n + delay m) from `control.dlqr` on the (delay-augmented) ZOH model; held commands unweighted."""
    A_aug, B_aug = delay_augmented(Ad, Bd, delay)
    Q_aug = np.zeros_like(A_aug)
    Q_aug[: Q.shape[0], : Q.shape[0]] = Q
    import control as ct   # imported here: ~1 s, and every command (--help too) loads this module
    K, _, _ = ct.dlqr(A_aug, B_aug, Q_aug, R)
    return np.asarray(K)


def sampled_closed_loop(Ad: np.ndarray, Bd: np.ndarray, K_x: np.ndarray, K_held: np.ndarray | None,
                        delay: int) -> np.ndarray:
    """The closed-loop matrix on xi_k = [x_k, c_k-d, ..., c_k-1] of c_k = -K_x x_k - K_held held.

    K_held (m, delay m) or None (a design that ignores the held commands: continuous or plain
    discrete). Its spectral radius below 1 is stability of the sampled linear loop.
    """
    A_aug, B_aug = delay_augmented(Ad, Bd, delay)
    n, m = Bd.shape
    K = np.zeros((m, A_aug.shape[0]))
    K[:, :n] = K_x
    if delay and K_held is not None:
        K[:, n:] = K_held
    return A_aug - B_aug @ K


def spectral_radius(matrix: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def filter_gain(Ad: np.ndarray, C: np.ndarray, W: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, L_p): the filter-form gain M = P C^T (C P C^T + V)^-1 and python-control's predictor gain L_p.

    W (n, n) is the process noise covariance per sample, V the measurement noise covariance; P is
    the prior covariance from `control.dlqe` (its DARE). Outputs are normalised to unit noise first
    (C_n = S^-1 C, V = S S^T), the same equation but far better conditioned (see lqg.kalman_gain).
    """
    S = np.linalg.cholesky(V)
    C_n = np.linalg.solve(S, C)
    W = 0.5 * (W + W.T)
    import control as ct   # imported here: ~1 s, and every command (--help too) loads this module
    L_n, P, _ = ct.dlqe(Ad, np.eye(Ad.shape[0]), C_n, W, np.eye(len(V)))
    P = np.asarray(P)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
    return M, np.asarray(L_n) @ np.linalg.inv(S)
