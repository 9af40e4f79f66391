"""Warnings about settings that are valid but cannot give a meaningful run.

The library never prints: these functions return one-line messages, and the CLI shows each as
``warning: ...`` on stderr and goes on. A returned list (not ``warnings.warn``) because the checks
run once per command on the resolved config, never inside the batched or parallel hot path, where
Python warnings would be repeated per chunk or lost in worker processes.
"""
from __future__ import annotations

import numpy as np

from ..config import Config
from ..control import resolve_controller
from ..control.discrete import spectral_radius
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


def control_period_warnings(cfg: Config) -> list[str]:
    """A control period beyond the stability limit of the controller's sampled linear loop, known from the
    linearisation (its spec's sampled_linear_loop hook, control/registry.py; none without one).

    The loop at the configured period and delay is checked; where the design's gains do not depend on the
    period (the hook answers at another period), the limit is found by bisection and stated.
    """
    s = cfg.simulation
    spec = resolve_controller(s.controller)
    if spec.sampled_linear_loop is None:
        return []                      # no cheap limit (the sliding-mode law)
    try:
        controller = spec.build(cfg)
    except ValueError:
        return []                      # the run itself reports a design that fails
    radius = spectral_radius(spec.sampled_linear_loop(controller, None))
    if radius < 1:
        return []
    what = f"the sampled {spec.label} loop ({spec.design_in(cfg)}, {cfg.sensors.delay_samples} sample(s) of delay"
    stable, unstable = 0.0, s.control_period_s          # bisect for the limit, to say it
    for _ in range(30):
        middle = 0.5 * (stable + unstable)
        loop = spec.sampled_linear_loop(controller, middle)
        if loop is None:               # the gains are the period's: no limit to state
            return [f"simulation.control_period_s = {s.control_period_s:g} s: {what}, linearised at x_e) is unstable "
                    f"(spectral radius {radius:.3g})"]
        stable, unstable = (middle, unstable) if spectral_radius(loop) < 1 else (stable, middle)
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
