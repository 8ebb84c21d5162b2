"""The 135 cm salamander robot as MJCF: 7 box links, 6 yaw hinges, 4 continuously rotating limbs.

The robot faces +y with its girdle midpoint at the origin. Contact is only between the floor plane
and 11 spheres (7 belly spheres, 4 feet): no self-collision, no box contacts (MJX speed, see
docs/model.md). Contact geoms have `priority=1` so that the terrain sets their friction and
softness per env and per position (salamander_mjx.terrain) rather than the floor's.
"""

from __future__ import annotations

import mujoco
import numpy as np

from salamander_mjx import constants as C
from salamander_mjx.config import Config


def _link_y(k: int) -> float:
    """Centre of link k along y [m]: girdle midpoint (between links 1 and 4) at y = 0."""
    mid = 0.5 * (C.SHOULDER_LINK + C.HIP_LINK)
    return (mid - k) * C.LINK_LENGTH


def standing_height(cfg: Config) -> float:
    """Height of the link centres when the limbs point straight down [m]."""
    return cfg.robot.limb_length + C.FOOT_RADIUS


def _servos_xml(joints, kp: float, kv: float, torque: float) -> str:
    """The PD position servos of `joints` (gains kp [N m/rad], kv [N m s/rad], |torque| <= torque
    [N m]) as MJCF actuator lines."""
    return "".join(
        f'\n    <position name="{n}_servo" joint="{n}" kp="{kp}" kv="{kv}" '
        f'forcelimited="true" forcerange="{-torque} {torque}" ctrllimited="false"/>'
        for n in joints
    )


def mjcf(cfg: Config) -> str:
    """MJCF text of the robot and the floor for configuration `cfg`."""
    r, s = cfg.robot, cfg.sim
    L, hw, hh = C.LINK_LENGTH, C.LINK_HALF_WIDTH, C.LINK_HALF_HEIGHT
    z0 = standing_height(cfg)
    integrator = {"implicitfast": "implicitfast", "euler": "Euler"}[s.integrator]
    solver = {"newton": "Newton", "cg": "CG"}[s.solver]

    def limb_xml(i: int) -> str:
        name, side = C.LIMB_NAMES[i], C.LIMB_SIDE[i]
        ll = r.limb_length
        return f"""
        <body name="{name}" pos="{side * (hw + C.LIMB_OFFSET):.4f} 0 0">
          <joint name="{name}_joint" type="hinge" axis="-1 0 0" limited="false" armature="{r.limb_armature}"
                 damping="{r.joint_damping}"/>
          <geom name="{name}_leg" type="capsule" fromto="0 0 0 0 0 {-ll:.4f}" size="{C.LIMB_RADIUS}"
                mass="{0.6 * r.limb_mass:.5f}" contype="0" conaffinity="0" rgba="0.9 0.6 0.2 1"/>
          <geom name="{name}_foot" type="sphere" pos="0 0 {-ll:.4f}" size="{C.FOOT_RADIUS}"
                mass="{0.4 * r.limb_mass:.5f}" class="contact"/>
        </body>"""

    def link_xml(k: int) -> str:
        limbs = "".join(limb_xml(i) for i in range(C.N_LIMBS) if C.LIMB_PARENT[i] == k)
        head = ""
        if k == 0:
            head = """
      <freejoint name="root"/>"""
        else:
            head = f"""
      <joint name="{C.BODY_JOINT_NAMES[k - 1]}" type="hinge" axis="0 0 -1" pos="0 {0.5 * L:.5f} 0"
             range="-1.6 1.6"/>"""
        box_mass = r.link_mass * 0.8
        inner = link_xml(k + 1) if k + 1 < C.N_LINKS else ""
        pos = f"0 {_link_y(0):.5f} {z0:.5f}" if k == 0 else f"0 {-L:.5f} 0"
        return f"""
    <body name="{C.LINK_NAMES[k]}" pos="{pos}">{head}
      <geom name="{C.LINK_NAMES[k]}_box" type="box" size="{hw} {0.5 * L - 0.006:.5f} {hh}"
            mass="{box_mass:.5f}" contype="0" conaffinity="0" rgba="0.25 0.45 0.3 1"/>
      <geom name="{C.BELLY_GEOM_NAMES[k]}" type="capsule" size="{hh} {hw - hh:.4f}" zaxis="1 0 0"
            mass="{0.2 * r.link_mass:.5f}" class="contact"/>{limbs}{inner}
    </body>"""

    act_body = _servos_xml(C.BODY_JOINT_NAMES, r.body_kp, r.body_kv, r.body_torque)
    act_limb = _servos_xml(C.LIMB_JOINT_NAMES, r.limb_kp, r.limb_kv, r.limb_torque)

    return f"""<mujoco model="salamander">
  <compiler angle="radian" autolimits="true"/>
  <size nuserdata="{C.MUD_STATE_SIZE}"/>
  <option timestep="{s.sim_dt}" integrator="{integrator}" solver="{solver}"
          iterations="{s.iterations}" ls_iterations="{s.ls_iterations}" cone="{s.cone}">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <joint armature="{r.armature}" damping="{r.joint_damping}"/>
    <default class="contact">
      <geom contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001"
            solref="{-cfg.terrain.contact_stiffness} {-cfg.terrain.contact_damping}"
            solimp="0.9 {C.SOLIMP_DMAX} 0.001" rgba="0.2 0.2 0.2 1"/>
    </default>
  </default>
  <visual><global offwidth="960" offheight="540"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.5 0.4" rgb2="0.5 0.45 0.35"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0"/>
  </asset>
  <worldbody>
    <light pos="0 2 4" dir="0 0 -1" directional="true"/>
    <geom name="{C.FLOOR_GEOM_NAME}" type="plane" size="0 0 0.05" material="grid"
          contype="1" conaffinity="0" condim="3" priority="0"/>
    <camera name="side" pos="3.5 2.0 1.6" xyaxes="0 1 0 -0.4 0 0.9" mode="fixed"/>{link_xml(0)}
  </worldbody>
  <actuator>{act_body}{act_limb}
  </actuator>
</mujoco>
"""


def build_model(cfg: Config) -> mujoco.MjModel:
    """Compile the robot MJCF for `cfg` into a C `mujoco.MjModel`."""
    return mujoco.MjModel.from_xml_string(mjcf(cfg))


class Indices:
    """Static index tables (numpy) into an MjModel built by `build_model`."""

    def __init__(self, m: mujoco.MjModel):
        name = lambda t, n: mujoco.mj_name2id(m, t, n)  # noqa: E731
        G, B, J = mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT
        self.belly_geoms = np.array([name(G, n) for n in C.BELLY_GEOM_NAMES])
        self.foot_geoms = np.array([name(G, n) for n in C.FOOT_GEOM_NAMES])
        self.contact_geoms = np.concatenate([self.belly_geoms, self.foot_geoms])
        self.link_bodies = np.array([name(B, n) for n in C.LINK_NAMES])
        self.limb_bodies = np.array([name(B, n) for n in C.LIMB_NAMES])
        self.contact_bodies = m.geom_bodyid[self.contact_geoms]
        self.body_qpos = np.array([m.jnt_qposadr[name(J, n)] for n in C.BODY_JOINT_NAMES])
        self.limb_qpos = np.array([m.jnt_qposadr[name(J, n)] for n in C.LIMB_JOINT_NAMES])
        self.joint_qpos = np.concatenate([self.body_qpos, self.limb_qpos])
        self.joint_dof = np.array([m.jnt_dofadr[name(J, n)] for n in C.BODY_JOINT_NAMES + C.LIMB_JOINT_NAMES])
        self.limb_dof = np.array([m.jnt_dofadr[name(J, n)] for n in C.LIMB_JOINT_NAMES])
        self.girdle_bodies = self.link_bodies[[C.SHOULDER_LINK, C.HIP_LINK]]
        self.root_body = int(self.link_bodies[0])
        self.root_qpos = int(m.jnt_qposadr[name(J, "root")])  # the free joint: x y z, then a quaternion
        self.robot_geoms = np.flatnonzero(m.geom_bodyid > 0)  # all but the world's (the floor)
        # The mud acts at the belly and foot geoms; point_chain[i, j] = 1 where dof j moves the
        # body of mud point i (the dofs of the body and its ancestors), for its Jacobian.
        mud_bodies = np.concatenate([self.link_bodies, self.limb_bodies])
        self.point_chain = np.zeros((len(mud_bodies), m.nv), np.float32)
        for i, b in enumerate(mud_bodies):
            while b > 0:
                self.point_chain[i, m.dof_bodyid == b] = 1.0
                b = m.body_parentid[b]
        for arr in (self.belly_geoms, self.foot_geoms, self.link_bodies, self.limb_bodies):
            if (arr < 0).any():
                raise RuntimeError("robot MJCF lacks an expected name (constants.py and robot.py disagree)")
