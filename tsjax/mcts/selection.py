"""Selection: the paper's UCT (Eq. 8) and the descent from the root to a leaf.

``U(s, a) = Q(s, a) / N(s, a) + c · sqrt(2 · ln N(s) / N(s, a))`` with Q the summed value
of the edge. A node's unexpanded candidates are taken before any UCT comparison, in
candidate (prior) order, so UCT only ever compares edges with N(s, a) >= 1; the arithmetic
is still guarded so that a zero count gives no NaN.

All functions take ONE tree (see ``tree.py``); the search vmaps them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from tsjax.mcts.tree import Tree
from tsjax.types import ROOT, UNEXPANDED, Array


def uct(value_sum: Array, visits: Array, node_visits: Array, c: Array) -> Array:
  """Eq. 8 for every candidate of one node.

  Args:
    value_sum: [C] float32 Q(s, a).
    visits: [C] int32 N(s, a).
    node_visits: [] int32 N(s).
    c: [] float exploration constant.

  Returns:
    [C] float32 U(s, a); finite for every input (a zero count is treated as one).
  """
  n = jnp.maximum(visits, 1).astype(jnp.float32)
  log_n = jnp.log(jnp.maximum(node_visits, 1).astype(jnp.float32))
  return value_sum / n + c * jnp.sqrt(2.0 * log_n / n)


def select_candidate(tree: Tree, node: Array, c: Array) -> tuple[Array, Array]:
  """The candidate to follow from ``node``: its first unexpanded valid candidate if any
  (``fresh``), else the valid candidate of highest UCT (the first of equals).

  Returns:
    (candidate [] int32, fresh [] bool).
  """
  valid = tree.child_valid[node]
  unexpanded = valid & (tree.child_index[node] == UNEXPANDED)
  fresh = jnp.any(unexpanded)
  scores = uct(tree.child_value_sum[node], tree.child_visits[node], tree.visits[node], c)
  best = jnp.argmax(jnp.where(valid, scores, -jnp.inf))
  return jnp.where(fresh, jnp.argmax(unexpanded), best).astype(jnp.int32), fresh


class Selection(NamedTuple):
  """Where one simulation's descent ended (one tree)."""

  node: Array  # [] int32 the parent of the new node if ``fresh``, else the leaf reached
  candidate: Array  # [] int32 the edge to expand from ``node`` (meaningful if ``fresh``)
  fresh: Array  # [] bool the descent ended on an unexpanded edge (a node is to be made)
  path_nodes: Array  # [D] int32 nodes of the edges traversed (incl. the fresh one), -1 after
  path_candidates: Array  # [D] int32 their candidate indices


def select(tree: Tree, c: Array, max_depth: int) -> Selection:
  """Descend from the root (paper §V-C, Selection) until an unexpanded edge, or a node
  that cannot be extended: terminal, at ``max_depth``, or made earlier in this step and
  not yet evaluated (W > 1). ``max_depth`` (static) bounds the path length."""

  def cond(s):
    return ~s[-1]

  def body(s):
    node, length, nodes, cands, _, _, _ = s
    stop = ~tree.expanded[node] | ~jnp.any(tree.child_valid[node])
    cand, fresh = select_candidate(tree, node, c)
    at = jnp.where(stop, max_depth, length)  # out of range -> dropped
    nodes = nodes.at[at].set(node, mode="drop")
    cands = cands.at[at].set(cand, mode="drop")
    done = stop | fresh
    nxt = jnp.where(done, node, tree.child_index[node, cand])
    return (nxt, length + (~stop).astype(jnp.int32), nodes, cands, cand, ~stop & fresh, done)

  init = (jnp.int32(ROOT), jnp.int32(0), jnp.full((max_depth,), -1, jnp.int32),
          jnp.zeros((max_depth,), jnp.int32), jnp.int32(0), jnp.bool_(False), jnp.bool_(False))
  node, _, nodes, cands, cand, fresh, _ = jax.lax.while_loop(cond, body, init)
  return Selection(node, cand, fresh, nodes, cands)
