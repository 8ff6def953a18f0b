"""Templates: the published set's shape, relations that agree with the layouts, fitting (and
the recipes of ``tsjax.world.recipes`` they are realised from)."""

import collections
import math

import numpy as np
import pytest

from tsjax import names
from tsjax.world import objects, recipes, templates as T


@pytest.fixture(scope="module")
def ts():
  return T.all_templates()


def test_count_sizes_and_environments(ts):
  assert len(ts) >= 100
  per_env = collections.Counter(t.environment for t in ts)
  assert set(per_env) == set(names.BASE_ENVIRONMENTS)
  assert min(per_env.values()) >= 20
  sizes = np.array([t.num_objects for t in ts])
  assert sizes.min() >= 2 and sizes.max() <= 9
  assert np.mean((sizes >= 4) & (sizes <= 6)) >= 0.6  # mostly 4-6 objects
  assert np.sum(sizes >= 7) >= 5  # and some big ones


def test_repeats_on_pairs_and_split_fractions(ts):
  repeat = np.mean([len(set(t.categories)) < len(t.categories) for t in ts])
  on = np.mean([any(s.support >= 0 for s in t.layout) for t in ts])
  val = np.mean([t.split == "val" for t in ts])
  assert 0.30 <= repeat <= 0.55  # published: 40 %
  assert 0.25 <= on <= 0.50  # published: 31 %
  assert 0.10 <= val <= 0.20  # ~15 % held out
  for env in names.BASE_ENVIRONMENTS:
    assert T.templates_for(env, "val") and T.templates_for(env, "train")


def test_ids_indices_and_determinism(ts):
  assert [t.index for t in ts] == list(range(len(ts)))
  assert len({t.id for t in ts}) == len(ts)
  again = T.build_templates(T.category_footprint)
  assert again == ts
  assert T.get_template(ts[5].id) is ts[5] and T.get_template(5) is ts[5]
  with pytest.raises(T.TemplateError, match="unknown template id"):
    T.get_template("dining_999x")


def test_categories_belong_to_the_environment_and_have_seen_instances(ts):
  for t in ts:
    for c in t.categories:
      assert c in objects.ENVIRONMENTS[t.environment], (t.id, c)
      assert objects.split_instances(c, "train") and objects.split_instances(c, "unseen")


def _direction_ok(kind, dx, dy):
  if kind == "left":
    return dy > 0 and dy >= abs(dx)
  if kind == "right":
    return dy < 0 and -dy >= abs(dx)
  if kind == "behind":
    return dx > 0 and dx >= abs(dy)
  if kind == "front":
    return dx < 0 and -dx >= abs(dy)
  fb, lr = {"left-front": (-1, 1), "left-behind": (1, 1), "right-front": (-1, -1),
            "right-behind": (1, -1)}[kind]
  return np.sign(dx) == fb and np.sign(dy) == lr


def test_relations_agree_with_layouts(ts):
  kinds = collections.Counter()
  for t in ts:
    n = t.num_objects
    assert len(t.relations) == n * (n - 1) // 2
    for r in t.relations:
      kinds[r.kind] += 1
      a, b = t.layout[r.a], t.layout[r.b]
      dx, dy = a.x - b.x, a.y - b.y
      if r.kind in ("on", "under"):
        top, base = (a, b) if r.kind == "on" else (b, a)
        assert (top.x, top.y) == (base.x, base.y) and top.support >= 0
        assert r.distance == 0.0
      else:
        assert _direction_ok(r.kind, dx, dy), (t.id, r)
        assert r.distance == pytest.approx(math.hypot(dx, dy), abs=1e-3)
  assert set(kinds) <= set(T.RELATIONS)
  assert kinds["left"] + kinds["right"] > kinds["front"] + kinds["behind"] > 0
  assert kinds["on"] + kinds["under"] > 0


def test_layouts_fit_on_the_table_without_overlaps(ts):
  for t in ts:
    ext = [T._half_extent(T.category_footprint(s.category), s.yaw) for s in t.layout]
    for s, e in zip(t.layout, ext):
      assert abs(s.x) + e[0] <= T.TABLE_HALF[0] - T.FIT_MARGIN + 1e-6, t.id
      assert abs(s.y) + e[1] <= T.TABLE_HALF[1] - T.FIT_MARGIN + 1e-6, t.id
      assert s.yaw in (0.0, 90.0)
    for i in range(t.num_objects):
      for j in range(i + 1, t.num_objects):
        stacked = (j in T._resting_on(i, [s.support for s in t.layout])
                   or i in T._resting_on(j, [s.support for s in t.layout]))
        if not stacked:
          a, b = t.layout[i], t.layout[j]
          assert not T._boxes_overlap((a.x, a.y), ext[i], (b.x, b.y), ext[j], 0.0), t.id


def test_neighbour_distances_match_the_published_spacing(ts):
  nearest = []
  for t in ts:
    for i, a in enumerate(t.layout):
      d = [math.hypot(a.x - b.x, a.y - b.y) for j, b in enumerate(t.layout)
           if j != i and (a.x, a.y) != (b.x, b.y)]
      if d:
        nearest.append(min(d))
  assert 0.15 <= np.median(nearest) <= 0.23


def test_dining_rules_fork_left_knife_right():
  t = T.get_template("dining_000")
  assert t.categories == ("plate", "fork", "knife")
  fork = T.relation_of(t.layout, 1, 0)
  knife = T.relation_of(t.layout, 2, 0)
  assert fork.kind == "left" and 0.15 <= fork.distance <= 0.21
  assert knife.kind == "right" and knife.distance == pytest.approx(0.20, abs=1e-3)
  # the table's "left" is +y
  assert t.layout[1].y > t.layout[0].y > t.layout[2].y


def test_on_pairs_of_the_rules():
  cats = {(t.layout[r.a].category, t.layout[r.b].category)
          for t in T.all_templates() for r in t.relations if r.kind == "on"}
  for pair in [("bowl", "plate"), ("fruit", "plate"), ("cup", "coaster"),
               ("soap", "soap_dish"), ("book", "book")]:
    assert pair in cats


def test_realise_errors():
  fp = lambda c: (0.3, 0.3)  # noqa: E731
  with pytest.raises(T.TemplateError, match="does not fit"):
    T.realise([recipes._e("a")] + [recipes._e("a", "right", k) for k in range(4)], fp)
  with pytest.raises(T.TemplateError, match="unknown relation"):
    T.realise([recipes._e("a"), recipes._e("b", "above", 0)], fp)
  with pytest.raises(T.TemplateError, match="unknown environment"):
    T.templates_for("kitchen")


def test_realise_raises_distance_to_clearance():
  fp = {"a": (0.2, 0.2), "b": (0.1, 0.1)}.get
  layout = T.realise([recipes._e("a"), recipes._e("b", "left", 0, 0.05)], fp)
  # 0.1 + 0.05 half widths + GAP
  assert layout[1].y - layout[0].y == pytest.approx(0.15 + T.GAP, abs=1e-4)
  assert T.inverse("left-front") == "right-behind" and T.inverse("on") == "under"
