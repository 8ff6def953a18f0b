"""Place planning: the place rotation, the plan's fields, grid actions through the camera,
the hand's clearance at the place, avoided grasps and the planner's errors."""

import math

import numpy as np
import pytest

from tsjax import camera, geometry
from tsjax.robot import executor, grasps, places, suction, types
from tsjax.robot.depth import backproject
from tsjax.types import Action

from robot_scenes import SIZE, synthetic


@pytest.mark.parametrize("current, target, expected", [
    (10.0, 100.0, 90.0),     # a quarter turn
    (10.0, 20.0, 10.0),
    (170.0, 10.0, 20.0),     # 170 -> 190 is the same axis as 10
    (10.0, 170.0, -20.0),
    (0.0, 135.0, -45.0),     # -45 beats +135
    (0.0, 90.0, 90.0),       # the tie goes to +90: the range is (-90, 90]
    (30.0, 30.0, 0.0),
    (179.0, 1.0, 2.0),
])
def test_place_rotation_takes_the_shorter_way(current, target, expected):
  r = places.place_rotation(current, target)
  assert r == pytest.approx(expected, abs=1e-9)
  assert -90.0 < r <= 90.0
  # Turning the axis by r lands on the target axis (mod 180).
  assert geometry.wrap_deg(current + r - target, 180.0) == pytest.approx(0.0, abs=1e-9)


def test_plan_pick_place_fields():
  seg, depth = synthetic([(0.1, -0.1, 20.0, 0.12, 0.05, 0.06),
                          (-0.1, 0.2, 0.0, 0.05, 0.05, 0.10)])
  plan = places.plan_pick_place(seg, depth, 0, -0.05, 0.05, 170.0)
  assert plan.obj == 0
  assert plan.rotation_deg == pytest.approx(150.0 - 180.0, abs=2.0)
  assert plan.target_major_yaw_deg == pytest.approx(170.0)
  assert plan.support_z == 0.0
  assert plan.place_z == pytest.approx(plan.grasp.z + 0.005)
  # Carried with its bottom (grasp.z below the grasp point) 4 cm over the 10 cm box.
  assert plan.travel_z == pytest.approx(0.10 + plan.grasp.z + 0.04, abs=1e-4)
  # The camera sees only the box's top, 6 cm up: put where the camera sees (-0.05, 0.05)
  # on the table, the top's centre is at (-0.05, 0.05) · (1.2 - 0.06) / 1.2.
  seen = (-0.05 * 0.95, 0.05 * 0.95)
  assert (plan.target_x, plan.target_y) == pytest.approx(seen, abs=1e-6)
  assert plan.gripper_target == pytest.approx(seen, abs=1e-6)  # grasp at the centre
  off = plan._replace(center_x=plan.grasp.x - 0.01, rotation_deg=90.0)
  assert off.gripper_target == pytest.approx((seen[0], seen[1] + 0.01))  # the offset turns


def test_plan_action_goes_through_the_camera():
  seg, depth = synthetic([(0.1, -0.1, 20.0, 0.12, 0.05, 0.06)])
  act = Action(obj=np.int32(0), row=np.int32(3), col=np.int32(11), rot=np.int32(1))
  plan = places.plan_action(seg, depth, act, num_bins=2)
  # The box's top (all the camera sees of it, 6 cm up) goes where the cell centre is seen.
  seen = camera.project(plan.target_x, plan.target_y, 0.06, SIZE)
  assert seen == pytest.approx(camera.cell_center_pixel(3, 11, SIZE, camera.DEFAULT_GRID))
  assert plan.target_major_yaw_deg == pytest.approx(90.0)


def test_plan_errors_name_the_problem():
  seg, depth = synthetic([(0.1, -0.1, 20.0, 0.12, 0.05, 0.06)])
  with pytest.raises(types.PlanError, match="object 3 is not visible"):
    places.plan_pick_place(seg, depth, 3, 0.0, 0.0, 0.0)
  with pytest.raises(types.PlanError, match="same"):
    grasps.plan_grasp(seg, depth[:-1], 0)
  with pytest.raises(ValueError, match="unknown executor"):
    executor.make_executor("gantry")
  with pytest.raises(ValueError, match="unknown fallback"):
    executor.make_executor("pybullet", fallback="magic")


def test_place_clearance_by_hand():
  """A 10 x 5 x 6 cm box held across its width at (0, 0) by a grasp 3.5 cm below its
  top (z = 0.025): the palm's underside is at 0.025 + 0.005 + 0.039 = 0.069 at release,
  the fingertips at 0.03 - 0.007 = 0.023.
  * A 15 cm tower 9 cm away along the closing direction is under the hand (half length
    10.5 cm): slack 0.069 - 0.01 - 0.15 = -0.091.
  * Turned a quarter, it is 9 cm across the hand (half width 3.5 cm), out of the
    footprint: the palm's slack is 0.069 - 0.01 = 0.059, the fingertips' over the table
    0.023 - 0.004 = 0.019, the smaller.
  * The hand's yaw is the grasp's plus the rotation: a tower at 45 degrees, 8.5 cm away,
    is under the hand turned by +45 and out of it turned by -45.
  * A 3 cm block beside the object, in the fingers' band only (u from 2.5 cm to the
    opening's half, 3.7 cm, plus a finger, 1.4 cm): 0.023 - 0.004 - 0.03 = -0.011."""
  g = types.Grasp(0.0, 0.0, 0.025, 90.0, 0.05, 0.06)
  plan = types.PlacePlan(0, g, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.03, 0.2, 0.0)
  turned = plan._replace(grasp=g._replace(yaw_deg=0.0))

  def slack(boxes, p):
    seg, depth = synthetic(boxes)
    xy, heights = backproject(depth)
    return places.place_clearance(xy, heights, seg >= 1, p)

  tower = [(0.0, 0.09, 0.0, 0.04, 0.04, 0.15)]
  assert slack(tower, plan) == pytest.approx(-0.091, abs=1e-6)
  assert slack(tower, turned) == pytest.approx(0.019, abs=1e-6)
  d = 0.085 / math.sqrt(2.0)
  diagonal = [(d, d, 45.0, 0.03, 0.03, 0.15)]
  assert slack(diagonal, turned._replace(rotation_deg=45.0)) == pytest.approx(-0.091, abs=1e-6)
  assert slack(diagonal, turned._replace(rotation_deg=-45.0)) == pytest.approx(0.019, abs=1e-6)
  beside = [(0.0, 0.045, 0.0, 0.03, 0.012, 0.03)]  # across y: the fingers of yaw 90
  assert slack(beside, plan) == pytest.approx(-0.011, abs=1e-6)
  assert slack(beside, turned) == pytest.approx(0.019, abs=1e-6)


def test_avoided_grasps_are_replaced_by_the_next_one():
  """A 5 x 5 x 6 cm block: its first grasp, avoided, gives way to another grasp that is
  not the same; avoiding that one too gives a third; with every jaw and suction grasp
  avoided, the first is kept (there is nothing else to try)."""
  seg, depth = synthetic([(0.05, -0.1, 20.0, 0.05, 0.05, 0.06)])
  plan = places.plan_pick_place(seg, depth, 0, -0.1, 0.15, 90.0)
  second = places.plan_pick_place(seg, depth, 0, -0.1, 0.15, 90.0, avoid=[plan.grasp])
  assert not grasps.same_grasp(second.grasp, plan.grasp)
  third = places.plan_pick_place(seg, depth, 0, -0.1, 0.15, 90.0,
                                 avoid=[plan.grasp, second.grasp])
  assert not any(grasps.same_grasp(third.grasp, g) for g in (plan.grasp, second.grasp))
  xy, heights = backproject(depth)
  every = (grasps.jaw_grasps(xy, heights, seg == 1, (0.05, -0.1))
           + suction.suction_grasps(xy, heights, seg == 1, (0.05, -0.1),
                                   [15.0 * k for k in range(12)]) + [plan.grasp])
  assert places.plan_pick_place(seg, depth, 0, -0.1, 0.15, 90.0, avoid=every
                                ).grasp == plan.grasp
