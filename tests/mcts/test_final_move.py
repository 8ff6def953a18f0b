"""The move a searched tree plays, on hand-made trees: by visits, by mean value, by the best
state in a subtree (Eq. 1's argmax)."""

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import mcts
from tsjax.mcts import tree as tree_lib
from tsjax.types import ROOT


def test_root_move_by_visits_or_mean_value():
  t = jax.tree.map(np.array, jax.vmap(lambda q: tree_lib.init(q, 3, 4))(
      np.zeros((2, 2, 3), np.int32)))
  actions = np.arange(16, dtype=np.int32).reshape(4, 4)
  t.child_action[:, ROOT] = actions
  t.child_valid[0, ROOT] = [True, True, True, False]
  t.child_visits[:, ROOT] = [3, 5, 0, 9]
  t.child_value_sum[:, ROOT] = [2.7, 2.5, 0.0, 9.0]
  move = jax.jit(mcts.root_move, static_argnums=1)
  # Tree 0: candidate 3 is invalid; most visited valid is 1, best mean (0.9 vs 0.5) is 0.
  # Tree 1 has no valid candidate: no move.
  np.testing.assert_array_equal(np.asarray(move(t, "visits")), [actions[1], [mcts.NO_ACTION] * 4])
  np.testing.assert_array_equal(np.asarray(move(t, "value")), [actions[0], [mcts.NO_ACTION] * 4])


def test_root_moves_rank_the_candidates_best_first():
  """Tree 0 of the test above, by visits: 1 (5), 0 (3), 2 (0); 3 is invalid and last. By
  mean value only visited candidates are playable: 0 (0.9), 1 (0.5). Tied visits keep
  the earlier candidate first."""
  t = jax.tree.map(np.array, jax.vmap(lambda q: tree_lib.init(q, 3, 4))(
      np.zeros((2, 2, 3), np.int32)))
  actions = np.arange(16, dtype=np.int32).reshape(4, 4)
  t.child_action[:, ROOT] = actions
  t.child_valid[:, ROOT] = [[True, True, True, False], [True, True, True, True]]
  t.child_visits[:, ROOT] = [[3, 5, 0, 9], [2, 4, 4, 1]]
  t.child_value_sum[:, ROOT] = [2.7, 2.5, 0.0, 9.0]
  ranked = jax.jit(mcts.root_moves, static_argnums=1)
  got, ok = map(np.asarray, ranked(t, "visits"))
  np.testing.assert_array_equal(got[0], actions[[1, 0, 2, 3]])
  np.testing.assert_array_equal(ok[0], [True, True, True, False])
  np.testing.assert_array_equal(got[1], actions[[1, 2, 0, 3]])
  got, ok = map(np.asarray, ranked(t, "value"))
  np.testing.assert_array_equal(got[0, :2], actions[[0, 1]])
  np.testing.assert_array_equal(ok[0], [True, True, False, False])
  for mode in ("visits", "value"):
    np.testing.assert_array_equal(np.asarray(ranked(t, mode)[0])[:, 0],
                                  np.asarray(mcts.root_move(t, mode)))


def test_root_move_max_follows_the_best_state_in_a_subtree():
  """Root candidates 0 and 1 lead to nodes 1 and 2; node 2's child (node 3) holds the best
  leaf value in the tree, so "max" plays candidate 1 although candidate 0 is more visited
  and has the better mean."""
  t = jax.tree.map(np.array, jax.vmap(lambda q: tree_lib.init(q, 5, 2))(
      np.zeros((1, 2, 3), np.int32)))
  t.child_action[0, ROOT] = [[0, 1, 1, 0], [1, 2, 2, 1]]
  t.child_valid[0, ROOT] = True
  t.child_index[0, ROOT] = [1, 2]
  t.child_visits[0, ROOT] = [3, 2]
  t.child_value_sum[0, ROOT] = [2.4, 1.0]
  t.parent[0, 1:4] = [ROOT, ROOT, 2]
  t.child_index[0, 2, 0] = 3
  t.expanded[0, :4] = True
  t.value[0, :5] = [0.0, 0.8, 0.3, 0.9, 5.0]  # slot 4 was never made: it counts for nothing
  np.testing.assert_allclose(np.asarray(jax.jit(mcts.subtree_max)(t))[0, :4], [0.9, 0.8, 0.9, 0.9])
  move = jax.jit(mcts.root_move, static_argnums=1)
  np.testing.assert_array_equal(np.asarray(move(t, "visits"))[0], [0, 1, 1, 0])
  np.testing.assert_array_equal(np.asarray(move(t, "value"))[0], [0, 1, 1, 0])
  np.testing.assert_array_equal(np.asarray(move(t, "max"))[0], [1, 2, 2, 1])


def test_best_arrangement_is_the_argmax_of_eq_1_over_the_valid_candidates():
  values = jnp.asarray([[0.2, 0.9, 0.9, 0.95], [0.5, 0.1, 0.7, 0.7]])
  valid = jnp.asarray([[True, True, True, False], [False, True, True, True]])
  # Row 0: 0.95 is not valid, the first 0.9 wins; row 1: 0.5 is not valid, the first 0.7.
  assert mcts.best_arrangement(values, valid).tolist() == [1, 2]
