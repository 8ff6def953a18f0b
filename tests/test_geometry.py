"""Angles and rotations, checked against values worked out by hand."""

import math

import numpy as np
import pytest

from tsjax import geometry


def test_wrap_deg_is_half_open_above():
  assert float(geometry.wrap_deg(190.0)) == pytest.approx(-170.0)
  assert float(geometry.wrap_deg(180.0)) == 180.0 and float(geometry.wrap_deg(-180.0)) == 180.0
  assert float(geometry.wrap_deg(100.0, 180.0)) == pytest.approx(-80.0)
  assert geometry.wrap_deg([0.0, 360.0, -90.0]).tolist() == [0.0, 0.0, -90.0]


def test_yaw_and_quaternion_round_trip():
  q = geometry.quat_mul(geometry.quat_from_yaw(30.0), geometry.quat_from_yaw(50.0))
  assert geometry.yaw_from_quat(q) == pytest.approx(80.0)
  assert geometry.yaw_from_quat(geometry.quat_from_yaw(-170.0)) == pytest.approx(-170.0)
  # 90° about z: x -> y.
  m = geometry.quat_to_matrix(geometry.quat_from_yaw(90.0))
  assert m @ np.array([1.0, 0.0, 0.0]) == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
  q = geometry.quat_axis_angle((1.0, 1.0, 0.0), 2.0)
  back = geometry.matrix_to_quat(geometry.quat_to_matrix(q))
  assert abs(sum(a * b for a, b in zip(q, back))) == pytest.approx(1.0)


def test_quat_axis_angle_normalises_the_axis():
  x, y, z, w = geometry.quat_axis_angle((0.0, 0.0, 5.0), math.pi / 2)
  assert (x, y, z, w) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
