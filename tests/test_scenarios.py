"""Evaluation scenarios: deterministic from (seed, env, index), valid, per-environment."""

import numpy as np
import pytest

from tsjax import names
from tsjax import scenarios
from tsjax.world import bounds, objects, physics, templates


def _poses(scene):
  return [(o.instance.category, o.instance.instance_id, o.x, o.y, o.yaw) for o in scene.objects]


def test_deterministic_and_independent_of_order():
  cfg = scenarios.ScenarioConfig(settle=False)
  a = scenarios.scenario(3, "dining", 5, cfg)
  scenarios.scenario(3, "office", 0, cfg)  # other draws in between change nothing
  b = scenarios.scenario(3, "dining", 5, cfg)
  assert a.name == "dining-3-0005"
  assert _poses(a.scene) == _poses(b.scene)
  assert _poses(scenarios.scenario(4, "dining", 5, cfg).scene) != _poses(a.scene)
  assert _poses(scenarios.scenario(3, "dining", 6, cfg).scene) != _poses(a.scene)


@pytest.mark.parametrize("env", names.ENVIRONMENTS)
def test_valid_settled_scenes(env):
  cfg = scenarios.ScenarioConfig()
  for sc in scenarios.scenarios(0, env, 2, cfg):
    scene = sc.scene
    assert scene.environment == env
    assert cfg.min_objects <= len(scene.objects) <= cfg.max_objects
    assert bounds.off_workspace(scene) == []
    assert physics.overlapping_pairs(scene) == []
    for o in scene.objects:  # settled: resting on the table, orientation filled in
      assert o.quat is not None and abs(o.z) < 0.01
      assert -0.3 <= o.x <= 0.3 and -0.4 <= o.y <= 0.4
    cats = [o.instance.category for o in scene.objects]
    if env == "mixed":
      assert any(objects.CATEGORIES[c].unseen for c in cats) or any(
          o.instance.unseen for o in scene.objects)
    else:  # drawn from a held-out template of the environment
      val = [set(t.categories) for t in templates.templates_for(env, "val")]
      assert any(set(cats) <= v for v in val)


def test_mixed_spans_environments():
  cfg = scenarios.ScenarioConfig(settle=False)
  for i in range(5):
    cats = [o.instance.category for o in scenarios.scenario(0, "mixed", i, cfg).scene.objects]
    envs = {e for c in cats for e in objects.CATEGORIES[c].environments}
    assert len(envs) >= 2, cats


def test_poses_keep_margin_and_gap():
  rng = np.random.default_rng(0)
  insts = [objects.instances("plate")[0], objects.instances("bowl")[0],
           objects.instances("knife")[0]]
  cfg = scenarios.ScenarioConfig(margin=0.03, gap=0.04)
  placed = scenarios.draw_poses(rng, insts, cfg)
  polys = [physics.footprint_polygon(o) for o in placed]
  for p in polys:
    assert p[:, 0].min() >= -0.27 and p[:, 0].max() <= 0.27
    assert p[:, 1].min() >= -0.37 and p[:, 1].max() <= 0.37
  grown = [physics.footprint_polygon(o, 0.0199) for o in placed]
  assert not any(physics.polygons_intersect(grown[i], grown[j])
                 for i in range(3) for j in range(i + 1, 3))


def test_a_crowded_draw_is_placed_largest_first_when_the_drawn_order_finds_no_room():
  # Seed 6's mixed scenario 1: a candle, a banana, a 31 x 27 cm laptop, a soap dish and a
  # book. Placed in that order, the small ones leave the laptop no room in 20 layouts.
  cfg = scenarios.ScenarioConfig(settle=False)
  rng = scenarios.rng_for(6, "mixed", 1)
  insts = scenarios.draw_instances(rng, "mixed", scenarios.draw_categories(rng, "mixed", cfg))
  assert [i.category for i in insts] == ["candle", "fruit", "laptop", "soap_dish", "book"]
  assert all(scenarios.draw_poses(rng, insts, cfg) is None for _ in range(cfg.layouts))
  placed = scenarios.draw_poses(rng, insts, cfg, largest_first=True)
  assert [o.instance for o in placed] == list(insts)  # in the drawn order all the same
  sc = scenarios.scenario(6, "mixed", 1)
  assert bounds.off_workspace(sc.scene) == [] and physics.overlapping_pairs(sc.scene) == []
  # A draw that found room in the drawn order is what it was before the fallback existed.
  a = scenarios.scenario(0, "dining", 0, cfg)
  rng = scenarios.rng_for(0, "dining", 0)
  insts = scenarios.draw_instances(rng, "dining", scenarios.draw_categories(rng, "dining", cfg))
  assert _poses(a.scene) == [(o.instance.category, o.instance.instance_id, o.x, o.y, o.yaw)
                             for o in scenarios.draw_poses(rng, insts, cfg)]


def test_bad_input():
  with pytest.raises(scenarios.ScenarioError, match="unknown environment 'kitchen'"):
    scenarios.scenario(0, "kitchen", 0)
  with pytest.raises(scenarios.ScenarioError):
    scenarios.ScenarioConfig(min_objects=4, max_objects=2)
  big = [objects.instances("plate")[0]] * 12  # twelve plates cannot fit on the table
  assert scenarios.draw_poses(np.random.default_rng(0), big,
                              scenarios.ScenarioConfig(attempts=20)) is None
