"""A node's candidate moves (paper §V-C, expansion): which of the N × Hg × Wg × R actions
a state allows (``action_masks``), C of them drawn without replacement from the prior's
softmax (Gumbel top-k, ``draw_candidates``), the root's wider draw ranked by the score of
its successors (``rank_candidates``), and the rollouts' single draws (``sample_action``).
One node at a time; ``search`` vmaps them over trees and nodes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from tsjax import validity
from tsjax.config.search import SearchConfig
from tsjax.mcts.tree import NO_ACTION
from tsjax.types import Array, PatchScene


class Candidates(NamedTuple):
  """C candidate moves of one node."""
  action: Array  # [C, 4] int32
  valid: Array  # [C] bool
  collision: Array  # [C] bool
  terminal: Array  # [] bool


def decode_action(index: Array, shape: tuple[int, int, int, int]) -> Array:
  """Flat index into logits [N, Hg, Wg, R] -> action [..., 4] (object, row, col, bin)."""
  return jnp.stack(jnp.unravel_index(index, shape), -1).astype(jnp.int32)


def action_masks(scene: PatchScene, fp: validity.Footprints, poses: Array,
                 grid: tuple[int, int], allow_noop: bool = True) -> tuple[Array, Array]:
  """(valid, in_workspace), both [N, Hg, Wg, R] bool, of one state; without
  ``allow_noop`` an object's move to its own pose (cell and bin) is not valid."""
  ws = validity.in_workspace(scene, fp)
  valid = ws & ~validity.collisions(scene, poses, fp, grid)
  if not allow_noop:
    n = valid.shape[0]
    at = jnp.zeros_like(valid).at[jnp.arange(n), poses[:, 0], poses[:, 1], poses[:, 2]].set(
        True)
    valid = valid & ~at
  return valid, ws


def draw_candidates(key: Array, logits: Array, valid: Array, workspace: Array,
                    config: SearchConfig, live: Array | None = None) -> Candidates:
  """C actions without replacement from softmax(logits) over the allowed actions, in
  order of their Gumbel-perturbed logits (Gumbel top-k); one node.

  Args:
    key: consumed.
    logits: [N, Hg, Wg, R] prior logits.
    valid: [N, Hg, Wg, R] collision-free actions inside the workspace.
    workspace: [N, Hg, Wg, R] actions inside the workspace (used as the allowed set with
      ``terminal_on_collision``).
    live: [] int32 C' <= C: only the first C' candidates exist (``live_only``); the first C'
      of C draws are the C' draws of a config with C' candidates (``top_k`` is sorted, the
      lower index first among equals). None: all C.
  """
  allowed = workspace if config.terminal_on_collision else valid
  masked = jnp.where(allowed, logits, -jnp.inf).reshape(-1)
  if not config.deterministic:
    masked = masked + jax.random.gumbel(key, masked.shape)
  top, index = jax.lax.top_k(masked, config.num_candidates)
  ok = top > -jnp.inf
  action = jnp.where(ok[:, None], decode_action(index, logits.shape), NO_ACTION)
  collision = ok & ~valid.reshape(-1)[index]
  return live_only(Candidates(action, ok, collision, ~jnp.any(allowed)), live)


def live_only(cands: Candidates, live: Array | None) -> Candidates:
  """Candidates [C] of one node with those from index ``live`` on removed (None: all)."""
  if live is None:
    return cands
  on = jnp.arange(cands.valid.shape[0]) < live
  return Candidates(jnp.where(on[:, None], cands.action, NO_ACTION), cands.valid & on,
                     cands.collision & on, cands.terminal)


def rank_candidates(cands: Candidates, psi: Array, keep: int,
                    live: Array | None = None) -> Candidates:
  """The ``keep`` candidates of highest Ψθ of their successor (``psi`` [S]) among the S of
  one node, best first; colliding and missing ones rank last (a collision scores 0 as a
  terminal node would). ``live`` [] int32 <= keep: only the first ``live`` of them exist
  (the ``live`` best, as ``keep = live`` ranks them; None: all)."""
  usable = cands.valid & ~cands.collision
  rank = jnp.where(usable, psi, jnp.where(cands.valid, -1.0, -2.0))
  _, index = jax.lax.top_k(rank, keep)
  return live_only(Candidates(cands.action[index], cands.valid[index], cands.collision[index],
                           cands.terminal), live)


def sample_action(key: Array, logits: Array, valid: Array,
                  deterministic: bool) -> tuple[Array, Array]:
  """One action from softmax(logits) over ``valid`` [N, Hg, Wg, R] (its argmax if
  deterministic); returns (action [4], any valid [])."""
  masked = jnp.where(valid, logits, -jnp.inf).reshape(-1)
  if not deterministic:
    masked = masked + jax.random.gumbel(key, masked.shape)
  return decode_action(jnp.argmax(masked), logits.shape), jnp.any(valid)
