"""The same Franka Panda, table height and pick-and-place script in MuJoCo.

The arm is ``pybullet_data/franka_panda/panda.urdf`` compiled by MuJoCo's URDF importer
(collision meshes, the finger mimic joint becomes an equality constraint, static links
kept so that ``panda_grasptarget`` carries the grasp site), attached to the scene of
``tsjax.render.mujoco.scene_xml(scene, table_z=...)`` with ``mujoco.MjSpec``. Joint
position actuators (gravity compensated links), a force-limited position actuator on the
fingers (each pad squeezes with ``ArmConfig.grip_force``, as PyBullet's finger motors do;
20 N here, ``default_config``), elliptic friction cones with noslip iterations for
grasping by friction. IK is damped least squares on ``mj_jacSite`` (``ik.dls_ik``) in a
kinematic copy of the data.
"""

from __future__ import annotations

import functools
import os
import tempfile
import time

import mujoco
import numpy as np
import pybullet_data

from tsjax.robot import ik, motion
from tsjax.robot.config import ArmConfig
from tsjax.robot.ik import HOME_Q
from tsjax.robot.pybullet_arm import hand_quat
from tsjax.robot.types import ExecutionReport, PlacePlan, PlanError
from tsjax.world.scene import Scene

ARM_KP = (3000.0, 3000.0, 3000.0, 3000.0, 1500.0, 1500.0, 1500.0)
ARM_FORCE = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1  # robot geoms touch objects and table, not itself
PAD_HALF = (0.0085, 0.002, 0.011)  # fingertip pad boxes, half extents in the finger frame
PAD_SOLREF = (0.004, 1.0)  # stiffer than the default 0.02: light objects, a firm squeeze
HAND_BODY = "panda/panda_hand"  # the fingers' parent: suction welds objects to it
FINGER_KP, FINGER_KV = 2000.0, 50.0  # the fingers' position servo (N/m, N s/m)
FINGER_OPEN_FORCE = 20.0  # N, at most, opening (as the URDF's effort limit): opening with
#                           80 N, a pad beside a pitcher's handle pressed its wall with 37 N


def default_config() -> ArmConfig:
  """MuJoCo's arm config: a 2 ms step, and moves that end only once every joint is within
  0.0003 rad of its target. MuJoCo's position servos approach it more slowly than
  PyBullet's motors: at the shared 0.003 rad the hand stopped 1-3.6 mm off the pre-grasp
  point (PyBullet: 0.02-0.5 mm), while a 7.5 cm glass leaves 2-3 mm each side of the open
  fingers, and fingers landed on cup and glass rims (60 random moves, seed 0: 51 went as
  planned; with this tolerance 0.15-0.4 mm and 54, for 36 % more simulated steps).

  The pads squeeze with 20 N each, not PyBullet's 40: MuJoCo's soft contacts let 40 N
  pads sink 1-2 mm into a handle where its bars meet (contact forces of kN), and the
  object came up with the opened fingers (handled kit objects alone, 48 moves: 41 placed
  as planned at 40 N, 4 of them toppled; 43 at 20 N; 30 at the 10 N the URDF's effort
  limit had left)."""
  return ArmConfig(time_step=0.002, settle_tolerance=0.0003, settle_steps=500,
                   grip_force=20.0)


@functools.lru_cache(maxsize=1)
def _urdf_path() -> str:
  """panda.urdf with absolute mesh paths and MuJoCo compiler options, in a temp dir."""
  root = os.path.join(pybullet_data.getDataPath(), "franka_panda")
  with open(os.path.join(root, "panda.urdf")) as f:
    text = f.read()
  text = text.replace("package://", root + "/")
  head = text.index(">", text.index("<robot")) + 1
  text = (text[:head] + '<mujoco><compiler discardvisual="true" strippath="false" '
          'fusestatic="false" balanceinertia="true"/></mujoco>' + text[head:])
  out = os.path.join(tempfile.mkdtemp(prefix="tsjax_panda_"), "panda.urdf")
  with open(out + ".tmp", "w") as f:
    f.write(text)
  os.replace(out + ".tmp", out)
  return out


def build_spec(scene: Scene, cfg: ArmConfig) -> mujoco.MjSpec:
  """The scene's MJCF with the Panda attached at its base and its actuators added."""
  from tsjax.render.mujoco import scene_xml
  spec = mujoco.MjSpec.from_string(scene_xml(scene, table_z=cfg.table_z))
  spec.option.timestep = cfg.time_step
  spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
  spec.option.impratio = 10.0
  spec.option.noslip_iterations = 3
  robot = mujoco.MjSpec.from_file(_urdf_path())
  for body in robot.bodies:
    body.gravcomp = 1.0
  for geom in robot.geoms:
    geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
    geom.friction = [1.0, 0.02, 0.001]
    geom.condim = 4
  for joint in robot.joints:
    joint.armature = 0.1
    joint.damping = [5.0 if joint.name.startswith("panda_joint") else 2.0, 0.0, 0.0]
    if joint.name.startswith("panda_finger_joint"):
      # The URDF's effort limit (20 N) caps what an actuator may apply at the joint: the
      # pads squeezed with about 10 N each. The servo's own force range limits it instead.
      joint.actfrcrange = [-2.0 * cfg.grip_force, 2.0 * cfg.grip_force]
  # Box pads on the inner fingertips (the convex hull of finger.obj slants and rounds
  # there), protruding 0.5 mm so that thin objects are squeezed by flat vertical faces.
  for name, side in (("panda_leftfinger", 1.0), ("panda_rightfinger", -1.0)):
    robot.body(name).add_geom(
        name=f"{name}_pad", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(PAD_HALF),
        pos=[0.0, side * (PAD_HALF[1] - 0.0005), 0.054 - PAD_HALF[2]],
        contype=ROBOT_CONTYPE, conaffinity=ROBOT_CONAFFINITY, friction=[1.2, 0.02, 0.001],
        condim=6, priority=1, solref=list(PAD_SOLREF), solimp=[0.95, 0.99, 0.001, 0.5, 2.0],
        rgba=[0.2, 0.2, 0.2, 1.0])
  robot.body("panda_grasptarget").add_site(name="grasp", size=[0.005, 0, 0])
  frame = spec.worldbody.add_frame(pos=[cfg.base_x, cfg.base_y, cfg.table_z])
  frame.attach_body(robot.body("panda_link0"), "panda/", "")
  # Suction: one weld per object from the hand, off until ``_Sim.attach`` sets its pose.
  for i in range(len(scene.objects)):
    spec.add_equality(name=f"suction{i}", type=mujoco.mjtEq.mjEQ_WELD,
                      objtype=mujoco.mjtObj.mjOBJ_BODY, name1=HAND_BODY, name2=f"obj{i}",
                      active=False, solref=[0.01, 1.0])
  for k in range(7):
    act = spec.add_actuator(name=f"a{k}", target=f"panda/panda_joint{k + 1}",
                            trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=ARM_KP[k], kv=2.0 * np.sqrt(ARM_KP[k] * 0.1))
    act.forcelimited, act.forcerange = True, [-ARM_FORCE[k], ARM_FORCE[k]]
  act = spec.add_actuator(name="fingers", target="panda/panda_finger_joint1",
                          trntype=mujoco.mjtTrn.mjTRN_JOINT)
  act.set_to_position(kp=FINGER_KP, kv=FINGER_KV)
  # The servo drives the left finger; the mimic constraint pushes the right one, so the
  # pads share its force: twice grip_force squeezes with grip_force a pad (PyBullet's two
  # finger motors have grip_force each).
  act.forcelimited, act.forcerange = True, [-2.0 * cfg.grip_force, FINGER_OPEN_FORCE]
  return spec


def finger_target(width: float, force: float) -> float:
  """The finger servo's set point for an opening ``width``: half of it; closed (``width``
  0) far enough beyond shut that the servo saturates, so that each pad squeezes what it
  holds with ``force`` whatever its width, as PyBullet's finger motors do (a set point of
  0 pressed a 13 mm handle with ``FINGER_KP`` times the finger's 6.5 mm from shut)."""
  return width / 2.0 if width > 0.0 else -2.0 * force / FINGER_KP


class _Sim:
  """The ``motion.ArmSim`` of one compiled MuJoCo model of a scene."""

  def __init__(self, scene: Scene, cfg: ArmConfig):
    self.cfg = cfg
    self.model = build_spec(scene, cfg).compile()
    m = self.model
    self.data = mujoco.MjData(m)
    self.kin = mujoco.MjData(m)
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"panda/panda_joint{k + 1}")
           for k in range(7)]
    self.qadr = np.array([m.jnt_qposadr[j] for j in jid])
    self.dadr = np.array([m.jnt_dofadr[j] for j in jid])
    self.lower = np.array([m.jnt_range[j][0] for j in jid])
    self.upper = np.array([m.jnt_range[j][1] for j in jid])
    fid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"panda/panda_finger_joint{k}")
           for k in (1, 2)]
    self.fadr = np.array([m.jnt_qposadr[j] for j in fid])
    self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "panda/grasp")
    self.bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"obj{i}")
                   for i in range(len(scene.objects))]
    self.welds = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"suction{i}")
                  for i in range(len(scene.objects))]
    self.hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, HAND_BODY)
    self.fingers = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"panda/panda_{k}finger")
                    for k in ("left", "right")]
    self.held: int | None = None
    self.steps = 0
    d = self.data
    d.qpos[self.qadr] = HOME_Q
    d.qpos[self.fadr] = 0.04
    d.ctrl[:7] = HOME_Q
    d.ctrl[7] = 0.04
    mujoco.mj_forward(m, d)

  def step(self, n: int):
    mujoco.mj_step(self.model, self.data, nstep=n)
    self.steps += n

  def object_pose(self, i: int):
    d = self.data
    pos = d.xpos[self.bodies[i]].copy()
    w, x, y, z = d.xquat[self.bodies[i]]
    pos[2] -= self.cfg.table_z
    return pos, (float(x), float(y), float(z), float(w))

  def read_scene(self, scene: Scene) -> Scene:
    return motion.read_scene(scene, self.object_pose)

  # ---------------------------------------------------------------- ArmSim
  def _fk_jac(self, q):
    m, d = self.model, self.kin
    d.qpos[self.qadr] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, self.site)
    return (d.site_xpos[self.site].copy(), d.site_xmat[self.site].reshape(3, 3).copy(),
            np.vstack([jp[:, self.dadr], jr[:, self.dadr]]))

  def ik(self, pos, yaw_deg, seed):
    cfg = self.cfg
    target = np.array([pos[0], pos[1], pos[2] + cfg.table_z], float)
    x, y, z, w = hand_quat(yaw_deg)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.array([w, x, y, z]))
    q, ep, er = ik.dls_ik(self._fk_jac, seed, target, rot.reshape(3, 3), self.lower,
                              self.upper)
    if ep > cfg.ik_position_tolerance or np.degrees(er) > cfg.ik_angle_tolerance:
      return None
    return q

  def joints(self) -> np.ndarray:
    return self.data.qpos[self.qadr].copy()

  def track(self, targets, steps_each, finger_width, finger_force):
    d = self.data
    d.ctrl[7] = finger_target(finger_width, finger_force)
    for q in targets:
      d.ctrl[:7] = q
      self.step(steps_each)
    for _ in range(self.cfg.settle_steps // 10):
      if np.max(np.abs(self.joints() - d.ctrl[:7])) < self.cfg.settle_tolerance:
        break
      self.step(10)

  def grip(self, width, force, seconds):
    self.data.ctrl[7] = finger_target(width, force)
    self.step(int(round(seconds / self.cfg.time_step)))

  def finger_gap(self) -> float:
    return float(np.sum(self.data.qpos[self.fadr]))

  def object_position(self, index):
    return self.object_pose(index)[0]

  def attach(self, index, reach, force):
    """Switch on object ``index``'s weld to the hand, in their current relative pose, if
    a fingertip geom is within ``reach`` of one of its geoms. ``force`` is not enforced
    by the weld (MuJoCo has no breaking force); the script's hold checks still apply."""
    m, d = self.model, self.data
    body = self.bodies[index]
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body]
    tips = [g for g in range(m.ngeom) if m.geom_bodyid[g] in self.fingers]
    near = any(mujoco.mj_geomDistance(m, d, a, b, reach, None) < reach
               for a in tips for b in geoms)
    if not near:
      return False
    # relpose: body2's (the object's) pose in body1's (the hand's) frame.
    inv_pos, inv_quat = np.zeros(3), np.zeros(4)
    mujoco.mju_negPose(inv_pos, inv_quat, d.xpos[self.hand], d.xquat[self.hand])
    rel_pos, rel_quat = np.zeros(3), np.zeros(4)
    mujoco.mju_mulPose(rel_pos, rel_quat, inv_pos, inv_quat, d.xpos[body], d.xquat[body])
    e = self.welds[index]
    m.eq_data[e, :3] = 0.0  # anchor at the object's origin
    m.eq_data[e, 3:6], m.eq_data[e, 6:10] = rel_pos, rel_quat
    m.eq_data[e, 10] = 1.0  # torquescale
    d.eq_active[e] = 1
    self.held = e
    return True

  def detach(self):
    if self.held is not None:
      self.data.eq_active[self.held] = 0
      self.held = None

  def grasp_point(self):
    p = self.data.site_xpos[self.site].copy()
    p[2] -= self.cfg.table_z
    return p


class MujocoArm:
  """``Executor`` with the physical Franka Panda in MuJoCo. A model is compiled for each
  scene (objects come from ``scene_xml``)."""

  def __init__(self, config: ArmConfig | None = None, settle_seconds: float = 0.1):
    self.config = config if config is not None else default_config()
    self.settle_seconds = settle_seconds

  def settle(self, scene: Scene, seconds: float = 0.5) -> Scene:
    """Let ``scene``'s objects come to rest on the table (arm at home); their poses."""
    sim = _Sim(scene, self.config)
    sim.step(int(round(seconds / self.config.time_step)))
    return sim.read_scene(scene)

  def execute(self, scene: Scene, plan: PlacePlan) -> tuple[Scene, ExecutionReport]:
    """Pick object ``plan.obj`` and place it as planned, with physics; every object's pose
    is read back from the simulation."""
    if not 0 <= plan.obj < len(scene.objects):
      raise PlanError(f"execute: object {plan.obj} is not in a scene of "
                      f"{len(scene.objects)} objects")
    t0 = time.perf_counter()
    sim = _Sim(scene, self.config)
    return motion.execute_with(sim, scene, plan, self.config, self.settle_seconds, t0)

  def close(self):
    pass

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()
