"""The preallocated search tree (after google-deepmind/mctx's ``Tree``).

A tree has M = K + 1 node slots; node i is created by simulation i (the root is node 0),
so no allocation happens during a search. A slot that a simulation did not need (it ended
at a terminal node, or at one made earlier in the same step) keeps ``parent == NO_PARENT``.
A node stores only its state (object poses) — never an image — and a fixed list of C
candidate actions drawn from the prior when the node is made; an edge (node, candidate)
carries the visit count N(s, a) and the summed value Q(s, a) of the paper's Eq. 9.

Fields are shown with the batch dimension B of a batch of trees; the helpers below take
one tree (no B) and are vmapped by the search.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from tsjax.types import ROOT, UNEXPANDED, Array

NO_PARENT = -1  # parent of the root and of unused node slots
NO_ACTION = -1  # every entry of an action that does not exist (a terminal root's move)


class Tree(NamedTuple):
  """A batch of search trees (paper §V-C; DESIGN "State, actions and the tree")."""

  poses: Array  # [B, M, N, 3] int32 state of each node: (grid row, grid col, rotation bin)
  parent: Array  # [B, M] int32 parent node, NO_PARENT for the root and unused slots
  parent_candidate: Array  # [B, M] int32 index of the edge from the parent, -1 for the root
  depth: Array  # [B, M] int32 moves from the root
  visits: Array  # [B, M] int32 N(s): simulations that passed through or ended at the node
  value: Array  # [B, M] float32 the node's leaf value (1 - λ)Ψ + λz, set when it is made
  expanded: Array  # [B, M] bool evaluated and given its candidates
  terminal: Array  # [B, M] bool no valid action (or reached by a collision)
  child_action: Array  # [B, M, C, 4] int32 candidate actions (object, row, col, bin)
  child_valid: Array  # [B, M, C] bool the candidate exists (fewer valid actions than C)
  child_collision: Array  # [B, M, C] bool the candidate collides (terminal_on_collision)
  child_index: Array  # [B, M, C] int32 child node, UNEXPANDED (-1) until made
  child_visits: Array  # [B, M, C] int32 N(s, a)
  child_value_sum: Array  # [B, M, C] float32 Q(s, a), the summed backed-up values

  @property
  def num_nodes(self) -> int:
    return self.parent.shape[-1]

  @property
  def num_candidates(self) -> int:
    return self.child_index.shape[-1]


def init(root_poses: Array, num_nodes: int, num_candidates: int) -> Tree:
  """An empty tree (ONE tree) whose root holds ``root_poses [N, 3]``; the root is not
  expanded yet (see ``set_candidates``)."""
  m, c = num_nodes, num_candidates
  n = root_poses.shape[0]
  return Tree(
      poses=jnp.zeros((m, n, 3), jnp.int32).at[ROOT].set(root_poses.astype(jnp.int32)),
      parent=jnp.full((m,), NO_PARENT, jnp.int32),
      parent_candidate=jnp.full((m,), -1, jnp.int32),
      depth=jnp.zeros((m,), jnp.int32),
      visits=jnp.zeros((m,), jnp.int32),
      value=jnp.zeros((m,), jnp.float32),
      expanded=jnp.zeros((m,), bool),
      terminal=jnp.zeros((m,), bool),
      child_action=jnp.full((m, c, 4), NO_ACTION, jnp.int32),
      child_valid=jnp.zeros((m, c), bool),
      child_collision=jnp.zeros((m, c), bool),
      child_index=jnp.full((m, c), UNEXPANDED, jnp.int32),
      child_visits=jnp.zeros((m, c), jnp.int32),
      child_value_sum=jnp.zeros((m, c), jnp.float32),
  )


def _drop(index: Array, ok: Array, size: int) -> Array:
  """``index`` where ``ok``, else an out-of-range index that ``mode="drop"`` ignores."""
  return jnp.where(ok, index, size)


def add_node(tree: Tree, index: Array, parent: Array, candidate: Array, poses: Array,
             ok: Array) -> Tree:
  """Link a new node ``index`` (state ``poses [N, 3]``) under edge (parent, candidate),
  with its first visit; does nothing where ``ok`` is False."""
  m = tree.num_nodes
  i = _drop(index, ok, m)
  return tree._replace(
      poses=tree.poses.at[i].set(poses, mode="drop"),
      parent=tree.parent.at[i].set(parent, mode="drop"),
      parent_candidate=tree.parent_candidate.at[i].set(candidate, mode="drop"),
      depth=tree.depth.at[i].set(tree.depth[parent] + 1, mode="drop"),
      child_index=tree.child_index.at[_drop(parent, ok, m), candidate].set(index, mode="drop"),
  )


def set_candidates(tree: Tree, node: Array, actions: Array, valid: Array, collision: Array,
                   terminal: Array, value: Array, ok: Array) -> Tree:
  """Store an evaluated node: its candidates ``actions [C, 4]`` / ``valid [C]`` /
  ``collision [C]``, terminal flag and leaf value; does nothing where ``ok`` is False."""
  i = _drop(node, ok, tree.num_nodes)
  return tree._replace(
      child_action=tree.child_action.at[i].set(actions, mode="drop"),
      child_valid=tree.child_valid.at[i].set(valid & ~jnp.asarray(terminal)[..., None],
                                             mode="drop"),
      child_collision=tree.child_collision.at[i].set(collision, mode="drop"),
      terminal=tree.terminal.at[i].set(terminal, mode="drop"),
      value=tree.value.at[i].set(value, mode="drop"),
      expanded=tree.expanded.at[i].set(True, mode="drop"),
  )


def add_visits(tree: Tree, path_nodes: Array, path_candidates: Array, leaf: Array) -> Tree:
  """One visit on every edge of a path (``path_nodes [D]``, -1 past its end) and on its
  leaf: the virtual loss of a selection still waiting for its value."""
  m = tree.num_nodes
  on = path_nodes >= 0
  nodes = _drop(path_nodes, on, m)
  return tree._replace(
      child_visits=tree.child_visits.at[nodes, path_candidates].add(1, mode="drop"),
      visits=tree.visits.at[nodes].add(1, mode="drop").at[leaf].add(1),
  )


def add_value(tree: Tree, path_nodes: Array, path_candidates: Array, value: Array) -> Tree:
  """Backup (paper Eq. 9): Q(s, a) += value on every edge of the path; the visits were
  counted when the path was selected (``add_visits``)."""
  on = path_nodes >= 0
  nodes = _drop(path_nodes, on, tree.num_nodes)
  return tree._replace(child_value_sum=tree.child_value_sum.at[nodes, path_candidates].add(
      jnp.broadcast_to(value, path_nodes.shape), mode="drop"))
