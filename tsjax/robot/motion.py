"""The pick-and-place script shared by both simulated arms.

A simulator-specific arm (``PyBulletArm``, ``MujocoArm``) provides an ``ArmSim``: inverse
kinematics for a top-down hand pose, joint-target tracking under physics, the fingers, and
object and grasp-point positions. ``pick_and_place`` plans the whole joint path first
(``plan_path``: IK for every waypoint, each from the one before) and then drives it through

  home -> hover high above the object -> pre-grasp -> descend (hand pre-shaped) -> close
  -> lift -> carry while turning the wrist -> lower -> lower slowly until the object
  touches its support -> release -> back up -> retreat

(with a suction grasp the fingers stay closed, and "close" and "release" switch the cup
at their tips on and off: ``ArmSim.attach`` / ``detach``)

and says what went wrong, if anything. Positions are in the table frame of
``tsjax.camera`` (metres, z = 0 on the table); a hand yaw is the direction (degrees
from +x towards +y) of the axis the fingers close along, taken mod 360 because the wrist
angle differs between a yaw and the yaw + 180 that grasps the same way.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple, Protocol

import numpy as np

from tsjax.geometry import wrap_deg, yaw_from_quat
from tsjax.robot.hand import GRIPPER_MAX_OPENING
from tsjax.robot.types import ExecutionReport, PlacePlan, make_report

GRIPPER_OPEN = GRIPPER_MAX_OPENING
# The Panda of pybullet_data/franka_panda/panda.urdf: arm joint limits, and the home pose
# (hand 0.41 m above the table, 0.48 m in front of the base, pointing down, closing along y).
PANDA_LOWER = np.array([-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671])
PANDA_UPPER = np.array([2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671])
HOME_Q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, math.pi / 4])
HOME_YAW = -90.0  # hand yaw at HOME_Q, degrees
MIN_REACH, MAX_REACH = 0.1, 0.95  # bounds on a top-down grasp point's distance from the base


@dataclasses.dataclass(frozen=True)
class ArmConfig:
  table_z: float = 0.626  # world height of the table top (pybullet_data table.urdf)
  base_x: float = -0.46  # Panda base in the table frame: in front of the workspace, facing +x
  base_y: float = 0.0
  time_step: float = 1.0 / 240.0
  speed: float = 0.3  # Cartesian speed of the hand, m/s
  turn_speed: float = 90.0  # wrist turning speed, degrees/s
  waypoint: float = 0.01  # spacing of IK waypoints along a line, metres
  joint_speed: float = 1.5  # rad/s for joint-space moves
  pregrasp: float = 0.10  # approach and retreat distance above the grasp / place, metres
  grip_force: float = 40.0  # N per finger
  finger_margin: float = 0.012  # fingers open this much wider than the object on each side
  close_seconds: float = 0.5
  open_seconds: float = 0.3
  settle_tolerance: float = 0.003  # rad, joint error that ends a move
  settle_steps: int = 120  # at most this many extra steps to reach a segment's end
  lift_check: float = 0.02  # the object counts as lifted if it rose this much, metres
  hold_tolerance: float = 0.03  # carried object within this of where it was in the hand
  min_finger_gap: float = 0.002  # fingers closed tighter than this hold nothing
  collision_threshold: float = 0.01  # another object moved more than this: collision
  block_tolerance: float = 0.015  # grasp point this far from a reached waypoint: blocked
  ik_position_tolerance: float = 0.003
  ik_angle_tolerance: float = 3.0  # degrees
  ik_restarts: int = 4  # random IK seeds for the hover pose, after the structured ones
  # A plan with no feasible grasp (Grasp.strategy "none") still carries the centroid
  # grasp: try it anyway (objects a little wider than the opening sometimes hold), or not.
  attempt_without_grasp: bool = True
  # A suction cup at the closed fingertips (plans of Grasp.strategy "suction"): it holds
  # the object it touches (within suction_reach) by a rigid attachment of at most
  # suction_force newtons; False: such plans are not attempted (reported "no_grasp").
  suction: bool = True
  suction_force: float = 60.0
  suction_reach: float = 0.006
  # At the place the hand goes on down below the planned release height, at most
  # place_probe (and no further than the plan's hand_clearance, so that the fingers open
  # clear of the neighbours), place_step at a time at place_speed, until the object
  # touches its support: pushed up in the hand by contact_rise, or the hand held back
  # (down by less than half a step).
  place_probe: float = 0.03
  place_step: float = 0.002
  place_speed: float = 0.05
  contact_rise: float = 0.001


def orientation_error(rot: np.ndarray, target: np.ndarray) -> np.ndarray:
  """Small-angle rotation vector [3] that turns frame ``rot`` [3, 3] towards ``target``."""
  return 0.5 * sum(np.cross(rot[:, i], target[:, i]) for i in range(3))


def dls_ik(fk_jac, q0: np.ndarray, pos: np.ndarray, rot: np.ndarray, lower: np.ndarray,
           upper: np.ndarray, iters: int = 150, damping: float = 0.05, max_step: float = 0.2,
           tol_pos: float = 3e-4, tol_rot: float = 5e-3):
  """Damped least squares IK with joint limits (each step clipped into them).

  dq = J^T (J J^T + damping^2 I)^-1 [e_pos; e_rot], scaled to at most ``max_step`` rad.

  Args:
    fk_jac: q [7] -> (position [3], rotation [3, 3], Jacobian [6, 7] (linear; angular)).
    q0: [7] start; pos [3], rot [3, 3]: the target pose; lower, upper: [7] limits.

  Returns:
    (q [7], position error m, rotation error rad) of the last iterate.
  """
  q = np.clip(np.asarray(q0, float), lower, upper)
  for _ in range(iters):
    p, r, jac = fk_jac(q)
    e = np.concatenate([pos - p, orientation_error(r, rot)])
    ep, er = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
    if ep < tol_pos and er < tol_rot:
      break
    dq = jac.T @ np.linalg.solve(jac @ jac.T + damping ** 2 * np.eye(6), e)
    dq *= min(1.0, max_step / (np.max(np.abs(dq)) + 1e-12))
    q = np.clip(q + dq, lower, upper)
  return q, ep, er


def wrist_angle(xy, yaw_deg: float, cfg: ArmConfig) -> float:
  """The Panda's q7 (radians, wrapped to [-pi, pi)) for a top-down hand at table (x, y)
  with hand yaw yaw_deg, when the arm points at (x, y) with q3 = q5 = 0: hand yaw =
  HOME_YAW + q1 - (q7 - pi/4)."""
  q1 = math.atan2(xy[1] - cfg.base_y, xy[0] - cfg.base_x)
  q7 = math.pi / 4 + q1 - math.radians(yaw_deg - HOME_YAW)
  return (q7 + math.pi) % (2 * math.pi) - math.pi


def panda_seeds(pos, yaw_deg: float, cfg: ArmConfig, random: int = 4) -> list[np.ndarray]:
  """IK seeds for a top-down hand at a table-frame position and yaw: the arm turned towards
  the point (q1), elbow bent by several amounts (q4), the hand kept vertical
  (q6 = q2 - q4 with q3 = q5 = 0) and the wrist set for the yaw (hand yaw =
  HOME_YAW + q1 - (q7 - pi/4)); then a fixed sequence of random seeds."""
  q1 = math.atan2(pos[1] - cfg.base_y, pos[0] - cfg.base_x)
  q7 = wrist_angle(pos, yaw_deg, cfg)
  seeds = [HOME_Q.copy()]
  for q2, q4 in ((-0.3, -2.2), (0.3, -2.9), (0.1, -2.5), (0.2, -1.6), (0.6, -1.2),
                 (-0.6, -2.8)):
    seeds.append(np.clip([q1, q2, 0.0, q4, 0.0, q2 - q4, q7], PANDA_LOWER, PANDA_UPPER))
  rng = np.random.default_rng(0)
  seeds += list(rng.uniform(PANDA_LOWER, PANDA_UPPER, (random, 7)))
  return seeds


class ArmSim(Protocol):
  """What a simulated arm offers the script (table-frame positions, metres)."""

  steps: int  # physics steps taken since the scene was loaded

  def step(self, n: int) -> None: ...

  def read_scene(self, scene): ...

  def ik(self, pos, yaw_deg: float, seed: np.ndarray) -> np.ndarray | None:
    """Joint angles near ``seed`` that put the grasp point at pos, hand pointing down,
    closing along yaw_deg; None if not found."""

  def track(self, targets: list[np.ndarray], steps_each: int, finger_width: float,
            finger_force: float) -> None:
    """Command each joint target for steps_each physics steps, then settle on the last."""

  def grip(self, width: float, force: float, seconds: float) -> None: ...

  def finger_gap(self) -> float: ...

  def attach(self, index: int, reach: float, force: float) -> bool:
    """Suction on: hold object ``index`` rigidly to the hand (at most ``force`` N) if a
    fingertip is within ``reach`` of it; False (nothing held) otherwise."""

  def detach(self) -> None:
    """Suction off: let go of the held object, if any."""

  def object_position(self, index: int) -> np.ndarray: ...

  def grasp_point(self) -> np.ndarray: ...


class Outcome(NamedTuple):
  placed: bool  # the object was let go at (or on the way to) the place pose
  grasp_missed: bool = False
  dropped: bool = False
  ik_failed: bool = False
  blocked: bool = False  # the arm stopped short of a waypoint: it ran into something
  no_grasp: bool = False  # not attempted: no feasible grasp (strategy "none"), or suction
  # planned for an arm without the cup


class Segment(NamedTuple):
  """One move of the script: joint targets, each held for ``steps`` physics steps."""

  targets: list  # of [7] joint angles
  steps: int
  end: tuple  # (x, y, z) the grasp point should reach, table frame


def _line(sim: ArmSim, cfg: ArmConfig, q0: np.ndarray, p0, p1, yaw0: float,
          yaw1: float, spacing: float | None = None,
          speed: float | None = None) -> Segment | None:
  """IK waypoints along the straight line (p0, yaw0) -> (p1, yaw1), each solved from the
  one before, ``spacing`` apart (default ``cfg.waypoint``) at ``speed`` (default
  ``cfg.speed``); None if any fails."""
  p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
  dist = float(np.linalg.norm(p1 - p0))
  turn = abs(yaw1 - yaw0)
  n = max(1, int(math.ceil(max(dist / (spacing or cfg.waypoint), turn / 5.0))))
  seconds = max(dist / (speed or cfg.speed), turn / cfg.turn_speed)
  steps = max(1, int(round(seconds / cfg.time_step / n)))
  qs, q = [], q0
  for k in range(1, n + 1):
    a = k / n
    q = sim.ik(p0 + a * (p1 - p0), yaw0 + a * (yaw1 - yaw0), q)
    if q is None:
      return None
    qs.append(q)
  return Segment(qs, steps, tuple(p1))


def _joint_move(cfg: ArmConfig, q0: np.ndarray, q1: np.ndarray, end) -> Segment:
  n = max(1, int(math.ceil(np.max(np.abs(q1 - q0)) / (cfg.joint_speed * 0.02))))
  return Segment([q0 + (k / n) * (q1 - q0) for k in range(1, n + 1)],
                 max(1, int(round(0.02 / cfg.time_step))), tuple(end))


def key_poses(plan: PlacePlan, cfg: ArmConfig, yaw0: float, hover_z: float):
  """The script's waypoints (position, hand yaw) for a grasp yaw, in order: hover above
  the grasp, pre-grasp, grasp, lift, above the place (wrist turned), place, retreat."""
  g = plan.grasp
  tx, ty = plan.gripper_target
  yaw1 = yaw0 + plan.rotation_deg
  return [((g.x, g.y, hover_z), yaw0), ((g.x, g.y, g.z + cfg.pregrasp), yaw0),
          ((g.x, g.y, g.z), yaw0), ((g.x, g.y, plan.travel_z), yaw0),
          ((tx, ty, plan.travel_z), yaw1), ((tx, ty, plan.place_z), yaw1),
          ((tx, ty, plan.place_z + cfg.pregrasp), yaw1)]


def plan_path(sim: ArmSim, plan: PlacePlan, cfg: ArmConfig) -> list[Segment] | None:
  """Every move of the script, solved before anything moves: a joint-space move from home
  to the hover pose, then straight lines through the other key poses, and last the
  slow line from the place pose ``probe_depth`` further down (``lower_to_contact``; no
  waypoints if they are out of reach).

  Tries the grasp yaw (grasp.yaw_deg or + 180) nearest the home wrist angle first; the
  hover pose is solved from several seeds (``panda_seeds``), every later waypoint from the
  one before, so the arm never jumps between IK branches. None if no choice works.
  """
  g = plan.grasp
  hover_z = max(plan.travel_z, g.z + cfg.pregrasp)
  tx, ty = plan.gripper_target
  for x, y in ((g.x, g.y), (tx, ty)):
    if not MIN_REACH <= math.hypot(x - cfg.base_x, y - cfg.base_y) <= MAX_REACH:
      return None  # no IK branch gets there: don't search
  # Each candidate written as the angle nearest the home yaw, so the wrist turns the short
  # way; ordered by the wrist angle (q7) they need at the grasp and at the place.
  cands = [HOME_YAW + float(wrap_deg(c - HOME_YAW)) for c in (g.yaw_deg, g.yaw_deg + 180.0)]
  cost = [max(abs(wrist_angle((g.x, g.y), c, cfg)),
              abs(wrist_angle((tx, ty), c + plan.rotation_deg, cfg))) for c in cands]
  for i in np.argsort(cost):
    poses = key_poses(plan, cfg, cands[i], hover_z)
    tried = []
    for seed in panda_seeds(poses[0][0], poses[0][1], cfg, cfg.ik_restarts):
      q = sim.ik(*poses[0], seed)
      if q is None or any(np.max(np.abs(q - t)) < 0.05 for t in tried):
        continue  # unreachable, or a branch that already failed
      tried.append(q)
      path = [_joint_move(cfg, HOME_Q, q, poses[0][0])]
      for (p0, y0), (p1, y1) in zip(poses[:-1], poses[1:]):
        seg = _line(sim, cfg, path[-1].targets[-1], p0, p1, y0, y1)
        if seg is None:
          break
        path.append(seg)
      else:
        (px, py, pz), yaw = poses[5]
        probe = _line(sim, cfg, path[5].targets[-1], (px, py, pz),
                      (px, py, pz - probe_depth(plan, cfg)), yaw, yaw, cfg.place_step,
                      cfg.place_speed)
        # Out of reach below the place pose: release there.
        return path + [probe or Segment([], 1, (px, py, pz))]
  return None


def probe_depth(plan: PlacePlan, cfg: ArmConfig) -> float:
  """How far below ``plan.place_z`` the hand may go looking for the support: at most
  ``place_probe``, and no further than ``plan.hand_clearance`` (the slack the place check
  measured at ``place_z`` beyond its palm and finger clearances; NaN: not measured)."""
  if math.isnan(plan.hand_clearance):
    return cfg.place_probe
  return min(cfg.place_probe, max(0.0, plan.hand_clearance))


def lower_to_contact(sim: ArmSim, probe: Segment, obj: int, cfg: ArmConfig) -> list:
  """Lower the held object waypoint by waypoint along ``probe`` (``place_step`` apart)
  until it touches its support: pushed up in the hand (its height above the grasp point
  risen by ``contact_rise``), or the hand held back (down by less than half a step).
  Returns the waypoints driven to, in order."""
  def rise():
    return float(sim.object_position(obj)[2] - sim.grasp_point()[2])

  if not probe.targets:
    return []
  step = float(np.linalg.norm(np.subtract(probe.end, sim.grasp_point()))) / len(probe.targets)
  base, z, done = rise(), float(sim.grasp_point()[2]), []
  for q in probe.targets:
    sim.track([q], probe.steps, 0.0, cfg.grip_force)
    done.append(q)
    z, z_before = float(sim.grasp_point()[2]), z
    if rise() - base > cfg.contact_rise or z_before - z < 0.5 * step:
      break
  return done


def execute_with(sim: ArmSim, scene, plan: PlacePlan, cfg: ArmConfig, settle_seconds: float,
                 t0: float):
  """What both arms do with a loaded scene: let it settle, read it, ``pick_and_place``,
  settle again, read it back and report (``types.make_report``; ``t0`` is the
  ``time.perf_counter()`` the execution started at). Returns (scene after, report)."""
  n_settle = int(round(settle_seconds / cfg.time_step))
  sim.step(n_settle)
  before = sim.read_scene(scene)
  out = pick_and_place(sim, plan, cfg)  # "none": does nothing
  sim.step(n_settle)
  after = sim.read_scene(scene)
  report: ExecutionReport = make_report(
      before, after, plan, placed=out.placed, grasp_missed=out.grasp_missed,
      dropped=out.dropped, ik_failed=out.ik_failed, blocked=out.blocked,
      no_grasp=out.no_grasp, collision_threshold=cfg.collision_threshold,
      seconds=time.perf_counter() - t0, sim_steps=sim.steps)
  return after, report


def pick_and_place(sim: ArmSim, plan: PlacePlan, cfg: ArmConfig) -> Outcome:
  """Run the script; the arm starts at home with the fingers open. The path is planned in
  full first (``plan_path``), so an unreachable plan moves nothing. A move that ends more
  than ``block_tolerance`` from its goal was stopped by a contact."""
  suction = plan.grasp.strategy == "suction"
  if ((plan.grasp.strategy == "none" and not cfg.attempt_without_grasp)
      or (suction and not cfg.suction)):
    return Outcome(False, no_grasp=True)
  path = plan_path(sim, plan, cfg)
  if path is None:
    return Outcome(False, ik_failed=True)
  # Pre-shape the hand to the object's width plus a margin: a wide-open hand hits neighbours.
  # With suction the fingers stay closed: their tips carry the cup.
  open_w = 0.0 if suction else min(GRIPPER_OPEN, plan.grasp.width + 2 * cfg.finger_margin)
  force = cfg.grip_force

  def go(k: int, width: float) -> bool:
    """Run move k; False if the arm was stopped short."""
    seg = path[k]
    sim.track(seg.targets, seg.steps, width, force)
    return np.linalg.norm(sim.grasp_point() - seg.end) <= cfg.block_tolerance

  def release() -> None:
    if suction:
      sim.detach()
      sim.step(int(round(cfg.open_seconds / cfg.time_step)))
    else:
      sim.grip(open_w, force, cfg.open_seconds)

  def holding() -> bool:
    """The grasp still holds: fingers not closed on nothing (suction: always)."""
    return suction or sim.finger_gap() >= cfg.min_finger_gap

  if not (go(0, open_w) and go(1, open_w)):  # hover, pre-grasp
    release()
    return Outcome(False, blocked=True)
  if not go(2, open_w):  # descend: stopped short means the fingers landed on the object
    release()
    return Outcome(False, grasp_missed=True)
  z0 = float(sim.object_position(plan.obj)[2])
  if suction:
    if not sim.attach(plan.obj, cfg.suction_reach, cfg.suction_force):
      return Outcome(False, grasp_missed=True)  # the cup touches nothing of the object
  else:
    sim.grip(0.0, force, cfg.close_seconds)
  reached = go(3, 0.0)  # lift
  lifted = float(sim.object_position(plan.obj)[2]) - z0 > cfg.lift_check
  if not lifted or not holding():
    release()
    return Outcome(False, grasp_missed=True, blocked=not reached)
  # Once the object is in the hand, a stopped move ends the script: let go where it is.
  if not reached:
    release()
    return Outcome(True, blocked=True)
  offset = sim.object_position(plan.obj) - sim.grasp_point()
  reached = go(4, 0.0)  # carry and turn
  # The object turns with the hand: an off-centre grasp's offset turns with it.
  t = math.radians(plan.rotation_deg)
  offset[:2] = (math.cos(t) * offset[0] - math.sin(t) * offset[1],
                math.sin(t) * offset[0] + math.cos(t) * offset[1])
  moved = np.linalg.norm(sim.object_position(plan.obj) - sim.grasp_point() - offset)
  if moved > cfg.hold_tolerance or not holding():
    release()
    return Outcome(False, dropped=True, blocked=not reached)
  if not (reached and go(5, 0.0)):  # lower
    release()
    return Outcome(True, blocked=True)
  done = lower_to_contact(sim, path[7], plan.obj, cfg)
  release()
  # Back up the way it came down, then retreat from the place pose.
  back = done[-2::-1] + [path[5].targets[-1]]
  sim.track(back, path[7].steps, open_w, force)
  return Outcome(True, blocked=not go(6, open_w))  # retreat


def read_scene(scene, object_pose):
  """``scene`` with every object's pose replaced by ``object_pose(i) -> (pos [3] in the
  table frame, quat (x, y, z, w))``, as read back from a simulator; yaw follows the quat."""
  objs = []
  for i, o in enumerate(scene.objects):
    pos, quat = object_pose(i)
    objs.append(dataclasses.replace(o, x=float(pos[0]), y=float(pos[1]), z=float(pos[2]),
                                    yaw=yaw_from_quat(quat), quat=quat))
  return dataclasses.replace(scene, objects=tuple(objs))
