"""The pick-and-place script's lines (``tsjax.robot.motion``), on a stand-in arm whose
inverse kinematics is known exactly."""

import numpy as np
import pytest

from tsjax.robot import motion
from tsjax.robot.config import ArmConfig


class _LinearArm:
  """IK of a made-up arm: joint k = gain_k * x, so a centimetre along x turns joint k by
  gain_k / 100 radians; unreachable beyond ``reach``."""

  def __init__(self, gains, reach=1.0):
    self.gains, self.reach = np.asarray(gains, float), reach

  def ik(self, pos, yaw_deg, seed):
    return None if pos[0] > self.reach else self.gains * pos[0]


def test_line_keeps_its_waypoints_where_the_joints_turn_slowly():
  cfg = ArmConfig()
  seg = motion._line(_LinearArm([1.0] * 7), cfg, np.zeros(7), (0, 0, 0.1), (0.1, 0, 0.1),
                     0.0, 0.0)
  # 10 cm at 1 cm per waypoint and 0.3 m/s: 10 waypoints of 1/30 s (8 steps of 1/240 s);
  # a joint turns 0.01 rad per waypoint, under 1.5 rad/s * 1/30 s = 0.05.
  assert len(seg.targets) == 10 and seg.steps == 8
  assert seg.targets[-1] == pytest.approx(np.full(7, 0.1))


def test_line_slows_down_where_a_joint_would_turn_faster_than_joint_speed():
  cfg = ArmConfig()
  arm = _LinearArm([1.0, 20.0, 0, 0, 0, 0, 0])
  seg = motion._line(arm, cfg, np.zeros(7), (0, 0, 0.1), (0.1, 0, 0.1), 0.0, 0.0)
  # Joint 1 turns 0.2 rad per waypoint; at most 1.5 * 8 / 240 = 0.05 per target: each
  # waypoint is reached through 4 targets, the hand's speed cut to 0.3 / 4 m/s.
  assert len(seg.targets) == 40 and seg.steps == 8
  steps = np.abs(np.diff(np.array([np.zeros(7)] + seg.targets), axis=0)).max(axis=1)
  assert steps.max() <= cfg.joint_speed * seg.steps * cfg.time_step + 1e-12
  assert seg.targets[3] == pytest.approx(arm.gains * 0.01)
  assert seg.targets[-1][1] == pytest.approx(2.0)


def test_line_refuses_a_jump_to_another_ik_branch_and_an_unreachable_waypoint():
  cfg = ArmConfig()
  jump = _LinearArm([1.0, 100.0, 0, 0, 0, 0, 0])  # 1 rad per centimetre
  assert motion._line(jump, cfg, np.zeros(7), (0, 0, 0.1), (0.1, 0, 0.1), 0.0, 0.0) is None
  short = _LinearArm([1.0] * 7, reach=0.05)
  assert motion._line(short, cfg, np.zeros(7), (0, 0, 0.1), (0.1, 0, 0.1), 0.0, 0.0) is None


def test_a_transit_out_of_reach_is_solved_again_at_the_low_travel_height(monkeypatch):
  from tsjax.robot.types import Grasp, PlacePlan
  cfg = ArmConfig()
  tried = []

  def solve(sim, plan, cfg):  # reaches transits up to 0.4 m
    tried.append(plan.travel_z)
    return None if plan.travel_z > 0.4 else [plan.travel_z]

  monkeypatch.setattr(motion, "solve_path", solve)
  g = Grasp(0.0, 0.0, 0.2, 0.0, 0.05, 0.24)
  plan = PlacePlan(obj=0, grasp=g, center_x=0.0, center_y=0.0, major_yaw_deg=0.0,
                   target_x=0.1, target_y=0.0, target_major_yaw_deg=0.0, rotation_deg=0.0,
                   place_z=0.2, travel_z=0.48, support_z=0.0)
  assert motion.plan_path(None, plan, cfg) == [cfg.low_travel_z] and tried == [0.48, 0.32]
  tried.clear()
  assert motion.plan_path(None, plan._replace(travel_z=0.38), cfg) == [0.38]
  assert tried == [0.38]
  tried.clear()
  assert motion.plan_path(None, plan._replace(travel_z=0.3), cfg) == [0.3]
  assert tried == [0.3]
  monkeypatch.setattr(motion, "solve_path", lambda sim, plan, cfg: tried.append(plan.travel_z))
  tried.clear()
  assert motion.plan_path(None, plan, cfg) is None and tried == [0.48, 0.32]
  tried.clear()
  assert motion.plan_path(None, plan._replace(travel_z=0.3), cfg) is None
  assert tried == [0.3]  # at or under the low height already: nothing lower to try
