"""Tree inspection on a hand-built tree whose visits and values are worked out by hand.

The tree (C = 2 candidates, M = 5 slots, the last unused):

  root 0 (N = 4) --a0 (N 3, Q 2.1)--> node 1 (value 0.5) --a2 (N 2, Q 1.6)--> node 3 (0.8)
                 --a1 (N 1, Q 0.2)--> node 2 (value 0.2)

so node 3 was reached twice through node 1 (2 · 0.8 = 1.6), node 1 once on its own
(Q(root, a0) = 0.5 + 1.6 = 2.1), node 2 once.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax import dynamics
from tsjax.mcts import inspect
from tsjax.mcts import tree as tree_lib
from tsjax.types import PatchScene

A0, A1, A2 = (0, 1, 1, 0), (1, 2, 2, 1), (0, 0, 2, 1)
GRID, SIZE, P = (2, 3), (8, 12), 4


def _poses(*rows):
  return jnp.asarray(rows, jnp.int32)


ROOT_POSES = _poses((0, 0, 0), (1, 1, 0))


def _tree():
  """The tree of the module docstring, batched (B = 1)."""
  t = tree_lib.init(ROOT_POSES, 5, 2)
  none = jnp.zeros((2,), bool)
  t = tree_lib.set_candidates(t, 0, jnp.asarray([A0, A1]), jnp.ones((2,), bool), none,
                              False, 0.0, True)
  t = tree_lib.add_node(t, 1, 0, 0, _poses((1, 1, 0), (1, 1, 0)), True)
  t = tree_lib.set_candidates(t, 1, jnp.asarray([A2, A1]), jnp.ones((2,), bool), none,
                              False, 0.5, True)
  t = tree_lib.add_node(t, 2, 0, 1, _poses((0, 0, 0), (2, 2, 1)), True)
  t = tree_lib.set_candidates(t, 2, jnp.asarray([A0, A2]), jnp.ones((2,), bool), none,
                              False, 0.2, True)
  t = tree_lib.add_node(t, 3, 1, 0, _poses((0, 2, 1), (1, 1, 0)), True)
  t = tree_lib.set_candidates(t, 3, jnp.asarray([A0, A1]), jnp.ones((2,), bool), none,
                              False, 0.8, True)
  t = t._replace(
      visits=jnp.asarray([4, 3, 1, 2, 0], jnp.int32),
      child_visits=jnp.asarray([[3, 1], [2, 0], [0, 0], [0, 0], [0, 0]], jnp.int32),
      child_value_sum=jnp.asarray([[2.1, 0.2], [1.6, 0.0], [0, 0], [0, 0], [0, 0]],
                                  jnp.float32))
  return jax.tree.map(lambda x: x[None], t)


def test_tree_summary_counts_each_depth_and_leaves_out_unused_slots():
  s = inspect.tree_summary(_tree())
  assert s["nodes"] == [1, 2, 1]  # the unused slot 4 (depth 0) is not counted
  assert s["visits"] == [4, 4, 2]
  assert np.isnan(s["mean_value"][0])
  assert s["mean_value"][1:] == pytest.approx([(0.5 + 0.2) / 2, 0.8])
  assert np.isnan(s["mean_q"][0])
  assert s["mean_q"][1:] == pytest.approx([(2.1 + 0.2) / 4, 1.6 / 2])
  assert s["root_visits"] == [3, 1]
  assert s["root_q"] == pytest.approx([0.7, 0.2])


def test_best_and_top_branches_follow_the_most_visited_children():
  tree = _tree()
  best = inspect.best_branch(tree)
  assert [n.node for n in best] == [0, 1, 3]
  assert [n.action for n in best] == [None, A0, A2]
  assert [n.depth for n in best] == [0, 1, 2]
  assert [n.visits for n in best] == [4, 3, 2]
  assert np.isnan(best[0].mean_value)
  assert [n.mean_value for n in best[1:]] == pytest.approx([0.7, 0.8])
  assert [n.leaf_value for n in best] == pytest.approx([0.0, 0.5, 0.8])
  np.testing.assert_array_equal(best[2].poses, [(0, 2, 1), (1, 1, 0)])
  assert [n.node for n in inspect.best_branch(tree, first=1)] == [0, 2]
  top = inspect.top_branches(tree, k=3)  # only two candidates were visited
  assert [[n.node for n in b] for b in top] == [[0, 1, 3], [0, 2]]
  assert [[n.node for n in b] for b in inspect.top_branches(tree, k=1)] == [[0, 1, 3]]


def test_to_uint8_rounds_and_clips():
  got = inspect.to_uint8(np.asarray([0.0, 0.5, 1.0, -0.1, 1.2, 0.002, 0.998]))
  assert got.dtype == np.uint8
  assert got.tolist() == [0, 128, 255, 0, 255, 1, 254]  # 127.5 rounds to even


def _scene():
  """Two opaque square patches (red, green) over a grey table."""
  patches = np.zeros((2, 2, P, P, 4), np.float32)
  patches[0, ..., 0] = patches[1, ..., 1] = 1.0
  patches[..., 3] = 1.0
  return PatchScene(jnp.full(SIZE + (3,), 0.5, jnp.float32), jnp.asarray(patches),
                    jnp.ones((2,), bool), ROOT_POSES)


def test_branch_images_are_the_composites_of_each_branchs_states():
  scene, tree = _scene(), _tree()
  branches = inspect.top_branches(tree, k=2)
  red = lambda rgb, mask: rgb[..., 0].mean((-1, -2))
  out = inspect.branch_images(scene, branches, red, GRID)
  assert [len(images) for images, _ in out] == [3, 2]
  for (images, psi), branch in zip(out, branches):
    for image, score, node in zip(images, psi, branch):
      rgb, _ = dynamics.composite(scene, jnp.asarray(node.poses), None, GRID)
      np.testing.assert_array_equal(image, inspect.to_uint8(rgb))
      assert score == pytest.approx(float(red(rgb, None)), abs=1e-6)


def test_prior_top_actions_ranks_the_valid_actions_by_probability():
  """Three valid actions of logits log 1, log 2, log 3 (the rest MASKED): probabilities
  1/6, 2/6, 3/6."""
  valid = [((0, 0, 1, 0), 1.0), ((1, 1, 2, 1), 2.0), ((1, 0, 0, 0), 3.0)]

  def prior(scenes, poses):
    logits = np.full((poses.shape[0], 2) + GRID + (2,), inspect.MASKED, np.float32)
    for a, w in valid:
      logits[(slice(None),) + a] = np.log(w)
    return jnp.asarray(logits)

  top = inspect.prior_top_actions(prior, _scene(), k=2)
  assert [a for a, _ in top] == [(1, 0, 0, 0), (1, 1, 2, 1)]
  assert [p for _, p in top] == pytest.approx([3 / 6, 2 / 6])
  everything = inspect.prior_top_actions(prior, _scene(), k=10)  # only the valid ones
  assert [a for a, _ in everything] == [(1, 0, 0, 0), (1, 1, 2, 1), (0, 0, 1, 0)]
