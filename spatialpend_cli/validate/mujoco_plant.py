"""MuJoCo's plant driven the way simulate.py drives ours (for `spatialpend validate`).

- rollout_states / mujoco_run / integrate_mujoco: open-loop runs under a given held input, all
  steps in C through mujoco.rollout (MuJoCo's RK4, timestep = our dt), with MuJoCo's own loop
  residual and energy evaluated afterwards;
- simulate_mujoco: one closed-loop run of our controller on MuJoCo's plant, with the rules of
  simulate.simulate_batch (zero-order hold, the impulse's overlap with each step, the statuses).

States go in and come out in our layout (dynamics.STATE_NAMES); mujoco_model maps them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import simulate as sim
from ..control import build_controller
from ..model import dynamics
from .mjcf import actuator_ids, coordinate_addresses, from_mujoco, pendulum_dofs, to_mujoco


@dataclass
class MujocoRun:
    """MuJoCo trajectories in our state layout, with the engine's own loop residual and energy."""

    x: np.ndarray              # (n, n_steps + 1, 8)
    sample_steps: np.ndarray   # (n_samples,) the steps at which the two below were evaluated
    loop_residual: np.ndarray  # (n, n_samples) |C on link 3 - C on link 4| in m
    energy: np.ndarray         # (n, n_samples) MuJoCo's potential + kinetic energy in J


def initial_mujoco_states(model, params, x0: np.ndarray) -> np.ndarray:
    """(n, nstate) MuJoCo full-physics states at our states x0 (on the loop, time 0)."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    qpos, qvel = to_mujoco(model, x0, params)
    data = mujoco.MjData(model)
    states = np.empty((len(x0), mujoco.mj_stateSize(model, spec)))
    for i in range(len(x0)):
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_getState(model, data, states[i], spec)
    return states


def rollout_states(model, params, x0: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(n, n_steps + 1, nstate) MuJoCo full-physics states from x0 under tau (n, n_steps, 2): its RK4
    (timestep = our dt) in C through mujoco.rollout, which releases the GIL while it runs."""
    import mujoco
    from mujoco import rollout

    n, n_steps = tau.shape[:2]
    control = np.zeros((n, n_steps, model.nu))
    control[..., actuator_ids(model)] = tau
    initial = initial_mujoco_states(model, params, x0)
    state, _ = rollout.rollout(model, mujoco.MjData(model), initial, control, nstep=n_steps)
    return np.concatenate([initial[:, None], state], axis=1)


def mujoco_run(model, state: np.ndarray, sample_stride: int = 10) -> MujocoRun:
    """Our state layout from rollout_states, with the loop residual and the energy evaluated by
    mj_forward at every sample_stride-th state (the rollout's own sensor record is not taken at
    the stored states)."""
    import mujoco

    qpos, qvel = state[..., 1: 1 + model.nq], state[..., 1 + model.nq: 1 + model.nq + model.nv]
    steps = np.arange(0, state.shape[1], sample_stride)
    n = state.shape[0]
    residual, energy = np.empty((n, steps.size)), np.empty((n, steps.size))
    site_3, site_4 = model.site("C_link3").id, model.site("C_link4").id
    data = mujoco.MjData(model)
    for i in range(n):
        for j, k in enumerate(steps):
            data.qpos[:], data.qvel[:] = qpos[i, k], qvel[i, k]
            mujoco.mj_forward(model, data)
            residual[i, j] = np.linalg.norm(data.site_xpos[site_3] - data.site_xpos[site_4])
            energy[i, j] = data.energy[0] + data.energy[1]
    return MujocoRun(x=from_mujoco(model, qpos, qvel), sample_steps=steps, loop_residual=residual, energy=energy)


def integrate_mujoco(model, params, x0: np.ndarray, tau: np.ndarray, sample_stride: int = 10) -> MujocoRun:
    """MuJoCo's RK4 from x0 under tau (n, n_steps, 2), with its loop residual and energy (mujoco_run)."""
    return mujoco_run(model, rollout_states(model, params, x0, tau), sample_stride)


def simulate_mujoco(model, cfg) -> sim.BatchResult:
    """One closed-loop run of cfg's controller on MuJoCo's plant, under cfg's disturbance section.

    The same rules as simulate.simulate_batch: the law is evaluated at the start of each control
    period and held, the impulse enters as its overlap with each step (simulate.impulse_force),
    and the statuses come from simulate.classify, applied to the whole recorded run at once (the
    stepping loop only stops early on a fall or s5 out of range). No noise (validate sets none).
    A controller's internal state (the Kalman estimate) is integrated by RK4 beside MuJoCo's step,
    with the measured output interpolated linearly over the step (MuJoCo's own RK4 stages are not
    visible from outside).
    """
    import mujoco

    settings = sim.settings_from_config(cfg)
    params = cfg.plant_params()
    controller = build_controller(cfg.simulation.controller, cfg)
    dist = sim.disturbances_from_configs([cfg], np.asarray(cfg.equilibrium_q()))
    if np.any(dist.actuator_band > 0) or np.any(dist.measurement_std > 0):
        raise ValueError("simulate_mujoco runs without noise; set the disturbance noise to zero")
    data = mujoco.MjData(model)
    qpos, qvel = to_mujoco(model, dist.x0, params)
    data.qpos[:], data.qvel[:] = qpos[0], qvel[0]
    act, dofs = actuator_ids(model), pendulum_dofs(model)
    qpos_adr, dof_adr = coordinate_addresses(model)
    dt, n_steps = settings.dt, settings.n_steps
    (s5_low, s5_high), fall = settings.s5_range, settings.fall_angle
    xs, us = np.full((n_steps + 1, dynamics.N_X), np.nan), np.full((n_steps + 1, dynamics.N_U), np.nan)
    xs[0] = x = dist.x0[0]
    z = controller.initial_internal(dist.x0[:, : dynamics.N_Q])
    u, k, law_undefined = np.zeros((1, dynamics.N_U)), 0, False
    while k < n_steps:
        t = k * dt
        if k % settings.control_steps == 0:
            u = np.clip(controller.output(t, x[None, : dynamics.N_Q], x[None], z), -settings.u_max, settings.u_max)
            if not np.isfinite(u).all():      # near-singular M_pa / M_pp: the run ends (left_workspace)
                law_undefined = True
                break
        us[k] = u[0]
        data.ctrl[act] = u[0]
        data.qfrc_applied[dofs] = sim.impulse_force(dist.impulse_windows, dist.impulse_torque, t, dt)[0]
        mujoco.mj_step(model, data)
        x_next = np.concatenate([data.qpos[qpos_adr], data.qvel[dof_adr]])
        if controller.n_internal:
            z = _internal_rk4(controller, x[None, : dynamics.N_Q], x_next[None, : dynamics.N_Q], u, z, dt)
        k += 1
        xs[k] = x = x_next
        if not (abs(x[2]) <= fall and abs(x[3]) <= fall and s5_low <= x[1] <= s5_high):
            break                             # ends here (classified below); also stops on NaN
    codes = sim.classify(xs[1: k + 1], np.zeros((k, 0)), np.zeros(k, dtype=bool), settings, params)
    ended = np.flatnonzero(codes != sim.RUNNING_CODE)
    last = int(ended[0]) + 1 if ended.size else k           # the last step of the run
    if ended.size:
        code = int(codes[ended[0]])
    elif law_undefined:
        code = sim.STATUS_CODES[sim.LEFT_WORKSPACE]
    else:
        code = sim.RUNNING_CODE
    xs[last + 1:], us[last:] = np.nan, np.nan
    us[last] = u[0]                           # the command held from the last sample, as simulate records it
    angles = np.max(np.abs(xs[: last + 1, 2:4]), axis=1)
    outside = np.flatnonzero(angles > settings.settle_tolerance)
    last_outside = outside[-1] * dt if outside.size else -np.inf
    if code == sim.RUNNING_CODE:
        settled = last_outside <= settings.duration - settings.settle_window + 1e-12
        code = sim.STATUS_CODES[sim.STABILISED if settled else sim.UNSETTLED]
    status = sim.STATUSES[code]
    rms = np.sqrt(np.mean(us[:last] ** 2, axis=0)) if last else np.zeros(dynamics.N_U)
    stride = settings.record_stride
    return sim.BatchResult(
        status=np.array([status]), end_time=np.array([last * dt]),
        max_abs_alpha=np.array([np.max(np.abs(xs[: last + 1, 2]))]),
        max_abs_beta=np.array([np.max(np.abs(xs[: last + 1, 3]))]),
        settling_time=np.array([max(last_outside, 0.0) if status == sim.STABILISED else np.nan]),
        rms_tau2=rms[:1], rms_f5=rms[1:], stabilised_definition=settings.stabilised_definition(),
        design=controller.design(), t=np.arange(0, n_steps + 1, stride) * dt,
        x=xs[None, ::stride], u=us[None, ::stride])


def _internal_rk4(controller, y0: np.ndarray, y1: np.ndarray, u: np.ndarray, z: np.ndarray, dt: float) -> np.ndarray:
    """RK4 of the controller's internal state over one step, the output interpolated from y0 to y1."""
    y_mid = 0.5 * (y0 + y1)
    k1 = controller.internal_derivative(y0, u, z)
    k2 = controller.internal_derivative(y_mid, u, z + 0.5 * dt * k1)
    k3 = controller.internal_derivative(y_mid, u, z + 0.5 * dt * k2)
    k4 = controller.internal_derivative(y1, u, z + dt * k3)
    return z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
