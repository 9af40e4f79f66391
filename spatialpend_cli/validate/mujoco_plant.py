"""MuJoCo's plant, driven as simulate drives ours (for `spatialpend validate`).

- rollout_states / mujoco_run / integrate_mujoco: open-loop runs under a given held input, all
  steps in C through mujoco.rollout (MuJoCo's RK4, timestep = our dt), with MuJoCo's own loop
  residual and energy evaluated afterwards;
- MujocoPlant: MuJoCo's plant as a plant backend of the numpy reference engine (sim/numpy_engine.py),
  so a closed loop on it runs the very loop ours runs: the same sensing, rig, control law, internal
  update and statuses (simulate_mujoco).

States go in and come out in our layout (dynamics.STATE_NAMES); mjcf.py maps them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spatialpend_cli.model import dynamics
from spatialpend_cli.sim import rig as rig_model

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


class MujocoPlant:
    """MuJoCo's plant of `model` as a plant backend of the numpy engine (numpy_engine.RK4Plant's contract),
    one MjData per run, started at our states x0 (n, 8).

    A step is one mj_step (MuJoCo's RK4 at our dt) with the effort and the actuator noise as the actuators'
    controls and the pendulum torque applied, held over the step; MuJoCo's state is the truth, so the
    state handed in is the one this plant handed out. The controller's continuous internal state is
    integrated by RK4 beside it, the measured output taken at the step's ends and interpolated linearly
    between (MuJoCo's own stages are not visible from outside). `params` (ours) answer the statuses'
    questions (classify: the loop closes). MuJoCo's actuators act at once: a rig with an actuator lag is
    not modelled here (refused by validate)."""

    def __init__(self, model, params, x0: np.ndarray, data: list | None = None):
        import mujoco

        self.model, self.params = model, params
        self.act, self.dofs = actuator_ids(model), pendulum_dofs(model)
        self.qpos_adr, self.dof_adr = coordinate_addresses(model)
        if data is None:
            qpos, qvel = to_mujoco(model, x0, params)
            data = []
            for i in range(len(x0)):
                run = mujoco.MjData(model)
                run.qpos[:], run.qvel[:] = qpos[i], qvel[i]
                data.append(run)
        self.data = data

    def take(self, rows) -> "MujocoPlant":
        rows = np.arange(len(self.data))[rows]
        return MujocoPlant(self.model, self.params, None, [self.data[i] for i in rows])

    def step(self, bank, group, x, z, effort, u, actuator_noise, pendulum_torque, measurement_noise, rig, dt):
        """(x_next, z_next, effort_next, undefined) as RK4Plant.step gives them, on MuJoCo's plant."""
        import mujoco

        x_next = np.empty_like(x)
        for i, data in enumerate(self.data):
            data.ctrl[self.act] = u[i] + actuator_noise[i]
            data.qfrc_applied[self.dofs] = pendulum_torque[i]
            mujoco.mj_step(self.model, data)
            x_next[i, : dynamics.N_Q], x_next[i, dynamics.N_Q:] = data.qpos[self.qpos_adr], data.qvel[self.dof_adr]
        if bank.n_internal:
            y0 = rig_model.measure(rig, x[:, : dynamics.N_Q], measurement_noise)
            y1 = rig_model.measure(rig, x_next[:, : dynamics.N_Q], measurement_noise)
            y_mid = 0.5 * (y0 + y1)
            k1 = bank.internal_derivative(group, y0, u, z)
            k2 = bank.internal_derivative(group, y_mid, u, z + 0.5 * dt * k1)
            k3 = bank.internal_derivative(group, y_mid, u, z + 0.5 * dt * k2)
            k4 = bank.internal_derivative(group, y1, u, z + dt * k3)
            z = z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x_next, z, u, np.zeros(x.shape[0], dtype=bool)


def simulate_mujoco(model, configs):
    """The closed loops of `configs` (their controllers, rigs and disturbances; one plant) on MuJoCo's plant in one
    batch (sim.simulate with the MujocoPlant backend of the numpy engine): a BatchResult, as
    sim.simulate_groups gives ours."""
    from spatialpend_cli import sim

    plan = sim.plan_from_configs(configs, mixed=True)
    return sim.simulate(plan, "numpy", plant=MujocoPlant(model, configs[0].plant_params(), plan.disturbances.x0))
