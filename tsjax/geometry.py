"""Angles and rotations on the table: one copy of each conversion.

Quaternions are ``(x, y, z, w)`` (PyBullet's order); yaw is the rotation about the table's
z axis in degrees, the heading of the body's x axis projected on the table.
"""

from __future__ import annotations

import math

import numpy as np

Quat = tuple[float, float, float, float]
IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)


def wrap_deg(angle, period: float = 360.0):
  """Degrees wrapped into ``(-period/2, period/2]`` (a float for a scalar, else an array)."""
  half = period / 2.0
  return half - (half - np.asarray(angle, float)) % period


def quat_axis_angle(axis, angle_rad: float) -> Quat:
  """The rotation by ``angle_rad`` about ``axis`` (any length)."""
  a = np.asarray(axis, float)
  a = a / np.linalg.norm(a)
  s = math.sin(angle_rad / 2.0)
  return (float(a[0] * s), float(a[1] * s), float(a[2] * s), float(math.cos(angle_rad / 2.0)))


def quat_from_yaw(yaw_deg: float) -> Quat:
  """The rotation about z by ``yaw_deg`` degrees."""
  h = math.radians(yaw_deg) / 2.0
  return (0.0, 0.0, math.sin(h), math.cos(h))


def yaw_from_quat(quat) -> float:
  """Yaw (degrees) of the body x axis projected on the table."""
  qx, qy, qz, qw = (float(v) for v in quat)
  return math.degrees(math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))


def quat_mul(a, b) -> Quat:
  """Hamilton product of (x, y, z, w) quaternions: rotation b, then a."""
  ax, ay, az, aw = a
  bx, by, bz, bw = b
  return (aw * bx + ax * bw + ay * bz - az * by,
          aw * by - ax * bz + ay * bw + az * bx,
          aw * bz + ax * by - ay * bx + az * bw,
          aw * bw - ax * bx - ay * by - az * bz)


def quat_to_matrix(q) -> np.ndarray:
  """(x, y, z, w) unit quaternion -> [3, 3] rotation matrix."""
  x, y, z, w = (float(v) for v in q)
  return np.array([
      [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
  ])


def matrix_to_quat(m: np.ndarray) -> Quat:
  """[3, 3] rotation matrix -> unit (x, y, z, w)."""
  tr = m[0, 0] + m[1, 1] + m[2, 2]
  if tr > 0:
    s = math.sqrt(tr + 1.0) * 2
    q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
  elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
    s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
    q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
  elif m[1, 1] > m[2, 2]:
    s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
    q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
  else:
    s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
    q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
  n = math.sqrt(sum(v * v for v in q))
  return tuple(v / n for v in q)


def object_yaw(obj) -> float:
  """The yaw of a placed object (``world.scene.PlacedObject``): from its settled
  orientation ``quat`` when physics filled one, else its ``yaw``."""
  return yaw_from_quat(obj.quat) if obj.quat is not None else float(obj.yaw)


def object_quat(obj) -> Quat:
  """The orientation of a placed object: its settled ``quat``, else the rotation about z
  by its ``yaw``."""
  if obj.quat is not None:
    return tuple(float(q) for q in obj.quat)
  return quat_from_yaw(obj.yaw)
