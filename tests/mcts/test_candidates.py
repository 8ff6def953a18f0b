"""A node's candidates: the root's wide draw ranked by the score of its successors."""

import jax.numpy as jnp
import numpy as np

from tsjax.mcts.candidates import Candidates, rank_candidates


def test_rank_candidates_puts_collisions_and_gaps_last():
  cands = Candidates(
      action=jnp.arange(16, dtype=jnp.int32).reshape(4, 4),
      valid=jnp.array([True, True, True, False]),
      collision=jnp.array([False, True, False, False]), terminal=jnp.array(False))
  out = rank_candidates(cands, jnp.array([0.2, 0.9, 0.5, 0.99]), 3)
  np.testing.assert_array_equal(np.asarray(out.action)[:, 0], [8, 0, 4])
  np.testing.assert_array_equal(np.asarray(out.collision), [False, False, True])
