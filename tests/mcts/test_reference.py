"""The sequential reference search: known answers, tree invariants, and every search option
either matched with the batched search or refused."""

import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_search import (DET, FAVOUR_TARGET, GRID, PARAMS, TARGET,  # noqa: E402
                         counting_score, crowding_prior, hashed_prior, jitted, make_scene,
                         stack, target_score)

from tsjax import dynamics, mcts  # noqa: E402
from tsjax.mcts.reference import IMPLEMENTED, reference_search  # noqa: E402
from tsjax.types import ROOT  # noqa: E402


def test_reference_finds_the_rewarded_move():
  scene = make_scene(0)
  config = mcts.SearchConfig(num_simulations=128, num_candidates=100, rollout_steps=0,
                             max_depth=1, grid=GRID)
  out = reference_search(scene, jax.random.PRNGKey(0), mcts.SearchParams(0.1, 0.0), config,
                         target_score(scene), FAVOUR_TARGET)
  np.testing.assert_array_equal(out.action, TARGET)
  assert out.visits.sum() == 128


def test_reference_tree_invariants_and_collisions():
  """Published-code rule: overlapping moves are candidates leading to terminal nodes of
  value 0. A node's visits equal its edge's; a node with candidates has visits = 1 + its
  edges' visits (a terminal node is revisited without edges)."""
  scene = make_scene(1, scale=1.5)
  config = mcts.SearchConfig(num_simulations=40, num_candidates=8, rollout_steps=1,
                             max_depth=3, terminal_on_collision=True, grid=GRID)
  out = reference_search(scene, jax.random.PRNGKey(2), mcts.SearchParams(0.5, 0.3), config,
                         counting_score, crowding_prior)
  t = out.tree
  made = np.nonzero(t["parent"] >= 0)[0]
  assert t["visits"][ROOT] == 40 == t["child_visits"][ROOT].sum()
  for node in made:
    if t["child_valid"][node].any():
      assert t["visits"][node] == 1 + t["child_visits"][node].sum()
    assert t["child_visits"][t["parent"][node], t["parent_candidate"][node]] == t["visits"][node]
  collided = made[t["child_collision"][t["parent"][made], t["parent_candidate"][made]]]
  assert collided.size > 0  # the case occurs
  assert (t["value"][collided] == 0).all() and t["terminal"][collided].all()
  # A collided edge's mean value is 0: every visit of it backed up 0.
  assert (t["child_value_sum"][t["parent"][collided], t["parent_candidate"][collided]] == 0).all()
  assert out.evaluations == len(made) - collided.size


def staying_prior(scenes, poses):
  """``hashed_prior`` with each object's own pose (cell and bin) raised by 5: the moves that
  leave an object where it is lead the candidates unless they are masked."""
  n = poses.shape[1]
  own = jax.vmap(lambda q: jnp.zeros((n,) + GRID + (2,)).at[
      jnp.arange(n), q[:, 0], q[:, 1], q[:, 2]].set(5.0))(poses)
  return hashed_prior(scenes, poses) + own


def with_hands(scene):
  """``scene`` with hands: each footprint shifted 3 pixels along the columns (fingers
  beside the object), and none for object 0 (no feasible grasp, so no move)."""
  feet = np.asarray(dynamics.covers(scene.patches))
  hands = np.roll(feet, 3, axis=-1)
  hands[0] = False
  return scene._replace(hands=jnp.asarray(hands))


# Each option with a prior under which it changes the deterministic tree of ``make_scene(1)``
# (asserted), so a reference that ignored it could not match the batched search.
OPTIONS = {
    "allow_noop": ({"allow_noop": False}, staying_prior),
    "clearance": ({"clearance": 1}, crowding_prior),
    "hand_check": ({"hand_check": True}, crowding_prior),
    "root_samples": ({"root_samples": 24}, hashed_prior),
    "final_move_value": ({"final_move": "value"}, hashed_prior),
    "leaf_value_score": ({"leaf_value": "score"}, hashed_prior),
    "leaf_value_binary": ({"leaf_value": "binary", "xi": 0.115}, hashed_prior),
}
TREE_FIELDS = ("child_action", "child_valid", "child_collision", "child_index",
               "child_visits", "poses", "terminal")


@pytest.mark.parametrize("name", OPTIONS)
def test_reference_matches_the_batched_search_with_each_option(name):
  options, prior = OPTIONS[name]
  scene = make_scene(1)
  if name == "hand_check":
    scene = with_hands(scene)
  config = dataclasses.replace(DET, **options)
  plain = dataclasses.replace(DET, xi=config.xi)
  out = jitted(config, counting_score, prior)(stack([scene]), jax.random.PRNGKey(0), PARAMS)
  ref = reference_search(scene, jax.random.PRNGKey(1), PARAMS, config, counting_score, prior)
  for field in TREE_FIELDS:
    np.testing.assert_array_equal(np.asarray(getattr(out.tree, field)[0]), ref.tree[field],
                                  err_msg=field)
  np.testing.assert_allclose(np.asarray(out.tree.child_value_sum[0]),
                             ref.tree["child_value_sum"], rtol=1e-6)
  np.testing.assert_array_equal(np.asarray(out.action[0]), ref.action)
  # The option matters here: the reference without it builds or plays something else.
  base = reference_search(scene, jax.random.PRNGKey(1), PARAMS, plain, counting_score, prior)
  changed = [f for f in TREE_FIELDS + ("child_value_sum",)
             if not np.array_equal(base.tree[f], ref.tree[f])]
  assert changed or not np.array_equal(base.action, ref.action), name


def test_reference_runs_one_leaf_per_simulation_whatever_w_is():
  """``leaves_per_step`` is the batched search's batching; the reference (the benchmark's
  sequential baseline) builds the W = 1 tree for any W."""
  scene = make_scene(2)
  one = reference_search(scene, jax.random.PRNGKey(1), PARAMS, DET, counting_score,
                         hashed_prior)
  four = reference_search(scene, jax.random.PRNGKey(1), PARAMS,
                          dataclasses.replace(DET, leaves_per_step=4), counting_score,
                          hashed_prior)
  for field in TREE_FIELDS + ("child_value_sum", "value"):
    np.testing.assert_array_equal(one.tree[field], four.tree[field], err_msg=field)
  np.testing.assert_array_equal(one.action, four.action)


@dataclasses.dataclass(frozen=True)
class _WithAnotherOption(mcts.SearchConfig):
  """A search config with a field the reference does not implement."""

  widening: float = 0.0


def test_reference_refuses_what_it_does_not_implement():
  scene = make_scene(0)
  config = _WithAnotherOption(num_simulations=4, num_candidates=3, rollout_steps=0,
                              max_depth=1, grid=GRID, widening=0.5)
  run = lambda cfg: reference_search(scene, jax.random.PRNGKey(0), PARAMS, cfg,
                                     counting_score, hashed_prior)
  with pytest.raises(mcts.SearchConfigError,
                     match=r"^reference_search does not implement widening=0\.5$"):
    run(config)
  assert run(dataclasses.replace(config, widening=0.0)).visits.sum() == 4  # at its default
  with pytest.raises(mcts.SearchConfigError, match=r"^root_samples=3 must be 0 or in"):
    run(dataclasses.replace(config, widening=0.0, root_samples=3))  # as ``search`` refuses
  fields = {f.name for f in dataclasses.fields(mcts.SearchConfig)}
  assert set(IMPLEMENTED) <= fields, set(IMPLEMENTED) - fields
