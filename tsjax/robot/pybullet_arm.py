"""A Franka Panda (``pybullet_data/franka_panda/panda.urdf``) on ``table/table.urdf``
executing pick-and-place plans in PyBullet, with physics throughout.

World frame: the table's top is at z = ``ArmConfig.table_z`` (0.626) and the workspace's
table frame (``tsjax.camera``) is centred on it, so world = table + (0, 0, table_z).
The Panda stands on the table in front of the workspace (x = ``base_x`` = -0.46), facing
+x; its fingers are coupled by a gear constraint (the URDF's mimic joint). Objects are the
bodies of ``tsjax.render.pybullet.build_body``. Inverse kinematics runs on a kinematic copy
of the arm in a second client (``calculateInverseKinematics`` iterated to convergence, a
limit-aware damped least squares on ``calculateJacobian`` where that fails), so the
simulated arm is only ever moved by its joint position motors (force-limited, as are the
fingers).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pybullet as pb
import pybullet_data

from tsjax.geometry import matrix_to_quat
from tsjax.robot import ik, motion
from tsjax.robot.config import ArmConfig
from tsjax.robot.ik import HOME_Q
from tsjax.robot.types import ExecutionReport, PlacePlan, PlanError
from tsjax.world.scene import PlacedObject, Scene

ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
HAND_LINK = 8  # panda_hand, the fingers' parent: suction attaches objects to it
GRASP_LINK = 11  # panda_grasptarget: 0.105 m below the hand, 7 mm above the fingertips
ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


def hand_quat(yaw_deg: float) -> tuple[float, float, float, float]:
  """Hand pointing down (its z axis = world -z), fingers closing along the table direction
  at yaw_deg (the hand's y axis, along which the finger joints slide)."""
  t = math.radians(yaw_deg)
  c, s = math.cos(t), math.sin(t)
  # Columns: hand x = y_hand cross z_hand, hand y = (c, s, 0), hand z = (0, 0, -1).
  m = np.array([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]])
  return matrix_to_quat(m)


def _angle_between(q1, q2) -> float:
  d = abs(sum(a * b for a, b in zip(q1, q2)))
  return math.degrees(2.0 * math.acos(min(1.0, d)))


def _build_body_fallback(client: int, placed: PlacedObject, table_z: float) -> int:
  """A compound rigid body from an instance's box/cylinder/sphere/capsule parts, used when
  ``tsjax.render.pybullet.build_body`` is not available."""
  kinds = {"box": pb.GEOM_BOX, "cylinder": pb.GEOM_CYLINDER, "sphere": pb.GEOM_SPHERE,
           "capsule": pb.GEOM_CAPSULE}
  types, radii, halves, lengths, poss, orns = [], [], [], [], [], []
  for part in placed.instance.parts:
    if part.kind not in kinds:
      raise PlanError(f"fallback body builder: part kind {part.kind!r} is not supported")
    types.append(kinds[part.kind])
    s = tuple(part.size) + (0.0,) * 3
    radii.append(s[0])
    halves.append(s[:3] if part.kind == "box" else (0.0, 0.0, 0.0))
    lengths.append(2.0 * s[1] if part.kind in ("cylinder", "capsule") else 0.0)
    poss.append(part.pos)
    orns.append(part.quat)
  col = pb.createCollisionShapeArray(types, radii=radii, halfExtents=halves, lengths=lengths,
                                     collisionFramePositions=poss,
                                     collisionFrameOrientations=orns, physicsClientId=client)
  quat = placed.quat if placed.quat is not None else pb.getQuaternionFromEuler(
      (0.0, 0.0, math.radians(placed.yaw)))
  body = pb.createMultiBody(baseMass=placed.instance.mass, baseCollisionShapeIndex=col,
                            basePosition=(placed.x, placed.y, table_z + placed.z),
                            baseOrientation=quat,
                            baseInertialFramePosition=(0.0, 0.0, placed.instance.height / 2),
                            physicsClientId=client)
  pb.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=client)
  return body


def _build_body(client: int, placed: PlacedObject, table_z: float) -> int:
  try:
    from tsjax.render.pybullet import build_body
  except ImportError:
    return _build_body_fallback(client, placed, table_z)
  return build_body(client, placed, table_z=table_z)


def _forget_shapes(client: int) -> None:
  """``build_body`` caches shapes per client id, and ids are reused after a disconnect."""
  try:
    from tsjax.render.pybullet import forget_client
  except ImportError:
    return
  forget_client(client)


class _Sim:
  """The ``motion.ArmSim`` of one PyBullet world (the arm, the table, the objects)."""

  def __init__(self, cfg: ArmConfig):
    self.cfg = cfg
    self.client = pb.connect(pb.DIRECT)
    self.ik_client = pb.connect(pb.DIRECT)
    _forget_shapes(self.client)
    path = pybullet_data.getDataPath()
    c = self.client
    pb.setAdditionalSearchPath(path, physicsClientId=c)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setPhysicsEngineParameter(fixedTimeStep=cfg.time_step, numSolverIterations=80,
                                 physicsClientId=c)
    # table.urdf's collision box top is at 0.625; lift it so that it is at table_z.
    self.table = pb.loadURDF(f"{path}/table/table.urdf", (0, 0, cfg.table_z - 0.625),
                             useFixedBase=True, physicsClientId=c)
    base = (cfg.base_x, cfg.base_y, cfg.table_z)
    flags = pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_SELF_COLLISION_EXCLUDE_ALL_PARENTS
    self.robot = pb.loadURDF(f"{path}/franka_panda/panda.urdf", base, useFixedBase=True,
                             flags=flags, physicsClientId=c)
    self.ik_robot = pb.loadURDF(f"{path}/franka_panda/panda.urdf", base, useFixedBase=True,
                                physicsClientId=self.ik_client)
    info = [pb.getJointInfo(self.robot, j, physicsClientId=c) for j in ARM_JOINTS]
    self.lower = np.array([i[8] for i in info])
    self.upper = np.array([i[9] for i in info])
    for f in FINGER_JOINTS:
      pb.changeDynamics(self.robot, f, lateralFriction=1.0, physicsClientId=c)
    # The URDF's mimic joint as a gear constraint: the fingers move symmetrically, so a
    # squeezed object cannot slide sideways with both fingers at their force limit.
    gear = pb.createConstraint(self.robot, FINGER_JOINTS[0], self.robot, FINGER_JOINTS[1],
                               pb.JOINT_GEAR, (1, 0, 0), (0, 0, 0), (0, 0, 0),
                               physicsClientId=c)
    pb.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=100, physicsClientId=c)
    self.bodies: list[int] = []
    self.steps = 0
    self._target = HOME_Q.copy()
    self._suction: int | None = None  # the constraint holding an object by suction
    self.reset_arm()

  # ---------------------------------------------------------------- scene
  def reset_arm(self):
    c = self.client
    self.detach()
    for j, q in zip(ARM_JOINTS, HOME_Q):
      pb.resetJointState(self.robot, j, q, physicsClientId=c)
    for f in FINGER_JOINTS:
      pb.resetJointState(self.robot, f, 0.04, physicsClientId=c)
    self._target = HOME_Q.copy()
    self._fingers = (0.04, self.cfg.grip_force)
    self._command()

  def load(self, scene: Scene):
    for b in self.bodies:
      pb.removeBody(b, physicsClientId=self.client)
    self.bodies = [_build_body(self.client, o, self.cfg.table_z) for o in scene.objects]

  def object_pose(self, i: int):
    """Body-frame (not inertial-frame) pose of object i in the table frame."""
    c = self.client
    pos, orn = pb.getBasePositionAndOrientation(self.bodies[i], physicsClientId=c)
    dyn = pb.getDynamicsInfo(self.bodies[i], -1, physicsClientId=c)
    inv_pos, inv_orn = pb.invertTransform(dyn[3], dyn[4])
    pos, orn = pb.multiplyTransforms(pos, orn, inv_pos, inv_orn)
    return np.array([pos[0], pos[1], pos[2] - self.cfg.table_z]), tuple(orn)

  def read_scene(self, scene: Scene) -> Scene:
    return motion.read_scene(scene, self.object_pose)

  # ---------------------------------------------------------------- ArmSim
  def _fk(self, q):
    for j, v in zip(ARM_JOINTS, q):
      pb.resetJointState(self.ik_robot, j, v, physicsClientId=self.ik_client)
    s = pb.getLinkState(self.ik_robot, GRASP_LINK, computeForwardKinematics=True,
                        physicsClientId=self.ik_client)
    return np.array(s[4]), s[5]

  def _hand_yaw_at(self, q) -> float:
    _, orn = self._fk(q)
    m = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return math.degrees(math.atan2(m[1, 1], m[0, 1]))

  def ik(self, pos, yaw_deg, seed):
    """PyBullet's ``calculateInverseKinematics`` (damped least squares from the seed,
    iterated to convergence); where that fails or leaves the joint limits, a limit-aware
    damped least squares on PyBullet's ``calculateJacobian`` (``ik.dls_ik``)."""
    target = (float(pos[0]), float(pos[1]), float(pos[2]) + self.cfg.table_z)
    orn = hand_quat(yaw_deg)
    seed = np.asarray(seed, float)
    q = self._solve(target, orn, seed)
    if q is None:
      rot = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
      q, ep, er = ik.dls_ik(self._fk_jac, seed, np.array(target), rot, self.lower,
                                self.upper)
      if (ep > self.cfg.ik_position_tolerance
          or math.degrees(er) > self.cfg.ik_angle_tolerance):
        return None
    return q

  def _fk_jac(self, q):
    """Grasp-point position, rotation [3, 3] and Jacobian [6, 7] (world frame) at q."""
    c = self.ik_client
    for j, v in zip(ARM_JOINTS, q):
      pb.resetJointState(self.ik_robot, j, v, physicsClientId=c)
    st = pb.getLinkState(self.ik_robot, GRASP_LINK, computeForwardKinematics=True,
                         physicsClientId=c)
    full = list(q) + [0.04, 0.04]
    lin, ang = pb.calculateJacobian(self.ik_robot, GRASP_LINK, st[2], full, [0.0] * 9,
                                    [0.0] * 9, physicsClientId=c)
    rot = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
    return np.array(st[4]), rot, np.vstack([np.array(lin)[:, :7], np.array(ang)[:, :7]])

  def _solve(self, target, orn, q):
    kw = dict(maxNumIterations=100, residualThreshold=1e-6, jointDamping=[0.01] * 9,
              physicsClientId=self.ik_client)
    for _ in range(4):
      self._fk(q)
      sol = pb.calculateInverseKinematics(self.ik_robot, GRASP_LINK, target, orn, **kw)
      q = np.array(sol[:7])
      if np.any(q < self.lower - 1e-6) or np.any(q > self.upper + 1e-6):
        return None
      p, o = self._fk(q)
      err, ang = np.linalg.norm(p - target), _angle_between(o, orn)
      if err < 0.3e-3 and ang < 0.3:
        break
    if err > self.cfg.ik_position_tolerance or ang > self.cfg.ik_angle_tolerance:
      return None
    return q

  def _command(self):
    c = self.client
    pb.setJointMotorControlArray(self.robot, ARM_JOINTS, pb.POSITION_CONTROL,
                                 targetPositions=list(self._target), forces=ARM_FORCES,
                                 physicsClientId=c)
    w, f = self._fingers
    pb.setJointMotorControlArray(self.robot, FINGER_JOINTS, pb.POSITION_CONTROL,
                                 targetPositions=[w, w], forces=[f, f], physicsClientId=c)

  def step(self, n: int):
    for _ in range(n):
      pb.stepSimulation(physicsClientId=self.client)
    self.steps += n

  def joints(self) -> np.ndarray:
    st = pb.getJointStates(self.robot, ARM_JOINTS, physicsClientId=self.client)
    return np.array([s[0] for s in st])

  def track(self, targets, steps_each, finger_width, finger_force):
    self._fingers = (finger_width / 2.0, finger_force)
    for q in targets:
      self._target = np.asarray(q)
      self._command()
      self.step(steps_each)
    for _ in range(self.cfg.settle_steps // 10):
      if np.max(np.abs(self.joints() - self._target)) < self.cfg.settle_tolerance:
        break
      self.step(10)

  def grip(self, width, force, seconds):
    self._fingers = (width / 2.0, force)
    self._command()
    self.step(int(round(seconds / self.cfg.time_step)))

  def finger_gap(self) -> float:
    st = pb.getJointStates(self.robot, FINGER_JOINTS, physicsClientId=self.client)
    return float(st[0][0] + st[1][0])

  def object_position(self, index):
    return self.object_pose(index)[0]

  def attach(self, index, reach, force):
    """A fixed constraint from the hand to the object, in their current relative pose,
    if a fingertip is within ``reach`` of it; ``force`` caps what the cup holds."""
    c, body = self.client, self.bodies[index]
    near = any(pb.getClosestPoints(self.robot, body, reach, linkIndexA=f, physicsClientId=c)
               for f in FINGER_JOINTS)
    if not near:
      return False
    hand = pb.getLinkState(self.robot, HAND_LINK, physicsClientId=c)
    obj = pb.getBasePositionAndOrientation(body, physicsClientId=c)  # its inertial frame
    inv_pos, inv_orn = pb.invertTransform(hand[0], hand[1])  # the hand's inertial frame
    rel_pos, rel_orn = pb.multiplyTransforms(inv_pos, inv_orn, obj[0], obj[1])
    self._suction = pb.createConstraint(
        self.robot, HAND_LINK, body, -1, pb.JOINT_FIXED, (0, 0, 0), rel_pos, (0, 0, 0),
        rel_orn, (0, 0, 0, 1), physicsClientId=c)
    pb.changeConstraint(self._suction, maxForce=force, physicsClientId=c)
    return True

  def detach(self):
    if self._suction is not None:
      pb.removeConstraint(self._suction, physicsClientId=self.client)
      self._suction = None

  def grasp_point(self):
    s = pb.getLinkState(self.robot, GRASP_LINK, computeForwardKinematics=True,
                        physicsClientId=self.client)
    return np.array([s[4][0], s[4][1], s[4][2] - self.cfg.table_z])

  def close(self):
    if self.client is not None:
      _forget_shapes(self.client)
      pb.disconnect(self.client)
      pb.disconnect(self.ik_client)
      self.client = None


class PyBulletArm:
  """``Executor`` with a physical Franka Panda in PyBullet. Reuses one world across calls
  (the objects are rebuilt from each scene); call ``close()`` when done."""

  def __init__(self, config: ArmConfig = ArmConfig(), settle_seconds: float = 0.1):
    self.config = config
    self.settle_seconds = settle_seconds
    self._sim = _Sim(config)

  def execute(self, scene: Scene, plan: PlacePlan) -> tuple[Scene, ExecutionReport]:
    """Pick object ``plan.obj`` and place it as planned, with physics. The returned scene
    has every object's pose read back from the simulation (z and quat filled)."""
    if not 0 <= plan.obj < len(scene.objects):
      raise PlanError(f"execute: object {plan.obj} is not in a scene of "
                      f"{len(scene.objects)} objects")
    t0 = time.perf_counter()
    sim = self._sim
    sim.steps = 0
    sim.reset_arm()
    sim.load(scene)
    return motion.execute_with(sim, scene, plan, self.config, self.settle_seconds, t0)

  def settle(self, scene: Scene, seconds: float = 0.5) -> Scene:
    """Let ``scene``'s objects come to rest on the table (arm at home); their poses."""
    sim = self._sim
    sim.reset_arm()
    sim.load(scene)
    sim.step(int(round(seconds / self.config.time_step)))
    return sim.read_scene(scene)

  def close(self):
    self._sim.close()

  def __del__(self):
    try:
      self.close()
    except Exception:  # interpreter shutdown
      pass

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()
