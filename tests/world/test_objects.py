"""The registry of the object kit: categories, environments, splits, sizes and frames, the
catalog, recolouring and scaling."""

import json
import math

import numpy as np
import pytest

from tsjax import names
from tsjax.world import objects, shapes

REQUIRED = (
    "plate bowl cup glass fork knife spoon fruit pitcher teapot can_drink book marker stapler "
    "scissors glue soap soap_dish cleanser lotion shampoo toothpaste remote mug laptop keyboard "
    "mouse pen toothbrush razor comb towel bottle magazine coaster candle").split()
# The published templates' vocabulary per environment (DESIGN.md).
PUBLISHED = {
    "dining": "fork knife plate glass bowl fruit cup spoon pitcher can_drink teapot",
    "coffee": "cup remote book can_drink teapot bowl glass",
    "office": "book marker cup stapler can_drink scissors glue",
    "bathroom": "soap_dish soap cleanser toothpaste lotion shampoo",
}
UTENSILS = ("fork", "knife", "spoon", "toothbrush", "pen", "comb")


def _aabb(inst):
  pts = np.concatenate([shapes.part_points(p) for p in inst.parts])
  return pts.min(0), pts.max(0)


def test_kit_has_the_required_categories_and_enough_instances():
  assert len(objects.CATEGORIES) >= 30
  assert set(REQUIRED) <= set(objects.CATEGORIES)
  for name in objects.CATEGORY_NAMES:
    assert name == name.lower() and name.replace("_", "").isalpha()
  total = sum(len(objects.instances(c)) for c in objects.CATEGORY_NAMES)
  assert total >= 150


def test_environments_hold_the_published_vocabulary():
  for env, words in PUBLISHED.items():
    assert set(words.split()) <= set(objects.ENVIRONMENTS[env]), env
  assert set(objects.ENVIRONMENTS["mixed"]) == set(objects.CATEGORIES)
  in_some_env = {c for e in names.BASE_ENVIRONMENTS for c in objects.ENVIRONMENTS[e]}
  assert in_some_env == set(objects.CATEGORIES)


def test_instances_are_deterministic():
  a = objects.instances("mug")
  objects.instances.cache_clear()
  b = objects.instances("mug")
  assert a == b and a is not b
  assert objects.get_instance("mug", 3) == a[3]
  assert len({i.parts for i in a}) == len(a)  # all distinct


def test_splits():
  for name in objects.CATEGORY_NAMES:
    insts = objects.instances(name)
    unseen = [i for i in insts if i.unseen]
    if name in objects.UNSEEN_CATEGORIES:
      assert len(unseen) == len(insts)
    else:
      assert 1 <= len(unseen) <= math.ceil(0.3 * len(insts))
      assert objects.split_instances(name, "train")
  assert set(objects.UNSEEN_CATEGORIES) == {"razor", "comb", "candle"}
  rng = np.random.default_rng(0)
  for _ in range(20):
    assert not objects.sample_instance(rng, "fork", "train").unseen
    assert objects.sample_instance(rng, "fork", "unseen").unseen
  with pytest.raises(objects.ObjectKitError, match="razor"):
    objects.sample_instance(rng, "razor", "train")
  assert "razor" not in objects.categories_for("bathroom", "train")
  assert "razor" in objects.categories_for("bathroom", "unseen")


def test_sizes_frames_and_masses():
  for name in objects.CATEGORY_NAMES:
    for inst in objects.instances(name):
      lo, hi = _aabb(inst)
      # Body frame: footprint centred on the origin, resting on z = 0, long axis along x.
      np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-5)
      assert abs(lo[2]) < 1e-6
      np.testing.assert_allclose(inst.footprint, hi[:2] - lo[:2], atol=2e-5)
      assert inst.height == pytest.approx(hi[2] - lo[2], abs=2e-5)
      assert inst.footprint[0] >= inst.footprint[1] - 1e-6, (name, inst.footprint)
      assert max(inst.footprint) <= objects.MAX_FOOTPRINT
      assert len(inst.parts) <= objects.MAX_PARTS
      assert 0.005 <= inst.mass <= 2.5, (name, inst.mass)
      if name in UTENSILS:
        assert inst.footprint[0] >= 0.13, (name, inst.footprint)
  assert objects.get_instance("laptop", 0).mass > 20 * objects.get_instance("pen", 0).mass


def test_catalog_is_json_and_ordered():
  cat = objects.catalog()
  assert [c["name"] for c in cat] == list(objects.CATEGORY_NAMES)
  back = json.loads(json.dumps(cat))
  assert back == cat
  assert sum(len(c["instances"]) for c in cat) >= 150
  assert back[objects.CATEGORY_NAMES.index("razor")]["unseen"] is True


def test_get_instance_errors():
  with pytest.raises(objects.ObjectKitError, match="frok"):
    objects.instances("frok")
  with pytest.raises(objects.ObjectKitError, match="no instance 99"):
    objects.get_instance("fork", 99)


def test_recolor_and_scale():
  mug = objects.get_instance("mug", 0)
  red = objects.recolor(mug, "red")
  assert red.parts[0].rgba[:3] == objects.COLORS["red"]
  handle = [p for p in red.parts if p.kind == "box"]
  assert all(p.rgba[:3] == objects.COLORS["red"] for p in handle)  # same colour as the body
  assert red.parts[1].rgba == mug.parts[1].rgba  # the coffee inside keeps its colour
  with pytest.raises(objects.ObjectKitError):
    objects.recolor(mug, "rouge")
  big = objects.scale_instance(mug, 1.1)
  assert big.footprint[0] == pytest.approx(1.1 * mug.footprint[0])
  assert big.mass == pytest.approx(1.331 * mug.mass)
  lo, hi = _aabb(big)
  np.testing.assert_allclose(hi[:2] - lo[:2], big.footprint, atol=2e-5)
