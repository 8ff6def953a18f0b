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
