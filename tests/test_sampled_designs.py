"""Sampled-data designs (control/discrete.py): eigenvalues of the sampled linear loop and the
nonlinear closed loop agree on which designs hold at which control period, delay and encoder."""
import numpy as np
import pytest

from spatialpend_cli.config import DEFAULT_CONFIG, load_config
from spatialpend_cli.control import build_controller, discrete
from spatialpend_cli.control.lqg import OUTPUT_MATRIX, lqr_weights, plant_linearisation
from spatialpend_cli.sim import DIVERGED, FELL, STABILISED, UNSETTLED, simulate_configs

# the plant's RK4 step; every control period below is a whole number of it
STEP = ["simulation.dt_s=5e-4", "simulation.record_interval_s=5e-4", "simulation.duration_s=1.5"]
DISTURBANCES = ["disturbance.alpha0_deg=3.0", "disturbance.impulse_mNm=300"]   # 300 mN m for 1 ms on alpha


def lqr_config(period: float, design: str, *extra: str):
    return load_config(DEFAULT_CONFIG, STEP + ["simulation.controller=lqr", f"simulation.control_period_s={period}",
                                              f"lqr.design={design}", *extra])


def run_both(period: float, design: str, *extra: str):
    return simulate_configs([lqr_config(period, design, *extra, d) for d in DISTURBANCES], record=False)


@pytest.fixture(scope="module")
def model():
    cfg = load_config(DEFAULT_CONFIG)
    A, B, _ = plant_linearisation(cfg)
    Q, R = lqr_weights(cfg.lqr.rho, cfg.lqr.gamma)
    return A, B, Q, R


def test_zero_order_hold_of_a_double_integrator_is_exact():
    Ad, Bd = discrete.zero_order_hold(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 0.1)
    np.testing.assert_allclose(Ad, [[1.0, 0.1], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(Bd, [[0.005], [0.1]], atol=1e-15)


def test_delay_augmented_model_shifts_the_held_commands():
    Ad, Bd = np.array([[2.0]]), np.array([[3.0]])
    A_aug, B_aug = discrete.delay_augmented(Ad, Bd, 2)
    xi = np.array([1.0, 10.0, 20.0])                       # x, c_k-2, c_k-1
    np.testing.assert_allclose(A_aug @ xi + B_aug @ [30.0], [2.0 + 3.0 * 10.0, 20.0, 30.0])


@pytest.mark.parametrize("period", [1e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2])
def test_discrete_design_is_stable_at_every_period_from_a_tenth_to_twenty_ms(model, period):
    A, B, Q, R = model
    Ad, Bd = discrete.zero_order_hold(A, B, period)
    K = discrete.dlqr_gain(Ad, Bd, Q, R)
    assert discrete.spectral_radius(discrete.sampled_closed_loop(Ad, Bd, K, None, 0)) < 1


def test_continuous_gain_under_a_hold_is_stable_at_half_a_ms_only(model):
    A, B, Q, R = model
    K = discrete.dlqr_gain(*discrete.zero_order_hold(A, B, 1e-3), Q, R)   # noqa: F841 (the discrete one, for contrast)
    from spatialpend_cli.control.lqg import lqr_gain

    K_c = lqr_gain(A, B, 0.75, 0.015)
    radius = {T: discrete.spectral_radius(discrete.sampled_closed_loop(*discrete.zero_order_hold(A, B, T), K_c, None, 0))
              for T in (5e-4, 1e-3, 2e-3)}
    assert radius[5e-4] < 1 < radius[1e-3] < radius[2e-3]
    delayed = discrete.spectral_radius(discrete.sampled_closed_loop(*discrete.zero_order_hold(A, B, 5e-4), K_c, None, 1))
    assert delayed > 1                                      # one sample of delay breaks it already at 0.5 ms


@pytest.mark.parametrize("period", [1e-3, 2e-3, 5e-3])
def test_discrete_lqr_holds_the_nonlinear_plant_where_its_sampled_loop_is_stable(period):
    result = run_both(period, "discrete")
    radius = result.design["sampled_spectral_radius"]
    assert radius < 1
    assert list(result.status) == [STABILISED, STABILISED], (period, result.status)
    assert np.all(result.settling_time <= 1.5)


def test_continuous_lqr_held_at_one_ms_fails_as_its_sampled_eigenvalues_say():
    result = run_both(1e-3, "continuous")
    assert result.design["sampled_spectral_radius"] > 1
    assert set(result.status) <= {FELL, DIVERGED, UNSETTLED, "left_workspace"}, result.status


def test_one_sample_of_delay_at_one_ms_delay_aware_holds_with_margin_the_plain_design_is_near_its_limit(model):
    A, B, Q, R = model
    Ad, Bd = discrete.zero_order_hold(A, B, 1e-3)
    K_plain = discrete.dlqr_gain(Ad, Bd, Q, R)
    K_aware = {d: discrete.dlqr_gain(Ad, Bd, Q, R, d) for d in (1, 2)}
    radius_plain = {d: discrete.spectral_radius(discrete.sampled_closed_loop(Ad, Bd, K_plain, None, d)) for d in (1, 2)}
    radius_aware = {d: discrete.spectral_radius(discrete.sampled_closed_loop(Ad, Bd, K[:, :8], K[:, 8:], d))
                    for d, K in K_aware.items()}
    print(f"spectral radius at 1 ms, delay 1: plain {radius_plain[1]:.6f}, delay-aware {radius_aware[1]:.6f}; "
          f"delay 2: plain {radius_plain[2]:.4f}, delay-aware {radius_aware[2]:.6f}")
    # both stable at one sample, but the plain design's fast modes moved out towards the unit circle:
    # one more sample breaks it, while the delay-aware design keeps the undelayed loop's eigenvalues
    assert radius_plain[1] < 1 and radius_aware[1] < 1
    assert radius_plain[2] > 1 > radius_aware[2]
    fast_plain = np.sort(np.abs(np.linalg.eigvals(discrete.sampled_closed_loop(Ad, Bd, K_plain, None, 1))))
    fast_aware = np.sort(np.abs(np.linalg.eigvals(discrete.sampled_closed_loop(Ad, Bd, K_aware[1][:, :8], K_aware[1][:, 8:], 1))))
    assert fast_plain[-8] > 0.9 > fast_aware[-8]            # the crank-rate modes: ~0.95 against ~0.1

    plain, aware = (simulate_configs([lqr_config(1e-3, design, "sensors.delay_samples=1", d) for d in DISTURBANCES],
                                     record=False) for design in ("discrete", "delay_aware"))
    assert list(aware.status) == [STABILISED, STABILISED]
    assert aware.design["sampled_spectral_radius"] == pytest.approx(radius_aware[1])
    assert plain.design["sampled_spectral_radius"] == pytest.approx(radius_plain[1])


def test_discrete_kalman_filter_is_the_filter_form_and_one_step_matches_a_hand_computation():
    # scalar: a = 2, c = 1, w = v = 1: the DARE gives P = 2 + sqrt(5), the filter gain P / (P + 1) and the
    # predictor gain python-control's dlqe returns, a P / (P + 1)
    M, L_p = discrete.filter_gain(np.array([[2.0]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[1.0]]))
    P = 2 + np.sqrt(5)
    assert M[0, 0] == pytest.approx(P / (P + 1), rel=1e-12)
    assert L_p[0, 0] == pytest.approx(2 * P / (P + 1), rel=1e-12)

    cfg = load_config(DEFAULT_CONFIG, ["simulation.control_period_s=1e-3", "simulation.dt_s=1e-4",
                                       "kalman.design=discrete", "lqr.design=discrete"])
    lqg = build_controller("lqg", cfg)
    rng = np.random.default_rng(3)
    y_eq = np.asarray(cfg.equilibrium_q())
    estimate = rng.normal(scale=1e-2, size=(1, 8))            # x+_k-1 - x_e
    applied = rng.normal(scale=0.1, size=(1, 2))
    y = y_eq + rng.normal(scale=1e-2, size=(1, 4))
    A, B, _ = plant_linearisation(cfg)
    Ad, Bd = discrete.zero_order_hold(A, B, 1e-3)
    prior = Ad @ estimate[0] + Bd @ applied[0]
    by_hand = prior + lqg.K_f @ ((y[0] - y_eq) - OUTPUT_MATRIX @ prior)
    updated = lqg.internal_update(y, np.zeros((1, 2)), applied, estimate)
    np.testing.assert_allclose(updated[0], by_hand, rtol=1e-12, atol=1e-15)
    # the filter-form error dynamics (I - M C) Ad are stable and it estimates between instants by holding
    assert lqg.design()["estimator_spectral_radius"] < 1
    np.testing.assert_array_equal(lqg.internal_derivative(y, applied, estimate), 0.0)


def test_discrete_lqg_holds_the_nonlinear_plant_at_one_ms_with_a_delay():
    configs = [load_config(DEFAULT_CONFIG, STEP + ["simulation.controller=lqg", "simulation.control_period_s=1e-3",
                                                  "lqr.design=delay_aware", "kalman.design=discrete",
                                                  "sensors.delay_samples=1", d]) for d in DISTURBANCES]
    result = simulate_configs(configs, record=False)
    assert list(result.status) == [STABILISED, STABILISED]


def tilt_response(*extra):
    cfg = load_config(DEFAULT_CONFIG, ["simulation.controller=lqr", "simulation.dt_s=5e-4",
                                       "simulation.control_period_s=5e-4", "simulation.record_interval_s=5e-4",
                                       "simulation.duration_s=1.5", "disturbance.alpha0_deg=3.0", *extra])
    return simulate_configs([cfg])


def test_fine_encoders_barely_change_the_lqr_response_and_coarse_ones_leave_an_error_of_the_quantum():
    exact = tilt_response()
    fine = tilt_response("sensors.counts_per_rev=65536")
    difference = np.rad2deg(np.nanmax(np.abs(fine.x[0, :, 2:4] - exact.x[0, :, 2:4])))
    assert difference < 0.01, difference

    coarse = tilt_response("sensors.counts_per_rev=256")
    quantum = 2 * np.pi / 256
    # below half a quantum the encoder reads zero and the law cannot see the angle, so the pendulum
    # cannot be held closer than that: it either leaves (falls) or keeps moving out to the quantum
    if coarse.status[0] in (STABILISED, UNSETTLED):
        late = coarse.t > 0.5
        late_error = np.nanmax(np.abs(coarse.x[0, late, 2:4]))
        assert late_error >= 0.5 * quantum * 0.9, (np.rad2deg(late_error), np.rad2deg(quantum))
    else:
        assert coarse.status[0] in (FELL, DIVERGED, "left_workspace")
    print(f"256 counts: {coarse.status[0]}, max |alpha| {np.rad2deg(coarse.max_abs_alpha[0]):.3f} deg; "
          f"65536 counts: largest angle difference {difference:.5f} deg")
