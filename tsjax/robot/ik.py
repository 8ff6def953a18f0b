"""Inverse kinematics of the Franka Panda for a top-down hand: damped least squares with
joint limits (``dls_ik``, on a simulator's forward kinematics and Jacobian), the wrist angle
a hand yaw needs, and the structured seeds the arms start their searches from.
"""

from __future__ import annotations

import math

import numpy as np

from tsjax.robot.config import ArmConfig

# The Panda of pybullet_data/franka_panda/panda.urdf: arm joint limits, and the home pose
# (hand 0.41 m above the table, 0.48 m in front of the base, pointing down, closing along y).
PANDA_LOWER = np.array([-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671])
PANDA_UPPER = np.array([2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671])
HOME_Q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, math.pi / 4])
HOME_YAW = -90.0  # hand yaw at HOME_Q, degrees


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
