"""The pick-and-place script shared by both simulated arms.

A simulator-specific arm (``PyBulletArm``, ``MujocoArm``) provides an ``ArmSim``: inverse
kinematics for a top-down hand pose, joint-target tracking under physics, the fingers, and
object and grasp-point positions. ``pick_and_place`` plans the whole joint path first
(``plan_path``: IK for every waypoint, each from the one before) and then drives it through

  home -> hover high above the object -> pre-grasp -> descend (hand pre-shaped) -> close
  -> lift -> carry while turning the wrist -> lower -> lower slowly until the object
  touches its support -> release -> back up -> retreat

(with a suction grasp the fingers stay closed, and "close" and "release" switch the cup
at their tips on and off: ``ArmSim.attach`` / ``detach``; a jaw-held object that came up
with the fingers, which let go only ``release_margin`` wide, is put down again and let go
at the pre-shaped opening)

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
from tsjax.robot.config import ArmConfig
from tsjax.robot.hand import GRIPPER_MAX_OPENING
from tsjax.robot.ik import HOME_Q, HOME_YAW, panda_seeds, wrist_angle
from tsjax.robot.types import ExecutionReport, PlacePlan, make_report

GRIPPER_OPEN = GRIPPER_MAX_OPENING
MIN_REACH, MAX_REACH = 0.1, 0.95  # bounds on a top-down grasp point's distance from the base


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
  ``cfg.speed``), slower where a joint would turn faster than ``cfg.joint_speed`` (near
  a singularity a centimetre can take a third of a radian, and servos lag so far behind
  that the hand leaves the line): there joint-space steps are put between the waypoints.
  None if any fails or turns a joint more than ``cfg.max_joint_step`` from the waypoint
  before (another IK branch)."""
  p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
  dist = float(np.linalg.norm(p1 - p0))
  turn = abs(yaw1 - yaw0)
  n = max(1, int(math.ceil(max(dist / (spacing or cfg.waypoint), turn / 5.0))))
  seconds = max(dist / (speed or cfg.speed), turn / cfg.turn_speed)
  steps = max(1, int(round(seconds / cfg.time_step / n)))
  qs, q = [], q0
  for k in range(1, n + 1):
    a = k / n
    q_next = sim.ik(p0 + a * (p1 - p0), yaw0 + a * (yaw1 - yaw0), q)
    if q_next is None:
      return None
    turn_q = float(np.max(np.abs(q_next - q)))
    if turn_q > cfg.max_joint_step:
      return None
    m = max(1, int(math.ceil(turn_q / (cfg.joint_speed * steps * cfg.time_step) - 1e-9)))
    qs += [q + (j / m) * (q_next - q) for j in range(1, m)] + [q_next]
    q = q_next
  return Segment(qs, steps, tuple(p1))


def _level_transit(sim: ArmSim, cfg: ArmConfig, home, q_hover: np.ndarray, hover,
                   yaw: float) -> Segment | None:
  """Home -> the hover pose ``q_hover`` without sweeping the table. A joint-space move to a
  hover pose near the base swings the hand down to the table on the way; instead the hand
  goes along a level line at the home grasp point's height to above the hover point (the
  wrist turning on the way), then straight down to it. The lines are solved backwards
  from ``q_hover`` (so the arm arrives in its IK branch), which leaves a joint-space move
  between two arm poses with the hand at the home point, 0.41 m above the table; on the
  way between them the hand still dips (to 0.16 m for the stapler 0.26 m from the base
  whose direct move came down to 0.02 m). None if a waypoint is out of reach."""
  above = (hover[0], hover[1], max(float(home[2]), hover[2]))
  up = _line(sim, cfg, q_hover, hover, above, yaw, yaw)
  if up is None:
    return None
  back = _line(sim, cfg, up.targets[-1], above, home, yaw, HOME_YAW)
  if back is None:
    return None
  start = _joint_move(cfg, HOME_Q, back.targets[-1], home)
  targets = (start.targets + back.targets[-2::-1] + [up.targets[-1]] + up.targets[-2::-1]
             + [q_hover])
  return Segment(targets, max(start.steps, back.steps, up.steps), tuple(hover))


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
  """Every move of the script (``solve_path``) at the plan's travel height, or where that
  is out of reach at ``cfg.low_travel_z`` (the carried object may then brush the tops of
  taller neighbours on its way). None if neither works."""
  path = solve_path(sim, plan, cfg)
  if path is None and plan.travel_z > cfg.low_travel_z:
    path = solve_path(sim, plan._replace(travel_z=cfg.low_travel_z), cfg)
  return path


def solve_path(sim: ArmSim, plan: PlacePlan, cfg: ArmConfig) -> list[Segment] | None:
  """Every move of the script, solved before anything moves (the arm is at home): from
  home to the hover pose, then straight lines through the other key poses, and last the
  slow line from the place pose ``probe_depth`` further down (``lower_to_contact``; no
  waypoints if they are out of reach).

  Tries the grasp yaw (grasp.yaw_deg or + 180) nearest the home wrist angle first. The
  hover pose is solved from several seeds (``panda_seeds``), each branch reached by
  ``_level_transit`` (a joint-space move where that is out of reach; ``_transits``);
  every later waypoint is solved from the one before, so the arm never jumps between IK
  branches. None if no choice works.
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
  home = np.asarray(sim.grasp_point(), float)
  for i in np.argsort(cost):
    poses = key_poses(plan, cfg, cands[i], hover_z)
    for path in _transits(sim, cfg, home, poses[0]):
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


def _transits(sim: ArmSim, cfg: ArmConfig, home, hover):
  """The first moves to try, each as a one-segment path: for each IK branch of the hover
  pose ``(position, yaw)`` (solved from each seed, ``panda_seeds``), ``_level_transit``,
  or where that is out of reach a joint-space move from home."""
  tried = []
  for seed in panda_seeds(hover[0], hover[1], cfg, cfg.ik_restarts):
    q = sim.ik(*hover, seed)
    if q is None or any(np.max(np.abs(q - t)) < 0.05 for t in tried):
      continue  # unreachable, or a branch that already failed
    tried.append(q)
    yield [_level_transit(sim, cfg, home, q, *hover) or _joint_move(cfg, HOME_Q, q, hover[0])]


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
  # At the place the fingers open only as far as letting go needs: a pre-shaped opening
  # sweeps the pads into a neighbour beside the target (a book 1 cm, from a pen's place).
  let_go_w = min(open_w, plan.grasp.width + 2 * cfg.release_margin)
  force = cfg.grip_force

  def go(k: int, width: float) -> bool:
    """Run move k; False if the arm was stopped short."""
    seg = path[k]
    sim.track(seg.targets, seg.steps, width, force)
    return np.linalg.norm(sim.grasp_point() - seg.end) <= cfg.block_tolerance

  def release(width: float = open_w) -> None:
    if suction:
      sim.detach()
      sim.step(int(round(cfg.open_seconds / cfg.time_step)))
    else:
      sim.grip(width, force, cfg.open_seconds)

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
  release(let_go_w)
  z_placed = float(sim.object_position(plan.obj)[2])
  back = done[-2::-1] + [path[5].targets[-1]]

  def back_off(width: float) -> bool:
    """Back up the way it came down, then retreat from the place pose; False if the
    retreat was stopped short."""
    sim.track(back, path[7].steps, width, force)
    return go(6, width)

  retreated = back_off(let_go_w)
  if suction or float(sim.object_position(plan.obj)[2]) - z_placed <= cfg.lift_check:
    return Outcome(True, blocked=not retreated)
  # It came up with the fingers (a finger caught in a cup's handle or on its wall): put
  # it down again the same way, open to the pre-shape and retreat once more.
  sim.track(path[6].targets[::-1] + back[::-1], path[7].steps, let_go_w, force)
  release(open_w)
  return Outcome(True, blocked=not back_off(open_w))


def read_scene(scene, object_pose):
  """``scene`` with every object's pose replaced by ``object_pose(i) -> (pos [3] in the
  table frame, quat (x, y, z, w))``, as read back from a simulator; yaw follows the quat."""
  objs = []
  for i, o in enumerate(scene.objects):
    pos, quat = object_pose(i)
    objs.append(dataclasses.replace(o, x=float(pos[0]), y=float(pos[1]), z=float(pos[2]),
                                    yaw=yaw_from_quat(quat), quat=quat))
  return dataclasses.replace(scene, objects=tuple(objs))
