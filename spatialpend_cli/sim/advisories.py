"""Warnings about settings that are valid but cannot give a meaningful run.

The library never prints: these functions return one-line messages, and the CLI shows each as
``warning: ...`` on stderr and goes on. A returned list (not ``warnings.warn``) because the checks
run once per command on the resolved config, never inside the batched or parallel hot path, where
Python warnings would be repeated per chunk or lost in worker processes.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ..config import Config
from ..control import build_controller
from ..control.lqg import OUTPUT_MATRIX
from ..model.kinematics import pivot_condition


def equilibrium_warnings(cfg: Config) -> list[str]:
    """x_e at a near-singular pose: pivot LCI below workspace.near_singular_lci (gains reach ~1e7 there)."""
    e, tolerance = cfg.equilibrium, cfg.workspace.near_singular_lci
    theta2, s5 = cfg.equilibrium_q()[:2]
    pivot = pivot_condition(np.cos(theta2), np.sin(theta2), np.asarray(s5), cfg.link_lengths(), cfg.branch())
    if not bool(pivot.valid) or not float(pivot.lci) < tolerance:   # a loop that cannot close is an error elsewhere
        return []
    return [f"equilibrium (theta2_deg = {e.theta2_deg:g}, s5_mm = {e.s5_mm:g}) is near-singular: pivot LCI "
            f"{float(pivot.lci):.3g} < workspace.near_singular_lci = {tolerance:g}; designed gains grow without bound there"]


def sampled_loop_radius(A: np.ndarray, B: np.ndarray, K_r: np.ndarray, period: float,
                        K_f: np.ndarray | None = None) -> float:
    """Spectral radius of the linearised loop whose law is evaluated every `period` and held (ZOH).

    Full state (eq 21): x_{k+1} = (Phi - Gamma K_r) x_k. With the Kalman filter (eq 22) integrated
    continuously between samples and u = -K_r x_hat(t_k) held, the loop is the 16-state system
    [x, x_hat]. A radius >= 1 means the sampled loop is unstable though the continuous design is not.
    """
    n, m = B.shape
    if K_f is None:
        F, G, K = A, B, K_r
    else:
        F = np.block([[A, np.zeros((n, n))], [K_f @ OUTPUT_MATRIX, A - K_f @ OUTPUT_MATRIX]])
        G, K = np.vstack([B, B]), np.hstack([np.zeros((m, n)), K_r])
    size = F.shape[0]
    augmented = np.zeros((size + m, size + m))
    augmented[:size, :size], augmented[:size, size:] = F, G
    E = expm(augmented * period)       # [[Phi, Gamma], [0, I]]: the exact ZOH discretisation
    return float(np.max(np.abs(np.linalg.eigvals(E[:size, :size] - E[:size, size:] @ K))))


def control_period_warnings(cfg: Config) -> list[str]:
    """A control period beyond the sampled LQR / LQG loop's stability limit (known from the linearisation).

    For a continuous design held at the period (no delay) the limit is found by bisection and stated;
    for a discrete or delay-aware design, or with a delay, the regulator's own sampled loop
    (control.lqg.LQR.sampled_closed_loop) at the configured period and delay is checked.
    """
    s = cfg.simulation
    if s.controller not in ("lqr", "lqg"):
        return []                      # no cheap limit for the sliding-mode law
    try:
        controller = build_controller(s.controller, cfg)
    except ValueError:
        return []                      # the run itself reports a design that fails
    regulator = getattr(controller, "regulator", controller)
    what = f"the sampled {s.controller.upper()} loop ({cfg.lqr.design} design, {cfg.sensors.delay_samples} sample(s) of delay"
    if cfg.lqr.design != "continuous" or cfg.sensors.delay_samples or cfg.kalman.design != "continuous":
        radius = float(np.max(np.abs(np.linalg.eigvals(regulator.sampled_closed_loop()))))
        if radius < 1:
            return []
        return [f"simulation.control_period_s = {s.control_period_s:g} s: {what}, linearised at x_e) is unstable "
                f"(spectral radius {radius:.3g})"]
    args = (controller.A, controller.B, controller.K_r)
    K_f = getattr(controller, "K_f", None)
    radius = sampled_loop_radius(*args, s.control_period_s, K_f)
    if radius < 1:
        return []
    stable, unstable = 0.0, s.control_period_s          # bisect for the limit, to say it
    for _ in range(30):
        middle = 0.5 * (stable + unstable)
        stable, unstable = (middle, unstable) if sampled_loop_radius(*args, middle, K_f) < 1 else (stable, middle)
    return [f"simulation.control_period_s = {s.control_period_s:g} s: {what}, zero-order hold, linearised at x_e) "
            f"is unstable (spectral radius {radius:.3g}); it is stable below about {stable:.2g} s"]


def run_warnings(cfg: Config) -> list[str]:
    """Every warning about a closed-loop run of `cfg` (dt, impulse timing, x_e, control period)."""
    s, d = cfg.simulation, cfg.disturbance
    messages = []
    if s.dt_s >= s.duration_s:
        messages.append(f"simulation.dt_s = {s.dt_s:g} s equals simulation.duration_s: the run is a single step")
    late = [t for t in (d.impulse_start_s, *d.impulse_repeat_starts_s) if t >= s.duration_s]
    if d.impulse_mNm > 0 and late:
        messages.append(f"disturbance.impulse_start_s: an impulse starting at {late[0]:g} s never acts in a "
                        f"{s.duration_s:g} s run (simulation.duration_s)")
    return messages + equilibrium_warnings(cfg) + control_period_warnings(cfg)
