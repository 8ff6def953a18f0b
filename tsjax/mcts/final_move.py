"""The move a searched tree plays: the root's most visited candidate (the paper), the one of
best mean value (the published code), or the one whose subtree holds the tidiest state
found (``subtree_max``, the paper's objective Eq. 1 as ``best_arrangement``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from tsjax import names
from tsjax.config.search import SearchConfigError
from tsjax.mcts import tree as tree_lib
from tsjax.mcts.tree import NO_ACTION, Tree
from tsjax.types import ROOT, Array


def subtree_max(trees: Tree) -> Array:
  """[B, M] the highest leaf value in each node's subtree (the node included); -inf for
  unused slots. A node is made after its parent (a higher index), so one pass from the
  last slot to the first carries every node's best up to its parent."""
  m = trees.num_nodes
  made = trees.parent != tree_lib.NO_PARENT
  made = made.at[:, ROOT].set(True)
  best = jnp.where(made & trees.expanded, trees.value, -jnp.inf)

  def one(best, parent):
    def body(k, best):
      i = m - 1 - k
      p = parent[i]
      return best.at[jnp.where(p >= 0, p, m)].max(best[i], mode="drop")
    return jax.lax.fori_loop(0, m - 1, body, best)

  return jax.vmap(one)(best, trees.parent)


def best_arrangement(values: Array, valid: Array) -> Array:
  """The paper's objective, Eq. 1, P* = argmax_P Ψ(O, P), over the arrangements at hand.

  Args:
    values: [..., C] Ψ of C candidate arrangements (e.g. the best leaf value below each of
      the root's candidates, ``subtree_max``).
    valid: [..., C] bool, the candidates that may be played.

  Returns:
    [...] int32 index of the tidiest valid candidate (the earliest among equals).
  """
  return jnp.argmax(jnp.where(valid, values, -jnp.inf), -1)


def root_move(trees: Tree, final_move: str = "visits") -> Array:
  """The move to play from searched trees [B, ...]: the root's most visited valid
  candidate ("visits", the paper), the one of best mean value among those visited
  ("value", the published code), or the one whose subtree holds the highest leaf value
  ("max", ``subtree_max``); the earliest candidate among equals; NO_ACTION where the
  root has no valid candidate.

  Returns:
    [B, 4] int32.
  """
  visits = trees.child_visits[:, ROOT]
  ok = trees.child_valid[:, ROOT]
  if final_move == "visits":
    pick = jnp.argmax(jnp.where(ok, visits, -1), -1)
  elif final_move == "value":
    mean = trees.child_value_sum[:, ROOT] / jnp.maximum(visits, 1)
    pick = jnp.argmax(jnp.where(ok & (visits > 0), mean, -jnp.inf), -1)
  elif final_move == "max":
    child = trees.child_index[:, ROOT]  # [B, C]
    best = jnp.take_along_axis(subtree_max(trees), jnp.maximum(child, 0), 1)
    pick = best_arrangement(best, ok & (child >= 0))
  else:
    raise SearchConfigError(f"final_move={final_move!r} is not one of {names.FINAL_MOVES}")
  action = jnp.take_along_axis(trees.child_action[:, ROOT], pick[:, None, None], 1)[:, 0]
  return jnp.where(jnp.any(ok, -1)[:, None], action, NO_ACTION)
