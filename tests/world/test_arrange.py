"""Tidy scenes from templates and untidying sequences: geometry with known answers, scenes on
the table without overlaps, one object per step, moves that undo the scattering."""

import dataclasses
import math

import numpy as np
import pytest

from tsjax import geometry
from tsjax.world import arrange, bounds, objects, templates
from tsjax.world.scene import PlacedObject, Scene

# one template of every environment, with and without on-pairs, small and big
IDS = ("dining_000", "dining_006", "coffee_000", "coffee_005", "office_004", "bathroom_003",
       "office_044", "dining_042")


def _box(x, y, yaw, length=0.2, width=0.1):
  inst = dataclasses.replace(objects.instances("book")[0], footprint=(length, width))
  return PlacedObject(inst, x, y, yaw)


def test_footprint_geometry_known_answers():
  a = _box(0.0, 0.0, 0.0)
  np.testing.assert_allclose(arrange.corners(a)[:, 0].max(), 0.1)
  np.testing.assert_allclose(arrange.corners(_box(0, 0, 90.0))[:, 1].max(), 0.1, atol=1e-12)
  assert arrange.footprints_overlap(a, _box(0.19, 0.0, 0.0))  # x extents 0.1 + 0.1
  assert not arrange.footprints_overlap(a, _box(0.21, 0.0, 0.0))
  assert arrange.footprints_overlap(a, _box(0.21, 0.0, 0.0), gap=0.02)
  # side by side in y: half widths 0.05 + 0.05
  assert not arrange.footprints_overlap(a, _box(0.0, 0.11, 0.0))
  # turned 90 degrees it reaches 0.1 along y: 0.05 + 0.1 = 0.15 > 0.11
  assert arrange.footprints_overlap(a, _box(0.0, 0.11, 90.0))
  # diagonal: the 45-degree box reaches at most 0.112 m (half its diagonal) from (0.2, 0.2),
  # well clear of the first box's corner (0.1, 0.05)
  assert not arrange.footprints_overlap(a, _box(0.2, 0.2, 45.0))
  assert arrange.inside_table(a, (-0.3, 0.3), (-0.4, 0.4))
  assert not arrange.inside_table(_box(0.25, 0.0, 0.0), (-0.3, 0.3), (-0.4, 0.4))
  assert arrange.inside_table(_box(0.25, 0.0, 90.0), (-0.3, 0.3), (-0.4, 0.4))


@pytest.fixture(scope="module")
def tidy_scenes():
  rng = np.random.default_rng(7)
  return [(templates.get_template(i), arrange.tidy_scene(rng, templates.get_template(i),
                                                         templates.get_template(i).split))
          for i in IDS]


def test_tidy_scenes_are_on_the_table_without_overlaps(tidy_scenes):
  for tpl, scene in tidy_scenes:
    assert tuple(o.instance.category for o in scene.objects) == tpl.categories
    assert bounds.off_workspace(scene) == []
    assert arrange.overlapping(scene) == [], tpl.id
    assert arrange.supports(scene) == [s.support for s in tpl.layout], tpl.id
    for o, s in zip(scene.objects, tpl.layout):
      assert o.quat is not None  # settled by physics
      if s.support < 0:
        assert abs(o.z) < 0.005
      else:
        assert o.z > 0.003
      assert o.instance.unseen == (tpl.split == "val")


def test_tidy_scene_keeps_the_template_relations(tidy_scenes):
  for tpl, scene in tidy_scenes:
    for r in tpl.relations:
      if r.kind == "on":
        continue
      a, b = scene.objects[r.a], scene.objects[r.b]
      d = math.hypot(a.x - b.x, a.y - b.y)
      # distances scaled by U(0.9, 1.1), plus yaw noise and settling
      assert 0.9 * r.distance - 0.02 <= d <= 1.1 * r.distance + 0.02, (tpl.id, r)
      dx, dy = a.x - b.x, a.y - b.y
      if r.kind == "left":
        assert dy > 0
      if r.kind == "front":
        assert dx < 0


def test_val_split_uses_unseen_instances_and_seeds_repeat():
  tpl = templates.get_template("coffee_005")
  a = arrange.tidy_scene(np.random.default_rng(3), tpl, "val", settle=False)
  b = arrange.tidy_scene(np.random.default_rng(3), tpl, "val", settle=False)
  assert a == b
  assert all(o.instance.unseen for o in a.objects)
  c = arrange.tidy_scene(np.random.default_rng(3), tpl, "train", settle=False)
  assert not any(o.instance.unseen for o in c.objects)
  with pytest.raises(arrange.ArrangeError, match="unknown split"):
    arrange.tidy_scene(np.random.default_rng(3), tpl, "test")


def test_untidy_moves_one_object_per_step_and_records_the_inverse(tidy_scenes):
  rng = np.random.default_rng(11)
  for tpl, tidy in tidy_scenes:
    scenes, moves = arrange.untidy(rng, tidy, T=5)
    assert len(scenes) == 5 and len(moves) == 4
    assert scenes[-1] is tidy
    moved = []
    for t, m in enumerate(moves):
      before, after = scenes[t].objects, scenes[t + 1].objects
      changed = [i for i, (p, q) in enumerate(zip(before, after)) if p != q]
      assert changed == [m.obj], tpl.id
      o = after[m.obj]
      # the recorded action puts the object where it is in s_{t+1}
      assert (m.x, m.y) == (o.x, o.y)
      assert m.yaw == pytest.approx(geometry.object_yaw(o), abs=1e-6)
      assert math.hypot(before[m.obj].x - o.x, before[m.obj].y - o.y) > 0 or \
          before[m.obj].yaw != o.yaw
      # the scattered pose is on the table, flat, and free
      p = before[m.obj]
      assert p.z == 0.0 and arrange.inside_table(p, tidy.table_x, tidy.table_y)
      assert not arrange.overlapping(scenes[t])
      # never a support that carries something in s_{t+1}
      assert m.obj not in arrange.supports(scenes[t + 1])
      moved.append(m.obj)
    if tidy.objects and len(tidy.objects) >= 4:
      assert len(set(moved)) == 4  # each object at most once while any is left


def test_untidy_moves_the_top_before_its_support():
  tpl = templates.get_template("coffee_000")  # a cup on a coaster
  tidy = arrange.tidy_scene(np.random.default_rng(0), tpl, "train")
  scenes, moves = arrange.untidy(np.random.default_rng(0), tidy, T=3)
  # scattering (backwards) can take the coaster only after the cup, so in tidying order
  # the coaster is placed first and the cup goes back on it last
  assert [m.obj for m in moves] == [0, 1]
  assert moves[1].x == pytest.approx(moves[0].x, abs=0.01)


def test_untidy_errors_and_determinism():
  tpl = templates.get_template("dining_000")
  tidy = arrange.tidy_scene(np.random.default_rng(1), tpl, "train", settle=False)
  with pytest.raises(arrange.ArrangeError, match="T >= 2"):
    arrange.untidy(np.random.default_rng(0), tidy, T=1)
  a = arrange.untidy(np.random.default_rng(5), tidy)
  b = arrange.untidy(np.random.default_rng(5), tidy)
  assert a == b
  # a table too small for anything to move to
  tiny = Scene("dining", tidy.objects, (-0.05, 0.05), (-0.05, 0.05))
  with pytest.raises(arrange.ArrangeError, match="no object"):
    arrange.untidy(np.random.default_rng(0), tiny, T=2, max_tries=5)


def test_instance_draws_do_not_depend_on_the_hash_seed():
  """A template repeating two categories (coffee_028: two coasters, two cups) draws the
  same instances in processes with different PYTHONHASHSEEDs: the draws must not follow a
  set's order of strings (they did, and one seed gave a different dataset per process)."""
  import os
  import subprocess
  import sys
  code = ("import numpy as np; from tsjax.world import arrange, templates; "
          "t = next(t for t in templates.templates_for('coffee') if t.id == 'coffee_028'); "
          "print([(i.category, i.instance_id) for s in range(20) for i in "
          "arrange._draw_instances(np.random.default_rng(s), t, 'train')])")
  root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
  outs = {subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True,
                         text=True, check=True,
                         env={**os.environ, "PYTHONHASHSEED": str(seed)}).stdout
          for seed in range(4)}
  assert len(outs) == 1, outs
