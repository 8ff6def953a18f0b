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


def root_moves(trees: Tree, final_move: str = "visits") -> tuple[Array, Array]:
  """The root's candidates of searched trees [B, ...], best first by ``final_move``'s
  measure (``root_move``; the earlier candidate among equals).

  Returns:
    (actions [B, C, 4] int32, playable [B, C] bool): a candidate is playable where
    ``root_move`` could pick it (valid; visited for "value", expanded for "max").
  """
  visits = trees.child_visits[:, ROOT]
  ok = trees.child_valid[:, ROOT]
  if final_move == "visits":
    key = jnp.where(ok, visits, -1).astype(jnp.float32)
  elif final_move == "value":
    mean = trees.child_value_sum[:, ROOT] / jnp.maximum(visits, 1)
    ok = ok & (visits > 0)
    key = jnp.where(ok, mean, -jnp.inf)
  elif final_move == "max":
    child = trees.child_index[:, ROOT]  # [B, C]
    best = jnp.take_along_axis(subtree_max(trees), jnp.maximum(child, 0), 1)
    ok = ok & (child >= 0)
    key = jnp.where(ok, best, -jnp.inf)
  else:
    raise SearchConfigError(f"final_move={final_move!r} is not one of {names.FINAL_MOVES}")
  order = jnp.argsort(-key, axis=-1, stable=True)
  actions = jnp.take_along_axis(trees.child_action[:, ROOT], order[..., None], 1)
  return actions, jnp.take_along_axis(ok, order, 1)


def root_move(trees: Tree, final_move: str = "visits") -> Array:
  """The move to play from searched trees [B, ...]: the root's most visited valid
  candidate ("visits", the paper), the one of best mean value among those visited
  ("value", the published code), or the one whose subtree holds the highest leaf value
  ("max", ``subtree_max``); the earliest candidate among equals; NO_ACTION where the
  root has no valid candidate.

  Returns:
    [B, 4] int32.
  """
  actions, ok = root_moves(trees, final_move)
  return jnp.where(jnp.any(ok, -1)[:, None], actions[:, 0], NO_ACTION)
