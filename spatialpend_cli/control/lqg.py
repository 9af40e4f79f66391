"""LQR (full state) and LQG (LQR on a Kalman-filter estimate), section 3.2.

Both act on the linearisation of the nonlinear plant about the upright equilibrium x_e
(dynamics.linearize at the configured q_e), in deviations from x_e:

- LQR, eqs 18-21: K_r = R^-1 B^T L from the Riccati equation (19), u = -K_r (x - x_e), with
  Q = diag(1, 1, 1, 1, 1, 1, rho, rho) and R = gamma I. The paper prints a Q that is not
  symmetric; this is the symmetric reading of NOTES item 3. Each diagonal entry may be scaled
  (``state_weight_scales``, ``input_weight_scales``; ones: the paper's), the weights `spatialpend tune`
  searches. K_r is computed here as
  python-control's `lqr` computes it, on *our* A, B; the paper's printed K_r is not used (NOTES item 2).
- Kalman filter, eqs 22-27: d(x_hat)/dt = A x_hat + B u + K_f (y - C x_hat), with the gain
  K_f = P C^T R_se^-1 (eq 27 misprints C as B, NOTES item 4), as python-control's `lqe` computes it.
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

Sampled-data designs (control/discrete.py), chosen by ``lqr.design`` and ``kalman.design``:
- ``discrete``: K_r from control.dlqr on the zero-order-hold model at the control period, the same
  Q and R; ``delay_aware``: the same on the model augmented with the sensors.delay_samples held
  commands, c_k = -K_r (x_k - x_e) - K_held [c_k-d, ..., c_k-1] (the law keeps them as its internal
  state). The design records the spectral radius of the sampled linear loop at the configured
  period and delay (below 1: stable), for every design.
- the discrete Kalman filter runs in filter (current-estimate) form at the control instants:
  x-_k = Ad x+_k-1 + Bd u_k-1 with the applied command, x+_k = x-_k + M (y_k - C x-_k), with the
  filter gain M (not python-control's predictor gain Ad M). Its noise model is the continuous
  one's held over a control period, as the simulator holds it: W = Gd Q_se Gd^T with Gd the
  zero-order hold of G, V = R_se (the measurement variance per sample).
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from spatialpend_cli.control.base import QuadraticCandidate, Tunable, designed
from spatialpend_cli.schema import Ranged, RangedTuple, Section
from spatialpend_cli.control.discrete import (
    dlqr_gain,
    filter_gain,
    sampled_closed_loop,
    spectral_radius,
    zero_order_hold,
)
from spatialpend_cli.model import dynamics


class LQRConfig(Section):
    """Weights of eq 18 read as Q = diag(1, 1, 1, 1, 1, 1, rho, rho), R = gamma I (NOTES item 3), each
    diagonal entry times its scale (ones: the paper's weights)."""

    rho: Ranged(1e-4, 1e4, "weight on the pendulum rates in Q")
    gamma: Ranged(1e-5, 1e3, "R = gamma I")
    state_weight_scales: RangedTuple(1e-4, 1e4, "Q's diagonal entries times these, in x's order (ones: the paper's)",
                                     length=8)
    input_weight_scales: RangedTuple(1e-4, 1e4, "R's diagonal entries (tau2, f5) times these (ones: the paper's)")
    design: Literal["continuous", "discrete", "delay_aware"]  # gain for the continuous plant, for its
    # zero-order-hold model at the control period (control.dlqr), or for that model with the delay's held commands


class KalmanConfig(Section):
    """Kalman filter of eqs 22-27 (NOTES items 4 and 11)."""

    noise_model: Literal["input", "full"]
    process_noise_tau2_Nm: Ranged(1e-5, 10, "design std of the actuator noise on tau2 (input model, Q_se)")
    process_noise_f5_N: Ranged(1e-5, 100, "design std of the actuator noise on f5")
    process_noise_pendulum_Nm: Ranged(0, 10, "design std of torque noise on alpha, beta (impulses)")
    measurement_noise_angle_deg: Ranged(1e-5, 10, "design std on theta2, alpha, beta (input model, R_se)")
    measurement_noise_s5_mm: Ranged(1e-5, 100, "design std on s5")
    initial_estimate: Literal["measured", "equilibrium"]  # x_hat(0): first measurement, or x_e
    design: Literal["continuous", "discrete"]  # filter ODE in the RK4 step, or a discrete filter at the control period


def complex_list(values):
    from spatialpend_cli.model.linearize import complex_list  # imported here: linearize loads scipy.optimize

    return complex_list(values)


OUTPUT_MATRIX = np.hstack([np.eye(dynamics.N_Q), np.zeros((dynamics.N_Q, dynamics.N_Q))])  # C of eq 17


def lqr_weights(rho: float, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Q = diag(1, 1, 1, 1, 1, 1, rho, rho) and R = gamma I (eq 18, NOTES item 3)."""
    Q = np.diag([1.0] * 6 + [rho, rho])
    R = gamma * np.eye(dynamics.N_U)
    return Q, R


def continuous_riccati_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K = R^-1 B^T X, X the stabilising solution of A^T X + X A - X B R^-1 B^T X + Q = 0.

    The arithmetic of python-control's `lqr` (its scipy method, the one it uses without slycot)
    step for step, so the gain is the same to the last bit (tests/test_control.py) without the
    second of importing python-control (and scipy.signal) that a single run would pay.
    """
    from scipy.linalg import solve_continuous_are

    X = solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ X)


# What `spatialpend tune` searches by default (registry tunables): every diagonal weight, log-scaled, a decade
# either side of the paper's. Beyond it nothing holds the 3 deg start of the scorecard: rate weights x10 or
# input weights x0.1 leave none of its runs stabilised (the base runs out of its workspace).
LQR_TUNABLES = (*(Tunable(f"lqr.state_weight_scales[{i}]", 0.1, 10.0) for i in range(dynamics.N_X)),
                *(Tunable(f"lqr.input_weight_scales[{i}]", 0.1, 10.0) for i in range(dynamics.N_U)))
# ... and the Kalman filter's design noise levels, two decades around the default's (the benchmark's
# measurement noise reaches 40x the default design's 0.05 deg).
KALMAN_TUNABLES = (Tunable("kalman.process_noise_tau2_Nm", 0.005, 5.0), Tunable("kalman.process_noise_f5_N", 0.005, 5.0),
                   Tunable("kalman.process_noise_pendulum_Nm", 0.001, 1.0),
                   Tunable("kalman.measurement_noise_angle_deg", 0.005, 5.0),
                   Tunable("kalman.measurement_noise_s5_mm", 0.005, 5.0))


def quadratic_cost(cfg) -> tuple[np.ndarray, np.ndarray]:
    """(Q, R) of the `lqr` section, every diagonal entry times its scale: the cost the LQR and the LQG's
    regulator minimise (registry hook)."""
    section = cfg.lqr
    Q, R = lqr_weights(section.rho, section.gamma)
    return Q * np.asarray(section.state_weight_scales), R * np.asarray(section.input_weight_scales)


def summed_in_order(v: np.ndarray, M: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """start + v @ M.T (v (n, k), M (m, k)), summed term by term in the order of k as the compiled law
    (lqg_compiled.py) sums it, so both engines round alike: with quantised encoders the measurement never
    sees a difference of round-off, which would then grow at the compensator's own unstable rate.

    A few runs are summed by one accumulate (numpy's cost per call is what counts there), more term by term
    (accumulate loops element by element): the same additions in the same order."""
    if v.shape[0] <= _FEW_RUNS:
        terms = v.T[:, :, None] * M.T[:, None, :]                     # (k, n, m): v_j M[:, j]
        if start is not None:
            terms[0] += start
        return np.add.accumulate(terms, axis=0)[-1]
    out = v[:, :1] * M[:, 0] if start is None else start + v[:, :1] * M[:, 0]
    for j in range(1, M.shape[1]):
        out = out + v[:, j: j + 1] * M[:, j]
    return out


_FEW_RUNS = 16


def lqr_gain(A: np.ndarray, B: np.ndarray, rho: float, gamma: float) -> np.ndarray:
    """K_r = R^-1 B^T L (2, 8) of eqs 19-20 (python-control's `lqr`)."""
    Q, R = lqr_weights(rho, gamma)
    return continuous_riccati_gain(A, B, Q, R)


def kalman_noise_model(A: np.ndarray, M_eq: np.ndarray, noise_model: str, *, state_weight: np.ndarray,
                       gamma: float, process_std: np.ndarray, measurement_std: np.ndarray):
    """(G, Q_se, R_se) of the Kalman design (eqs 25-26) for the chosen noise model (module docstring).

    M_eq is the mass matrix at x_e; process_std the std of the generalised-force noise on
    [tau2, f5, alpha, beta] (input model); state_weight (8 x 8) the regulator's Q, scales and all,
    and gamma its R = gamma I (full model: Q_se = Q, R_se = gamma I).
    """
    if noise_model == "input":
        G = np.vstack([np.zeros((dynamics.N_Q, dynamics.N_Q)), np.linalg.inv(M_eq)])
        return G, np.diag(np.square(process_std)), np.diag(np.square(measurement_std))
    if noise_model == "full":
        return np.eye(A.shape[0]), state_weight, gamma * np.eye(dynamics.N_Q)
    raise ValueError(f"unknown Kalman noise model {noise_model!r} (input | full)")


def kalman_gain(A: np.ndarray, G: np.ndarray, Q_se: np.ndarray, R_se: np.ndarray) -> np.ndarray:
    """K_f = P C^T R_se^-1 (8, 4), P from the filter Riccati equation (26) (python-control's `lqe`:
    the regulator's Riccati gain of the dual system (A^T, C^T), transposed)."""
    W = G @ Q_se @ G.T
    W = 0.5 * (W + W.T)            # exactly symmetric: python-control rejects round-off asymmetry
    # Solve in outputs normalised to unit noise (C_n = L^-1 C, R_se = L L^T): the same Riccati
    # equation, but a measurement noise of 1e-3 rad beside process noise on 1e2-scale entries of
    # M^-1 makes the unscaled pencil too ill-conditioned for the Schur reordering (at Lp/2).
    L = np.linalg.cholesky(R_se)
    C_n = np.linalg.solve(L, OUTPUT_MATRIX)
    K_normalised = continuous_riccati_gain(A.T, C_n.T, W, np.eye(len(R_se))).T
    return K_normalised @ np.linalg.inv(L)


def plant_linearisation(cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, q_e): the nonlinear plant linearised about the configured equilibrium (ValueError naming the
    keys where the linkage cannot close there)."""
    q_eq = np.asarray(cfg.equilibrium_q())
    try:
        A, B = dynamics.linearize(cfg.plant_params(), q_eq)
    except ValueError as exc:
        raise ValueError(f"{cfg.linkage_at_equilibrium()}: {exc}") from None
    return np.asarray(A, dtype=float), np.asarray(B, dtype=float), q_eq


def lqr_weight_keys(cfg) -> str:
    """The `lqr` weights as a failed design names them: rho, gamma and the scales where they are not ones."""
    section = cfg.lqr
    keys = [f"lqr.rho = {section.rho:g}", f"lqr.gamma = {section.gamma:g}"]
    for name in ("state_weight_scales", "input_weight_scales"):
        scales = getattr(section, name)
        if any(scale != 1 for scale in scales):
            keys.append(f"lqr.{name} = [{', '.join(f'{scale:g}' for scale in scales)}]")
    return ", ".join(keys)


def _hurwitz(matrix: np.ndarray) -> bool:
    return bool(np.all(np.linalg.eigvals(matrix).real < 0))


def _kalman_part(cfg) -> str:
    """The Kalman design and the keys it is made from, as a failed design names them."""
    k = cfg.kalman
    if k.noise_model == "full":
        keys = lqr_weight_keys(cfg)
    else:
        keys = (f"kalman.process_noise_tau2_Nm = {k.process_noise_tau2_Nm:g}, process_noise_f5_N = "
                f"{k.process_noise_f5_N:g}, process_noise_pendulum_Nm = {k.process_noise_pendulum_Nm:g}, "
                f"measurement_noise_angle_deg = {k.measurement_noise_angle_deg:g}, measurement_noise_s5_mm = "
                f"{k.measurement_noise_s5_mm:g}")
    return f"the {k.design} Kalman filter design for these noise levels ({k.noise_model} noise model: {keys})"


def kalman_design_from_config(cfg, A: np.ndarray, q_eq: np.ndarray, period: float | None = None) -> np.ndarray:
    """The filter gain from the `kalman` section (noise model and the design noise levels).

    period None: the continuous K_f of eq 27; else the filter-form gain M of the discrete filter at
    that control period (module docstring).
    """
    k = cfg.kalman
    M_eq = dynamics.mass_matrix(q_eq, cfg.plant_params())
    process_std = np.array([k.process_noise_tau2_Nm, k.process_noise_f5_N,
                            k.process_noise_pendulum_Nm, k.process_noise_pendulum_Nm])
    angle = np.deg2rad(k.measurement_noise_angle_deg)
    measurement_std = np.array([angle, k.measurement_noise_s5_mm * 1e-3, angle, angle])
    G, Q_se, R_se = kalman_noise_model(A, M_eq, k.noise_model, state_weight=quadratic_cost(cfg)[0],
                                       gamma=cfg.lqr.gamma, process_std=process_std, measurement_std=measurement_std)
    if period is None:
        return designed(_kalman_part(cfg), lambda: kalman_gain(A, G, Q_se, R_se),
                        lambda K_f: _hurwitz(A - K_f @ OUTPUT_MATRIX))

    def discrete_filter():
        Ad, Gd = zero_order_hold(A, G, period)
        return filter_gain(Ad, OUTPUT_MATRIX, Gd @ Q_se @ Gd.T, R_se)[0], Ad

    M, _ = designed(_kalman_part(cfg), discrete_filter,   # the filter-form error propagates by (I - M C) Ad
                    lambda found: spectral_radius((np.eye(dynamics.N_X) - found[0] @ OUTPUT_MATRIX) @ found[1]) < 1)
    return M


class LQR:
    """LQR, c = -K_r (x - x_e) (eq 21), designed continuous, discrete or delay-aware (module docstring).

    Internal state: the d commands still in flight, c_k-d .. c_k-1 flattened oldest first, when the
    design is delay-aware (n_internal = 2 d), else none.
    """

    name = "lqr"
    integrates_internal = False    # the commands in flight only jump at the instants
    compiled_law = "spatialpend_cli.control.lqg_compiled:LQR_LAW"   # control/base.py

    def __init__(self, K_r: np.ndarray, A: np.ndarray, B: np.ndarray, q_eq: np.ndarray, *,
                 design: str = "continuous", period: float | None = None, delay: int = 0,
                 K_held: np.ndarray | None = None, weights: tuple[np.ndarray, np.ndarray] | None = None):
        self.K_r = np.asarray(K_r, dtype=float)
        self.A, self.B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        self.x_eq = dynamics.equilibrium_state(q_eq)
        self.design_name, self.period, self.delay = design, period, int(delay)
        self.K_held = None if K_held is None or K_held.size == 0 else np.asarray(K_held, dtype=float)
        self.n_internal = 0 if self.K_held is None else self.K_held.shape[1]
        self.weights = weights         # (Q, R) it was designed with (None: given its gain)

    @classmethod
    def from_config(cls, cfg) -> "LQR":
        A, B, q_eq = plant_linearisation(cfg)
        design, period, delay = cfg.lqr.design, cfg.simulation.control_period_s, cfg.sensors.delay_samples
        Q, R = quadratic_cost(cfg)
        part = f"the {design} LQR design for these weights ({lqr_weight_keys(cfg)}"
        if design == "continuous":
            K_r = designed(part + ")", lambda: continuous_riccati_gain(A, B, Q, R), lambda K: _hurwitz(A - B @ K))
            return cls(K_r, A, B, q_eq, period=period, delay=delay, weights=(Q, R))
        held = delay if design == "delay_aware" else 0

        def sampled_design():
            Ad, Bd = zero_order_hold(A, B, period)
            return dlqr_gain(Ad, Bd, Q, R, held), Ad, Bd

        K, _, _ = designed(f"{part}, simulation.control_period_s = {period:g})", sampled_design,
                           lambda found: spectral_radius(sampled_closed_loop(
                               found[1], found[2], found[0][:, : dynamics.N_X], found[0][:, dynamics.N_X:], held)) < 1)
        return cls(K[:, : dynamics.N_X], A, B, q_eq, design=design, period=period, delay=delay,
                   K_held=K[:, dynamics.N_X :], weights=(Q, R))

    def sampled_linear_loop(self, period: float | None = None) -> np.ndarray | None:
        """The linear loop at the control instants (discrete.sampled_closed_loop) at the configured period and
        delay, or at `period` with that delay for the continuous design (a sampled one's gains are the
        period's: None); the registry hook."""
        if period is not None and self.design_name != "continuous":
            return None
        Ad, Bd = zero_order_hold(self.A, self.B, self.period if period is None else period)
        return sampled_closed_loop(Ad, Bd, self.K_r, self.K_held, self.delay)

    def lyapunov_candidate(self) -> QuadraticCandidate | None:
        """The Riccati solution of its design, V = x^T P x its cost-to-go on the loop it was designed on (eq 19;
        a sampled design's DARE on the zero-order-hold model, without the commands in flight); the registry hook."""
        if self.weights is None:
            return None
        from scipy.linalg import solve_continuous_are, solve_discrete_are

        Q, R = self.weights
        if self.design_name == "continuous":
            return QuadraticCandidate(solve_continuous_are(self.A, self.B, Q, R), "riccati")
        return QuadraticCandidate(solve_discrete_are(*zero_order_hold(self.A, self.B, self.period), Q, R), "riccati")

    def design(self) -> dict:
        out = {"K_r": self.K_r.tolist(), "lqr_design": self.design_name}
        if self.design_name == "continuous":
            out["closed_loop_eigenvalues"] = complex_list(np.linalg.eigvals(self.A - self.B @ self.K_r))
        if self.K_held is not None:
            out["K_held"] = self.K_held.tolist()
        if self.period is not None:
            out |= {"control_period_s": self.period, "delay_samples": self.delay,
                    "sampled_spectral_radius": spectral_radius(self.sampled_linear_loop())}
        return out

    def command(self, deviation: np.ndarray, held: np.ndarray) -> np.ndarray:
        """c = -K_r (x - x_e) - K_held held."""
        c = -summed_in_order(deviation, self.K_r)
        return c if self.K_held is None else c - summed_in_order(held, self.K_held)

    def shifted(self, held: np.ndarray, command: np.ndarray) -> np.ndarray:
        """The commands in flight after `command` joins them (the oldest leaves)."""
        return held if self.K_held is None else np.concatenate([held[:, dynamics.N_U :], command], axis=1)

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        return np.zeros((y0.shape[0], self.n_internal))   # c_j = 0 for j < 0

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return self.command(x - self.x_eq, internal)

    def internal_update(self, y, command, applied, internal):
        return self.shifted(internal, command)

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return np.zeros_like(internal)

    def state_estimate(self, internal: np.ndarray) -> None:
        return None


class LQG:
    """LQR on the Kalman estimate (eqs 22-24, 28-30). Internal state: [x_hat - x_e (8), the regulator's
    commands in flight (2 d, delay-aware designs only)]; x_hat follows eq 22 between the control
    instants (continuous filter) or jumps at them (discrete filter, filter form)."""

    name = "lqg"
    compiled_law = "spatialpend_cli.control.lqg_compiled:LQG_LAW"

    def __init__(self, regulator: LQR, K_f: np.ndarray, initial_estimate: str = "measured",
                 filter_design: str = "continuous"):
        if initial_estimate not in ("measured", "equilibrium"):
            raise ValueError(f"unknown initial estimate {initial_estimate!r} (measured | equilibrium)")
        self.initial_estimate = initial_estimate
        self.regulator = regulator
        self.K_r, self.A, self.B, self.x_eq = regulator.K_r, regulator.A, regulator.B, regulator.x_eq
        self.K_f = np.asarray(K_f, dtype=float)
        self.y_eq = self.x_eq[: dynamics.N_Q]
        self.filter_design = filter_design
        self.n_internal = dynamics.N_X + regulator.n_internal
        self.integrates_internal = filter_design == "continuous"
        self.updates_internal = filter_design == "discrete" or regulator.n_internal > 0
        if filter_design == "discrete":
            self.Ad, self.Bd = zero_order_hold(self.A, self.B, regulator.period)

    @classmethod
    def from_config(cls, cfg) -> "LQG":
        regulator = LQR.from_config(cfg)
        period = cfg.simulation.control_period_s if cfg.kalman.design == "discrete" else None
        K_f = kalman_design_from_config(cfg, regulator.A, regulator.x_eq[: dynamics.N_Q], period)
        return cls(regulator, K_f, cfg.kalman.initial_estimate, cfg.kalman.design)

    def sampled_linear_loop(self, period: float | None = None) -> np.ndarray | None:
        """The regulator's (LQR.sampled_linear_loop), the loop of its feedback on the estimate; the registry hook.
        By separation the linearised loop's spectrum is that one's and the estimate error's, which decays
        (design(): estimator_eigenvalues, estimator_spectral_radius), so the regulator's decides its stability."""
        return self.regulator.sampled_linear_loop(period)

    def _corrected(self, y: np.ndarray, estimate: np.ndarray) -> np.ndarray:
        """x+ = x- + M (y - C x-), in deviations from x_e."""
        return estimate + summed_in_order((y - self.y_eq) - estimate[:, : dynamics.N_Q], self.K_f)

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        z0 = np.zeros((y0.shape[0], self.n_internal))
        if self.initial_estimate == "measured":
            z0[:, : dynamics.N_Q] = y0 - self.y_eq
        if self.filter_design == "discrete":      # the filter's estimate at t_0 has seen y_0
            z0[:, : dynamics.N_X] = self._corrected(y0, z0[:, : dynamics.N_X])
        return z0

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return self.regulator.command(internal[:, : dynamics.N_X], internal[:, dynamics.N_X :])

    def internal_update(self, y, command, applied, internal):
        estimate, held = internal[:, : dynamics.N_X], internal[:, dynamics.N_X :]
        if self.filter_design == "discrete":
            predicted = summed_in_order(estimate, self.Ad) + (applied[:, :1] * self.Bd[:, 0] + applied[:, 1:] * self.Bd[:, 1])
            estimate = self._corrected(y, predicted)
        return np.concatenate([estimate, self.regulator.shifted(held, command)], axis=1)

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        derivative = np.zeros_like(internal)
        if self.filter_design == "continuous":
            estimate = internal[:, : dynamics.N_X]
            innovation = (y - self.y_eq) - estimate[:, : dynamics.N_Q]                    # eq 24 with C = [I 0]
            driven = summed_in_order(estimate, self.A) + (u[:, :1] * self.B[:, 0] + u[:, 1:] * self.B[:, 1])
            derivative[:, : dynamics.N_X] = summed_in_order(innovation, self.K_f, driven)   # eq 22
        return derivative

    def state_estimate(self, internal: np.ndarray) -> np.ndarray:
        return internal[:, : dynamics.N_X] + self.x_eq

    def design(self) -> dict:
        out = {**self.regulator.design(), "K_f": self.K_f.tolist(), "initial_estimate": self.initial_estimate,
               "kalman_design": self.filter_design}
        if self.filter_design == "continuous":
            out["estimator_eigenvalues"] = complex_list(np.linalg.eigvals(self.A - self.K_f @ OUTPUT_MATRIX))
        else:   # the filter-form error x+ - x propagates by (I - M C) Ad
            error = (np.eye(dynamics.N_X) - self.K_f @ OUTPUT_MATRIX) @ self.Ad
            out["estimator_spectral_radius"] = spectral_radius(error)
        return out
