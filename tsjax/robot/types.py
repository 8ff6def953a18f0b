"""What the low-level planner and the executors exchange: the grasp and the pick-and-place
plan (table frame, metres and degrees), the ``Executor`` protocol, and the report an
executor gives back (``make_report``, shared by every executor).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

from tsjax.geometry import object_yaw, wrap_deg
from tsjax.world.bounds import body_points
from tsjax.world.scene import PlacedObject, Scene

# Grasp.strategy: "centroid" (top-down at the mask centroid, across the minor axis), "rim"
# (fingers straddling a wall or rim, the object continuing beyond one finger), "part" (a
# narrower section elsewhere: a handle, knob, lid), "suction" (a suction cup at the closed
# fingertips on a flat part of the top: plates, books, trays), "none" (nothing feasible).
GRASP_STRATEGIES = ("centroid", "rim", "part", "suction", "none")
# ExecutionReport.reason: why it went as it did, the first that applies in this order.
REASONS = ("ok", "ik_failed", "no_grasp", "grasp_missed", "dropped", "collision", "toppled",
           "not_placed")


class PlanError(ValueError):
  """A high-level action the low-level planner cannot turn into a grasp."""


class Grasp(NamedTuple):
  """A top-down parallel-jaw grasp in the table frame (metres, degrees)."""

  x: float  # grasp point (between the fingertip pads)
  y: float
  z: float  # height of the grasp point above the table
  yaw_deg: float  # direction the fingers close along, from table +x towards +y, [0, 180)
  width: float  # the object's extent along the closing direction, metres
  top_z: float  # the object's top near the grasp point, metres
  strategy: str = "centroid"  # one of GRASP_STRATEGIES


class PlacePlan(NamedTuple):
  """Pick ``obj`` with ``grasp``, move its centre to ``target`` and turn it by
  ``rotation_deg``; heights are those of the grasp point."""

  obj: int  # object index in the scene (segmentation id obj + 1)
  grasp: Grasp
  center_x: float  # the object's centre as the planner sees it (``image_centre``), metres
  center_y: float
  major_yaw_deg: float  # major-axis yaw of the mask's ellipse (the planner's axis), [0, 180)
  target_x: float  # where the centre should end up (``seen_at_height``), metres
  target_y: float
  target_major_yaw_deg: float  # where its major axis should point, [0, 180)
  rotation_deg: float  # rotation about z to apply, (-90, 90]
  place_z: float  # grasp-point height at release
  travel_z: float  # grasp-point height while carrying
  support_z: float  # surface height under the target (0 = the table)
  hand_clearance: float = math.nan  # place_clearance of this plan (NaN: not computed)

  @property
  def gripper_target(self) -> tuple[float, float]:
    """Where the grasp point goes so that the perceived centre lands on the target: the
    grasp's offset from the centre turns with the object."""
    t = math.radians(self.rotation_deg)
    dx, dy = self.grasp.x - self.center_x, self.grasp.y - self.center_y
    return (self.target_x + math.cos(t) * dx - math.sin(t) * dy,
            self.target_y + math.sin(t) * dx + math.cos(t) * dy)


class ExecutionReport(NamedTuple):
  """What happened when a plan was executed. Errors are NaN when nothing was placed."""

  success: bool  # placed, and no failure flag
  position_error: float  # |final position of the perceived centre - target|, metres
  origin_error: float  # |final body origin (footprint centre) - target|, metres
  yaw_error: float  # |applied rotation - planned rotation|, degrees (mod 180)
  major_yaw_error: float  # |final body x axis - target major axis|, degrees (mod 180)
  grasp_missed: bool  # the object was not lifted
  dropped: bool  # lost during transport
  collision: bool  # another object was displaced, or the arm was stopped by something
  ik_failed: bool  # a key pose was out of reach; nothing was executed
  toppled: bool  # the placed object's top moved by > max(1.5 cm, 25 %): it fell over
  max_displacement: float  # largest displacement of any other object, metres
  seconds: float  # wall time of the execution
  sim_steps: int  # physics steps taken
  grasp_strategy: str = "centroid"  # the plan's Grasp.strategy (GRASP_STRATEGIES)
  reason: str = "ok"  # the first of REASONS that applies ("ok": success)
  teleported: bool = False  # placed by teleporting (the arm had no feasible grasp)


class Executor(Protocol):
  """Executes a plan in a scene (``tsjax.robot.executor``, the arms of ``tsjax.robot``)."""

  def execute(self, scene: Scene, plan: PlacePlan) -> tuple[Scene, ExecutionReport]:
    ...


def top_height(obj: PlacedObject) -> float:
  """Height of the object's highest point above the table at its (full 3-D) pose (the
  highest of its ``tsjax.world.bounds.body_points``)."""
  return float(body_points(obj)[:, 2].max())


def rotate_xy(v, yaw_deg: float) -> np.ndarray:
  """A table vector ``v`` (x, y) turned by ``yaw_deg`` about z: [2]."""
  t = math.radians(yaw_deg)
  return np.array([math.cos(t) * v[0] - math.sin(t) * v[1],
                   math.sin(t) * v[0] + math.cos(t) * v[1]])


def make_report(before: Scene, after: Scene, plan: PlacePlan, *, placed: bool,
                grasp_missed: bool = False, dropped: bool = False, ik_failed: bool = False,
                blocked: bool = False, collision_threshold: float = 0.01,
                seconds: float = 0.0, sim_steps: int = 0, no_grasp: bool = False,
                teleported: bool = False) -> ExecutionReport:
  """Compare the scenes before and after executing ``plan``.

  The position error follows the object-fixed point that was perceived as the centre
  (``plan.center_x, center_y``): that point was planned to land on the target. A collision
  is another object displaced by more than ``collision_threshold``, or the arm ``blocked``
  short of a waypoint. ``no_grasp``: the planner found no feasible grasp
  (``Grasp.strategy == "none"``) and the arm did not try, or tried the centroid grasp and
  missed; it also counts as a missed grasp. ``reason`` is the first of ``REASONS`` that
  applies.
  """
  no_grasp = no_grasp or (plan.grasp.strategy == "none" and grasp_missed)
  grasp_missed = grasp_missed or no_grasp
  disp = [math.hypot(a.x - b.x, a.y - b.y) for i, (b, a) in
          enumerate(zip(before.objects, after.objects)) if i != plan.obj]
  max_disp = max(disp, default=0.0)
  collision = max_disp > collision_threshold or blocked
  toppled = False
  if placed:
    o0, o1 = before.objects[plan.obj], after.objects[plan.obj]
    local = rotate_xy((plan.center_x - o0.x, plan.center_y - o0.y), -object_yaw(o0))
    point = np.array([o1.x, o1.y]) + rotate_xy(local, object_yaw(o1))
    pos_err = float(np.hypot(*(point - (plan.target_x, plan.target_y))))
    origin_err = math.hypot(o1.x - plan.target_x, o1.y - plan.target_y)
    turned = object_yaw(o1) - object_yaw(o0)
    yaw_err = abs(float(wrap_deg(turned - plan.rotation_deg, 180.0)))
    major_err = abs(float(wrap_deg(object_yaw(o1) - plan.target_major_yaw_deg, 180.0)))
    h0, h1 = top_height(o0), top_height(o1)
    toppled = abs(h1 - h0) > max(0.015, 0.25 * h0)
  else:
    pos_err = origin_err = yaw_err = major_err = float("nan")
  failed = grasp_missed or dropped or ik_failed or collision or toppled
  flags = (ik_failed, no_grasp, grasp_missed, dropped, collision, toppled, not placed)
  reason = next((r for r, f in zip(REASONS[1:], flags) if f), "ok")
  return ExecutionReport(bool(placed and not failed), pos_err, origin_err, yaw_err,
                         major_err, bool(grasp_missed), bool(dropped), bool(collision),
                         bool(ik_failed), bool(toppled), float(max_disp), float(seconds),
                         int(sim_steps), plan.grasp.strategy, reason, bool(teleported))
