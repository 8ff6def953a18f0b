"""The sequential reference search: known answers and tree invariants."""

import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from test_search import (FAVOUR_TARGET, GRID, TARGET, counting_score,  # noqa: E402
                         crowding_prior, make_scene, target_score)

from tsjax import mcts  # noqa: E402
from tsjax.mcts.reference import reference_search  # noqa: E402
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
