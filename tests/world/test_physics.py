import dataclasses
import math
import time

import numpy as np
import pytest

from tsjax.world import objects, physics
from tsjax.world.scene import Instance, Part, PlacedObject, Scene


def _box(lx=0.1, ly=0.06, h=0.04, mass=0.2) -> Instance:
  part = Part("box", (lx / 2, ly / 2, h / 2), (0.0, 0.0, h / 2))
  return Instance("book", 0, (part,), mass, (lx, ly), h)


def _tilt_deg(quat) -> float:
  """Angle between the body's z axis and the world's z axis."""
  x, y, z, w = quat
  return math.degrees(math.acos(min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def test_footprint_polygon_rotates_with_yaw():
  p = PlacedObject(_box(0.2, 0.1), 0.05, -0.1, 90.0)
  poly = physics.footprint_polygon(p)
  # Yaw 90: body x (0.2 long) lies along table y.
  np.testing.assert_allclose(poly[:, 0].min(), 0.0, atol=1e-12)
  np.testing.assert_allclose(poly[:, 0].max(), 0.1, atol=1e-12)
  np.testing.assert_allclose(poly[:, 1].min(), -0.2, atol=1e-12)
  np.testing.assert_allclose(poly[:, 1].max(), 0.0, atol=1e-12)
  grown = physics.footprint_polygon(p, margin=0.01)
  assert np.ptp(grown[:, 1]) == pytest.approx(0.22)


def test_polygons_intersect_known_cases():
  sq = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float) * 0.5
  assert physics.polygons_intersect(sq, sq + [0.9, 0.0])
  assert not physics.polygons_intersect(sq, sq + [1.0, 0.0])  # touching edges only
  assert not physics.polygons_intersect(sq, sq + [1.2, 1.2])
  # A square turned 45 degrees: its corner reaches 0.707 from its centre.
  c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
  diamond = sq @ np.array([[c, s], [-s, c]])
  assert physics.polygons_intersect(sq, diamond + [1.15, 0.0])
  assert not physics.polygons_intersect(sq, diamond + [1.25, 0.0])
  assert not physics.polygons_intersect(sq, diamond + [0.95, 0.95])  # the AABBs overlap


def test_settle_keeps_resting_objects_in_place():
  layout = [("mug", 0, 0.02, 0.0, 20.0), ("plate", 1, -0.15, -0.2, 0.0),
            ("fork", 0, -0.18, 0.12, 90.0), ("book", 0, 0.17, -0.22, 10.0),
            ("bottle", 2, -0.22, 0.3, 0.0), ("laptop", 0, 0.13, 0.25, 180.0)]
  scene = Scene("mixed", tuple(PlacedObject(objects.get_instance(c, i), x, y, yaw)
                               for c, i, x, y, yaw in layout))
  assert physics.overlapping_pairs(scene) == physics.footprint_overlaps(scene) == []
  settled = physics.settle(scene)
  for before, after in zip(scene.objects, settled.objects):
    assert after.instance is before.instance
    assert math.hypot(after.x - before.x, after.y - before.y) < 3e-3
    assert abs((after.yaw - before.yaw + 180) % 360 - 180) < 1.0
    assert -2e-3 < after.z < 2e-3
    assert _tilt_deg(after.quat) < 2.0
  # The world is reusable: settling again gives the same poses up to Bullet's solver-order
  # noise, and a fresh world replays the same calls bit for bit.
  again = physics.settle(scene)
  for a, b in zip(settled.objects, again.objects):
    np.testing.assert_allclose((a.x, a.y, a.z) + a.quat, (b.x, b.y, b.z) + b.quat, atol=1e-5)
  w1, w2 = physics.World(), physics.World()
  try:
    assert w1.settle(scene) == w2.settle(scene)
  finally:
    w1.close()
    w2.close()


def test_settle_drops_a_raised_object_and_stacks():
  box = _box(0.1, 0.06, 0.04)
  plate = objects.get_instance("plate", 0)
  scene = Scene("mixed", (PlacedObject(box, 0.0, 0.2, 0.0, z=0.05),
                          PlacedObject(plate, 0.0, -0.15, 0.0),
                          PlacedObject(box, 0.0, -0.15, 30.0, z=plate.height)))
  settled = physics.settle(scene, steps=240)
  assert settled.objects[0].z == pytest.approx(0.0, abs=2e-3)  # fell 5 cm onto the table
  assert settled.objects[2].z == pytest.approx(plate.height, abs=3e-3)  # rests on the plate
  assert abs(settled.objects[2].yaw - 30.0) < 2.0


def test_overlapping_pairs_and_margin():
  box = _box(0.1, 0.06, 0.04)
  scene = Scene("mixed", (PlacedObject(box, 0.0, 0.0, 0.0),
                          PlacedObject(box, 0.09, 0.0, 0.0),  # 1 cm into the first
                          PlacedObject(box, -0.2, 0.0, 0.0),  # 10 cm from the first
                          PlacedObject(box, 0.0, 0.075, 0.0)))  # 1.5 cm gap to the first
  assert physics.overlapping_pairs(scene) == [(0, 1)]
  assert physics.overlapping_pairs(scene, margin=0.02) == [(0, 1), (0, 3), (1, 3)]
  assert physics.footprint_overlaps(scene) == [(0, 1)]


def test_settle_is_fast():
  rng = np.random.default_rng(1)
  scenes = []
  for _ in range(5):
    objs = []
    for k, c in enumerate(rng.choice(objects.CATEGORY_NAMES, 8, replace=False)):
      x, y = -0.22 + 0.15 * (k % 4), -0.2 + 0.35 * (k // 4)
      objs.append(PlacedObject(objects.get_instance(str(c), 0), x, y, 0.0))
    scenes.append(Scene("mixed", tuple(objs)))
  for s in scenes:
    physics.settle(s)  # shapes get cached
  t = time.process_time()
  for s in scenes:
    physics.settle(s)
  per_object = (time.process_time() - t) / 40
  assert per_object < 0.01, per_object  # well under 10 ms per object


def test_quat_is_kept_as_the_start():
  box = _box()
  upright = PlacedObject(box, 0.0, 0.0, 45.0)
  q = (0.0, 0.0, math.sin(math.radians(22.5)), math.cos(math.radians(22.5)))
  a = physics.settle(Scene("mixed", (upright,)))
  b = physics.settle(Scene("mixed", (dataclasses.replace(upright, yaw=0.0, quat=q),)))
  assert a.objects[0].yaw == pytest.approx(45.0, abs=0.5)
  assert b.objects[0].yaw == pytest.approx(45.0, abs=0.5)
