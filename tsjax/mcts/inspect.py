"""Looking at a searched tree: visits and values per depth, branches, their images.

These read a batched ``tsjax.mcts.Tree`` (the search's output) on the host, one tree ``b``
at a time, for plots and the search-tree notebook; nothing here runs inside the search.
``prior_top_actions`` reads a prior's logits at the observed state, where ``MASKED`` marks
an invalid action.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import camera, dynamics
from tsjax.mcts.tree import NO_PARENT
from tsjax.types import Array, PatchScene

MASKED = -1e30  # logit of an invalid action


class BranchNode(NamedTuple):
  """One node along a branch of a searched tree."""

  node: int  # node index in the tree
  depth: int
  action: tuple[int, int, int, int] | None  # the move from the parent (None at the root)
  visits: int  # N(s, a) of the edge into the node (N(s) at the root)
  mean_value: float  # Q(s, a) / N(s, a) of that edge (NaN at the root)
  leaf_value: float  # the node's own (1 - λ)Ψ + λz when it was made
  poses: np.ndarray  # [N, 3] the node's state


def to_uint8(rgb) -> np.ndarray:
  """An image in [0, 1] (any shape) -> uint8 in [0, 255], rounded and clipped."""
  return np.asarray(np.clip(np.round(np.asarray(rgb, np.float32) * 255.0), 0, 255), np.uint8)


def _tree_row(tree, b: int):
  return jax.tree.map(lambda x: np.asarray(x[b]), tree)


def tree_summary(tree, b: int = 0) -> dict:
  """Visits and values per depth of tree ``b`` of a batched ``tsjax.mcts.Tree``.

  Returns:
    {"nodes": [per depth], "visits": [sum of N(s) per depth], "mean_value": [mean leaf
    value per depth], "mean_q": [visit-weighted mean Q(s, a)/N(s, a) of the edges into
    each depth], "root_visits": [C] N(root, a), "root_q": [C] Q/N of the root's edges},
    lists indexed by depth 0 .. max depth reached.
  """
  t = _tree_row(tree, b)
  used = t.parent != NO_PARENT
  used[0] = True
  depth = t.depth
  out = {"nodes": [], "visits": [], "mean_value": [], "mean_q": []}
  for d in range(int(depth[used].max()) + 1):
    at = used & (depth == d)
    out["nodes"].append(int(at.sum()))
    out["visits"].append(int(t.visits[at].sum()))
    out["mean_value"].append(float(t.value[at].mean()) if d else float("nan"))
    edge_n = t.child_visits[used & (depth == d - 1)] if d else np.zeros((0,))
    edge_q = t.child_value_sum[used & (depth == d - 1)] if d else np.zeros((0,))
    n = edge_n.sum()
    out["mean_q"].append(float(edge_q.sum() / n) if n else float("nan"))
  root_n = t.child_visits[0]
  out["root_visits"] = root_n.tolist()
  out["root_q"] = np.where(root_n > 0, t.child_value_sum[0] / np.maximum(root_n, 1),
                           np.nan).tolist()
  return out


def best_branch(tree, b: int = 0, first: int | None = None) -> list[BranchNode]:
  """The principal variation of tree ``b``: from the root (or from the root's candidate
  ``first``), the most visited expanded child at every node, down to a leaf."""
  t = _tree_row(tree, b)
  path = [BranchNode(0, 0, None, int(t.visits[0]), float("nan"), float(t.value[0]),
                     t.poses[0])]
  node, cand = 0, first
  while True:
    children = t.child_index[node]
    visits = np.where(children >= 0, t.child_visits[node], -1)
    if cand is None:
      if visits.max() <= 0:
        break
      cand = int(np.argmax(visits))
    child = int(children[cand])
    if child < 0:
      break
    n = int(t.child_visits[node, cand])
    path.append(BranchNode(child, int(t.depth[child]),
                           tuple(int(v) for v in t.child_action[node, cand]), n,
                           float(t.child_value_sum[node, cand] / max(n, 1)),
                           float(t.value[child]), t.poses[child]))
    node, cand = child, None
  return path


def top_branches(tree, b: int = 0, k: int = 3) -> list[list[BranchNode]]:
  """The ``best_branch`` through each of the root's ``k`` most visited candidates."""
  t = _tree_row(tree, b)
  visits = np.where(t.child_index[0] >= 0, t.child_visits[0], -1)
  order = [int(c) for c in np.argsort(-visits, kind="stable")[:k] if visits[c] > 0]
  return [best_branch(tree, b, c) for c in order]


def branch_images(scene: PatchScene, branches: Sequence[Sequence[BranchNode]],
                  score_fn: Callable[[Array, Array], Array],
                  grid: tuple[int, int] = camera.DEFAULT_GRID):
  """[(images [L, H, W, 3] uint8, Ψθ [L])] of the composites of each branch's states, all
  branches in one jitted call; ``score_fn(rgb [L, H, W, 3], mask [L, H, W]) -> [L]``."""
  poses = jnp.asarray(np.stack([n.poses for b in branches for n in b]))

  @jax.jit
  def paint_and_score(poses):
    rgb, mask = jax.vmap(lambda p: dynamics.composite(scene, p, None, grid))(poses)
    return rgb, score_fn(rgb, mask)

  rgb, psi = paint_and_score(poses)
  rgb, psi = to_uint8(rgb), np.asarray(psi)
  out, start = [], 0
  for b in branches:
    out.append((rgb[start:start + len(b)], psi[start:start + len(b)]))
    start += len(b)
  return out


def prior_top_actions(prior_fn: Callable[[PatchScene, Array], Array], scene: PatchScene,
                      k: int = 5):
  """The policy's ``k`` most likely valid actions at the observed state:
  [(action (o, row, col, bin), probability)].

  ``prior_fn(scenes [B..], poses [B, N, 3]) -> logits [B, N, Hg, Wg, R]`` is a prior of the
  search; a logit at or below ``MASKED / 2`` is an invalid action (probability 0)."""
  batched = jax.tree.map(lambda *xs: jnp.stack(xs), scene)
  logits = np.asarray(prior_fn(batched, batched.poses)[0], np.float64)
  flat = logits.reshape(-1)
  ok = flat > MASKED / 2
  p = np.zeros_like(flat)
  p[ok] = np.exp(flat[ok] - flat[ok].max())
  p /= p.sum()
  top = np.argsort(-p, kind="stable")[:k]
  return [(tuple(int(v) for v in np.unravel_index(i, logits.shape)), float(p[i]))
          for i in top if p[i] > 0]
