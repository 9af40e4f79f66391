"""Controllers: LQR/LQG design on our linearisation, the PFL identities of eqs 12-15, SOSMC's loop."""
import numpy as np
import pytest

from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control import CONTROLLERS, build_controller
from spatialpend_cli.control.lqg import (
    OUTPUT_MATRIX,
    kalman_design_from_config,
    kalman_gain,
    kalman_noise_model,
    lqr_gain,
    plant_linearisation,
    quadratic_cost,
)
from spatialpend_cli.control.sosmc import (
    collocated_torque,
    guarded_inverse_2x2,
    noncollocated_torque,
    twisting,
    twisting_rate,
)
from spatialpend_cli.model import dynamics

TOL = 1e-3                                   # singular tolerance used in the PFL identity tests


def config(*overrides):
    return load_config(DEFAULT_CONFIG, list(overrides))


@pytest.fixture(scope="module")
def plant():
    cfg = config()
    return cfg, cfg.plant_params(), *plant_linearisation(cfg)


def test_lqr_closed_loop_is_stable_on_our_linearisation(plant):
    cfg, _, A, B, _ = plant
    K_r = lqr_gain(A, B, cfg.lqr.rho, cfg.lqr.gamma)
    assert K_r.shape == (2, 8)
    assert np.all(np.linalg.eigvals(A - B @ K_r).real < 0)


@pytest.mark.parametrize("overrides", [["kalman.noise_model=input"], ["kalman.noise_model=full"],
                                       ["kalman.process_noise_pendulum_Nm=0"]])
def test_kalman_error_dynamics_are_stable(overrides):
    cfg = config(*overrides)
    A, _, q_eq = plant_linearisation(cfg)
    K_f = kalman_design_from_config(cfg, A, q_eq)
    assert K_f.shape == (8, 4)
    assert np.all(np.linalg.eigvals(A - K_f @ OUTPUT_MATRIX).real < 0)


@pytest.mark.parametrize("length_factor", [0.5, 1.0, 2.0, 3.0])
def test_kalman_design_holds_over_the_length_study(length_factor):
    """At Lp/2 the unscaled filter Riccati problem once failed in the Schur reordering."""
    cfg = config()
    params = dynamics.with_pendulum_length(cfg.plant_params(), length_factor * 0.4, "uniform_rod")
    q_eq = np.asarray(dynamics.EQUILIBRIUM_Q)
    A, _ = dynamics.linearize(params, q_eq)
    angle = np.deg2rad(cfg.kalman.measurement_noise_angle_deg)
    G, Q_se, R_se = kalman_noise_model(A, dynamics.mass_matrix(q_eq, params), "input", state_weight=quadratic_cost(cfg)[0],
                                       gamma=cfg.lqr.gamma, process_std=np.array([0.05, 0.05, 0.01, 0.01]),
                                       measurement_std=np.array([angle, 5e-5, angle, angle]))
    K_f = kalman_gain(A, G, Q_se, R_se)
    assert np.all(np.linalg.eigvals(A - K_f @ OUTPUT_MATRIX).real < 0)


def test_registry_builds_every_controller_and_rejects_unknown_names():
    cfg = config()
    for name in CONTROLLERS:
        assert build_controller(name, cfg).name == name
    with pytest.raises(ValueError, match="unknown controller"):
        build_controller("pid", cfg)


def test_guarded_inverse_inverts_regular_blocks_and_flags_singular_ones():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(50, 2, 2))
    M[0] = [[1.0, 2.0], [2.0, 4.0 + 1e-9]]           # nearly singular
    inv = guarded_inverse_2x2(M, 1e-6)
    assert np.all(np.isnan(inv[0]))
    regular = np.abs(np.linalg.det(M[1:])) > 1e-6 * np.abs(M[1:]).max(axis=(1, 2)) ** 2
    np.testing.assert_allclose(inv[1:][regular], np.linalg.inv(M[1:][regular]), rtol=1e-10, atol=1e-12)


def random_states(params, n=40, seed=0):
    """Reachable states around upright with moderate rates."""
    rng = np.random.default_rng(seed)
    q = np.column_stack([np.pi / 2 + rng.uniform(-0.3, 0.3, n), rng.uniform(-0.1, 0.1, n),
                         rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n)])
    qd = rng.normal(scale=0.5, size=(n, 4))
    keep = dynamics.configuration_valid(q, params)
    return q[keep], qd[keep], rng


def test_collocated_pfl_imposes_the_actuated_acceleration(plant):
    """Eq 13 through the plant's forward dynamics gives back qa''_d."""
    _, params, *_ = plant
    q, qd, rng = random_states(params)
    qa_dd = rng.normal(size=(len(q), 2))
    tau = collocated_torque(dynamics.partition(q, qd, params), qa_dd, TOL)
    qdd = dynamics.forward_dynamics(q, qd, tau, params)
    np.testing.assert_allclose(qdd[:, :2], qa_dd, rtol=1e-8, atol=1e-8)


def test_noncollocated_pfl_imposes_the_pendulum_acceleration(plant):
    """Eq 15 through the plant's forward dynamics gives back qp''_d where M_pa is regular."""
    _, params, *_ = plant
    q, qd, rng = random_states(params, seed=1)
    qp_dd = rng.normal(size=(len(q), 2))
    tau = noncollocated_torque(dynamics.partition(q, qd, params), qp_dd, TOL)
    ok = np.isfinite(tau).all(axis=1)
    assert ok.mean() > 0.8
    qdd = dynamics.forward_dynamics(q[ok], qd[ok], tau[ok], params)
    np.testing.assert_allclose(qdd[:, 2:], qp_dd[ok], rtol=1e-7, atol=1e-7)


def closed_loop_eigenvalues(cfg, h=1e-6):
    """Eigenvalues of the nonlinear closed loop linearised at x_e by central differences."""
    controller = build_controller("sosmc", cfg)
    params = cfg.plant_params()
    x_e = np.r_[cfg.equilibrium_q(), np.zeros(4)]

    def f(x):
        u = controller.output(0.0, x[None, :4], x[None], np.zeros((1, 0)))[0]
        return np.r_[x[4:], dynamics.forward_dynamics(x[:4], x[4:], u, params)]

    J = np.column_stack([(f(x_e + h * e) - f(x_e - h * e)) / (2 * h) for e in np.eye(8)])
    return np.linalg.eigvals(J)


def test_sosmc_flat_output_loop_is_stable_and_matches_the_documented_quartic():
    cfg = load_config(DEFAULT_CONFIG.parent / "sosmc_flat_output.yaml")
    eig = closed_loop_eigenvalues(cfg)
    assert np.all(eig.real < 0)
    s = cfg.sosmc
    lam = s.outer_time_scale
    q1, q3 = s.Q1[0] + s.Q2[0], s.Q3[0] + s.Q4[0]             # linear parts (tanh(s) ~ s)
    k1, k3 = s.Ka1[0] + s.Ka2[0], s.Ka3[0] + s.Ka4[0]
    quartic = np.roots([1.0, q3, q1, q1 * lam * k3, q1 * lam**2 * k1])
    for root in quartic:                                     # Q4 differs slightly between the axes
        assert np.min(np.abs(eig - root)) < 0.02 * abs(root) + 0.01


def test_sosmc_outer_loop_on_actuated_coordinates_at_paper_speed_is_unstable():
    """NOTES item 10: the paper's K_a gains (lambda = 1) on (theta2, s5) meet the NMP zero."""
    eig = closed_loop_eigenvalues(config("sosmc.combination=actuated_outer", "sosmc.outer_time_scale=1.0",
                                         "sosmc.Q1=[100,100]", "sosmc.Q3=[50,50]"))
    assert np.max(eig.real) > 1.0


def test_pendulum_torque_noise_makes_the_filter_fast():
    """With noise through B alone the error keeps the mirrored pendulum poles (~ -5.5 rad/s)."""
    slowest = {}
    for sigma in (0.0, 0.01):
        cfg = config(f"kalman.process_noise_pendulum_Nm={sigma}")
        A, _, q_eq = plant_linearisation(cfg)
        eig = np.linalg.eigvals(A - kalman_design_from_config(cfg, A, q_eq) @ OUTPUT_MATRIX)
        slowest[sigma] = -np.max(eig.real)
    assert 4.0 < slowest[0.0] < 7.0 and slowest[0.01] > 20.0


def test_twisting_rate_is_the_time_derivative_of_the_twisting_law():
    t, h = np.linspace(0.0, 1.0, 7), 1e-6
    s, s_dot, s_ddot = (lambda t: np.sin(3 * t) + 0.2, lambda t: 3 * np.cos(3 * t), lambda t: -9 * np.sin(3 * t))
    gains = (17.5, 4.2, 15.0, 0.9)
    numeric = (twisting(s(t + h), s_dot(t + h), *gains) - twisting(s(t - h), s_dot(t - h), *gains)) / (2 * h)
    np.testing.assert_allclose(twisting_rate(s(t), s_dot(t), s_ddot(t), *gains), numeric, rtol=1e-6, atol=1e-6)


def test_sosmc_flat_angle_rate_with_the_printed_gains_is_stable_and_matches_its_quartic():
    """Per axis of z (z'' = qp): s^2 (s^2 + q3 s + q1) + (q3 s + q1)(k3 s + k1) = 0 with the linear parts
    of the gains at x_e, q1 = Q1 + Q2, q3 = Q3 + Q4, k1 = Ka1 + Ka2, k3 = Ka3 + Ka4 (tanh slope 1).
    Printed gains: -23.4 +- 13.7j, -23.3 +- 13.8j, -2.05, -2.06, and the slowest -1.52 rad/s on both axes."""
    cfg = load_config(DEFAULT_CONFIG.parent / "sosmc_printed.yaml")
    s = cfg.sosmc
    assert (s.Q1, s.Q2, s.Q3, s.Q4) == ((100, 100), (6, 6), (50, 50), (0.4, 0.2)) and s.outer_time_scale == 1.0
    assert (s.Ka1, s.Ka2, s.Ka3, s.Ka4) == ((17.5, 17.5), (4.2, 4.2), (15, 15), (0.9, 0.9))
    eig = closed_loop_eigenvalues(cfg)
    assert np.all(eig.real < 0)
    quartics = []
    for axis in (0, 1):
        q1, q3 = s.Q1[axis] + s.Q2[axis], s.Q3[axis] + s.Q4[axis]
        k1, k3 = s.Ka1[axis] + s.Ka2[axis], s.Ka3[axis] + s.Ka4[axis]
        quartics.extend(np.roots([1.0, q3, q1 + q3 * k3, q1 * k3 + q3 * k1, q1 * k1]))
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.array(quartics)), rtol=1e-5)
