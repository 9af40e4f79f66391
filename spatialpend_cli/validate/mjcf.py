"""The plant as a MuJoCo model, built from the resolved config (for `spatialpend validate`).

MuJoCo is an independent physics engine: it integrates the multibody equations of a kinematic
tree itself, so agreement with our generated equations (model/dynamics.py, eqs 6-11) checks the
derivation, the loop closure and the parameters at once. The MJCF is generated from the config
every time (`mjcf_xml`); no static XML can drift from Table 1 or a changed length.

The tree (NOTES "Readings"; the mechanism lies in the plane z = 0, gravity is -z):

    world -- link2 (hinge theta2 about z at A = (L1, 0))
               -- link3 (hinge about z at B, angle theta3 - theta2)
                    -- pendulum (hinges alpha about link 3's x axis B -> C, then beta about the
                       new y axis, both at O_j: R = Rz(theta3) Rx(alpha) Ry(beta))
          -- slider (slide s5 along y, D = (0, s5))
               -- link4 (hinge theta4 about z at D)

and the loop is closed by a `connect` equality holding link 3's end C on link 4's end C.
MuJoCo computes the second anchor from the model's reference pose, so the bodies are placed in
the configured equilibrium pose on the configured assembly branch (joint `ref` values make every
joint position the absolute angle or length our coordinates use: qpos(theta2) = theta2,
qpos(s5) = s5, qpos(theta4) = theta4, qpos(theta3_rel) = theta3 - theta2).

Inertias: each link's centre of mass at mid-length with I_z about it; the links only turn about
z, so their x and y inertias never enter and are set equal to I_z (MuJoCo asks for a valid
inertia). The slider is a point mass on D (it only slides; its inertia never enters either).
The pivot mass sits at O_j, link 3's centre of mass, and is added to m3 (as model/dynamics.py does).
The pendulum's centre of mass is pendulum_com_distance along the body z axis with principal
inertias (Ipx, Ipy, Ipz) about it; the universal joint's cross piece is massless (both hinges in
one body). Actuators: motors tau2 on theta2 and f5 on s5 (gear 1, no limits).

Integrator: MuJoCo's RK4 with the configured dt. Contacts are disabled (the geoms are for the
viewer only and carry no mass). The connect constraint is soft in MuJoCo; connect_solref and
CONNECT_SOLIMP make it as stiff as the engine and the step allow (docs/validate.md for the measured floor
this leaves).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..model import dynamics
from ..model.kinematics import loop_closure

if TYPE_CHECKING:
    import mujoco

INSTALL_HINT = "pip install 'spatialpend[mujoco]'"
JOINT_NAMES = ("theta2", "theta3_rel", "alpha", "beta", "s5", "theta4")
"""MuJoCo's joints, in the tree's order (qpos and qvel addresses follow it)."""
CONNECT_TIME_STEPS = 3.0
"""The loop constraint's reference dynamics: critically damped with time constant this many steps
dt (k = (1 / (3 dt))^2 = 1.1e7 s^-2, b = 2 / (3 dt) at dt = 1e-4 s). Stiffer is not better: at
one step the coordinates' floor rises tenfold, and beyond dt sqrt(k) = 2.8 RK4 is unstable."""
CONNECT_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
"""Impedance of the loop constraint at MuJoCo's maximum (mjMAXIMP = 0.9999) at every violation."""


class LoopCannotClose(ValueError):
    """The linkage cannot be assembled at the configured equilibrium (theta2, s5)."""


def mujoco_available() -> bool:
    """True if the optional `mujoco` package can be imported."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def _num(value: float) -> str:
    return repr(float(value))


def _vec(*values: float) -> str:
    return " ".join(_num(v) for v in values)


def equilibrium_assembly(cfg) -> tuple[float, float, float, float]:
    """(theta2, s5, theta3, theta4) of the configured equilibrium on the configured branch.

    Raises LoopCannotClose if the loop of eqs 1-2 does not close there.
    """
    theta2, s5 = cfg.equilibrium_q()[:2]
    closure = loop_closure(np.float64(theta2), np.float64(s5), cfg.link_lengths(), cfg.branch())
    if not bool(closure.valid):
        raise LoopCannotClose(f"{cfg.linkage_at_equilibrium()}: the linkage cannot close there, so no MuJoCo model "
                              "can be assembled; choose another equilibrium or link lengths")
    return float(theta2), float(s5), float(closure.theta3), float(closure.theta4)


def _links_text(cfg) -> str:
    m = cfg.mechanism
    return f"(L1, L2, L3, L4) = ({m.L1_mm:g}, {m.L2_mm:g}, {m.L3_mm:g}, {m.L4_mm:g}) mm"


def connect_solref(dt: float) -> tuple[float, float]:
    """solref (-k, -b) of the loop constraint for the step dt (negative solref: direct stiffness k
    in 1/s^2 and damping b in 1/s of the constraint's reference acceleration -b v - k r)."""
    rate = 1.0 / (CONNECT_TIME_STEPS * dt)
    return -rate**2, -2.0 * rate


def mjcf_xml(cfg, solref: tuple[float, float] | None = None,
             solimp: tuple[float, ...] = CONNECT_SOLIMP) -> str:
    """The MJCF text of the plant from the resolved config (module docstring for the model).

    solref (default connect_solref(dt)) and solimp of the loop constraint can be changed to
    measure the engine's floor. Raises LoopCannotClose where the linkage cannot be assembled at
    the equilibrium.
    """
    solref = connect_solref(cfg.simulation.dt_s) if solref is None else solref
    p = cfg.plant_params()
    links = p.links
    theta2_e, s5_e, theta3_e, theta4_e = equilibrium_assembly(cfg)
    alpha_e, beta_e = cfg.equilibrium_q()[2:]
    Ipx, Ipy, Ipz = p.pendulum_inertia
    bar = 'type="capsule" size="0.006" contype="0" conaffinity="0" group="1"'
    m = cfg.mechanism
    return f"""<mujoco model="spatialpend">
  <!-- Generated by spatialpend from the resolved config; links {_links_text(cfg)},
       equilibrium theta2 = {cfg.equilibrium.theta2_deg:g} deg, s5 = {cfg.equilibrium.s5_mm:g} mm, branch {m.branch}.
       SI units; the mechanism lies in the plane z = 0, gravity is -z. -->
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{_num(cfg.simulation.dt_s)}" integrator="RK4" gravity="0 0 {_num(-p.gravity)}"
          solver="Newton" iterations="20" tolerance="1e-14">
    <flag contact="disable" energy="enable"/>
  </option>
  <worldbody>
    <body name="link2" pos="{_vec(links.L1, 0, 0)}" axisangle="0 0 1 {_num(theta2_e)}">
      <joint name="theta2" type="hinge" axis="0 0 1" ref="{_num(theta2_e)}"/>
      <inertial pos="{_vec(links.L2 / 2, 0, 0)}" mass="{_num(p.m2)}" diaginertia="{_vec(p.I2z, p.I2z, p.I2z)}"/>
      <geom name="link2" {bar} fromto="{_vec(0, 0, 0, links.L2, 0, 0)}"/>
      <body name="link3" pos="{_vec(links.L2, 0, 0)}" axisangle="0 0 1 {_num(theta3_e - theta2_e)}">
        <joint name="theta3_rel" type="hinge" axis="0 0 1" ref="{_num(theta3_e - theta2_e)}"/>
        <!-- pivot_mass = {_num(p.pivot_mass)} kg sits at O_j, link 3's centre of mass: added to m3 -->
        <inertial pos="{_vec(links.L3 / 2, 0, 0)}" mass="{_num(p.m3 + p.pivot_mass)}" diaginertia="{_vec(p.I3z, p.I3z, p.I3z)}"/>
        <geom name="link3" {bar} fromto="{_vec(0, 0, 0, links.L3, 0, 0)}"/>
        <site name="C_link3" pos="{_vec(links.L3, 0, 0)}"/>
        <body name="pendulum" pos="{_vec(links.L3 / 2, 0, 0)}">
          <joint name="alpha" type="hinge" axis="1 0 0"/>
          <joint name="beta" type="hinge" axis="0 1 0"/>
          <inertial pos="{_vec(0, 0, p.pendulum_com_distance)}" mass="{_num(p.pendulum_mass)}" diaginertia="{_vec(Ipx, Ipy, Ipz)}"/>
          <geom name="pendulum" {bar} fromto="{_vec(0, 0, 0, 0, 0, p.pendulum_length)}"/>
        </body>
      </body>
    </body>
    <body name="slider" pos="{_vec(0, s5_e, 0)}">
      <joint name="s5" type="slide" axis="0 1 0" ref="{_num(s5_e)}"/>
      <inertial pos="0 0 0" mass="{_num(p.m5)}" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="slider" type="box" size="0.02 0.02 0.01" contype="0" conaffinity="0" group="1"/>
      <body name="link4" axisangle="0 0 1 {_num(theta4_e)}">
        <joint name="theta4" type="hinge" axis="0 0 1" ref="{_num(theta4_e)}"/>
        <inertial pos="{_vec(links.L4 / 2, 0, 0)}" mass="{_num(p.m4)}" diaginertia="{_vec(p.I4z, p.I4z, p.I4z)}"/>
        <geom name="link4" {bar} fromto="{_vec(0, 0, 0, links.L4, 0, 0)}"/>
        <site name="C_link4" pos="{_vec(links.L4, 0, 0)}"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <connect name="loop_C" body1="link3" body2="link4" anchor="{_vec(links.L3, 0, 0)}"
             solref="{_vec(*solref)}" solimp="{_vec(*solimp)}"/>
  </equality>
  <actuator>
    <motor name="tau2" joint="theta2" gear="1"/>
    <motor name="f5" joint="s5" gear="1"/>
  </actuator>
  <sensor>
    <framepos name="loop_residual" objtype="site" objname="C_link3" reftype="site" refname="C_link4"/>
  </sensor>
  <keyframe>
    <key name="equilibrium" qpos="{_vec(theta2_e, theta3_e - theta2_e, alpha_e, beta_e, s5_e, theta4_e)}"/>
  </keyframe>
</mujoco>
"""


def build_model(cfg, **constraint) -> "mujoco.MjModel":
    """The compiled MuJoCo model of `mjcf_xml(cfg, **constraint)`."""
    import mujoco

    return mujoco.MjModel.from_xml_string(mjcf_xml(cfg, **constraint))


def _addresses(model) -> tuple[np.ndarray, np.ndarray]:
    import mujoco

    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in JOINT_NAMES]
    return model.jnt_qposadr[ids], model.jnt_dofadr[ids]


def to_mujoco(model, x: np.ndarray, params: dynamics.PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """(qpos (n, nq), qvel (n, nv)) of our states x (n, 8) in STATE_NAMES order, on the loop.

    The passive link angles come from the loop closure and their rates from the velocity
    coefficients (dynamics.loop_rates), so the MuJoCo state starts exactly on the constraint.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    q, qd = x[:, : dynamics.N_Q], x[:, dynamics.N_Q:]
    theta2, s5, alpha, beta = q.T
    closure = loop_closure(theta2, s5, params.links, params.branch)
    a3, b3, a4, b4, _, _ = dynamics.loop_rates(q, qd, params)
    theta3_dot = a3 * qd[:, 1] + b3 * qd[:, 0]
    theta4_dot = a4 * qd[:, 1] + b4 * qd[:, 0]
    positions = (theta2, closure.theta3 - theta2, alpha, beta, s5, closure.theta4)
    rates = (qd[:, 0], theta3_dot - qd[:, 0], qd[:, 2], qd[:, 3], qd[:, 1], theta4_dot)
    qpos_adr, dof_adr = _addresses(model)
    qpos, qvel = np.zeros((x.shape[0], model.nq)), np.zeros((x.shape[0], model.nv))
    qpos[:, qpos_adr] = np.column_stack(positions)
    qvel[:, dof_adr] = np.column_stack(rates)
    return qpos, qvel


def coordinate_addresses(model) -> tuple[np.ndarray, np.ndarray]:
    """(qpos addresses, dof addresses) of our coordinates theta2, s5, alpha, beta, in that order."""
    qpos_adr, dof_adr = _addresses(model)
    pick = [JOINT_NAMES.index(name) for name in ("theta2", "s5", "alpha", "beta")]
    return qpos_adr[pick], dof_adr[pick]


def from_mujoco(model, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Our state (..., 8) in STATE_NAMES order from MuJoCo's qpos (..., nq) and qvel (..., nv)."""
    qpos_adr, dof_adr = coordinate_addresses(model)
    return np.concatenate([qpos[..., qpos_adr], qvel[..., dof_adr]], axis=-1)


def actuator_ids(model) -> np.ndarray:
    """Actuator indices of (tau2, f5), in dynamics.INPUT_NAMES order."""
    import mujoco

    return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) for name in dynamics.INPUT_NAMES])


def pendulum_dofs(model) -> np.ndarray:
    """The dof addresses of (alpha, beta): where a torque on the pendulum joints enters qfrc_applied."""
    return _addresses(model)[1][[JOINT_NAMES.index("alpha"), JOINT_NAMES.index("beta")]]


def body_pose(model, data, name: str) -> dynamics.BodyPose:
    """World pose of a body's centre of mass in MuJoCo (xipos, ximat), to compare with dynamics.body_poses."""
    body = model.body(name)
    return dynamics.BodyPose(np.array(data.xipos[body.id]), np.array(data.ximat[body.id]).reshape(3, 3))


def equilibrium_residual(model) -> float:
    """|loop residual| (m) of the model's own reference pose: zero when it was assembled on the loop."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return float(np.linalg.norm(data.sensor("loop_residual").data))


__all__ = ["CONNECT_SOLIMP", "CONNECT_TIME_STEPS", "connect_solref", "INSTALL_HINT", "JOINT_NAMES", "LoopCannotClose", "actuator_ids",
           "body_pose", "build_model", "coordinate_addresses", "equilibrium_assembly", "from_mujoco", "mjcf_xml", "mujoco_available",
           "pendulum_dofs", "to_mujoco"]

