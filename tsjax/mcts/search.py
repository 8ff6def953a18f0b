"""Batched TSMCTS (paper §V-C): B trees searched at once, W leaves per tree per step.

One simulation step, for all B trees together:
  1. Selection (``selection.select``, vmapped over trees, W times in turn): each descent
     counts a visit on its path at once (a virtual loss: the value arrives later), so the
     W descents of a tree spread out; a descent that ends on an unexpanded edge makes node
     ``1 + step · W + w`` with the patch-shift dynamics.
  2. Evaluation of the B·W leaves in single network calls: Ψθ of the leaf image, and z = 1
     iff a ``rollout_steps`` rollout of ``rollout_fn`` ends with Ψθ >= ξ; the leaf value is
     (1 - λ)·Ψθ + λ·z (Eq. 9). New nodes draw C candidate actions without replacement from
     the prior's softmax over their valid actions (Gumbel top-k, ``candidates``).
  3. Backup: the value is added to Q(s, a) of every edge on each path.
K simulations are K / W such steps in a ``lax.fori_loop``. The move played is the root's
most visited candidate (or, as options, the one of best mean value, or the one whose
subtree holds the best state the search found: ``final_move``).

``c`` and ``λ`` are traced (``SearchParams``), so a sweep over them is one vmapped call, or
one batch whose trees each carry their own; so are a tree's simulation budget K_b and its
number of live candidates C_b, inside a tree preallocated for the config's K and C (a tree
stops expanding at its own budget, and its candidates past C_b are masked), so a sweep over
K is one batch too. Every shape is fixed by the static ``SearchConfig``. Nothing here is
jitted: jit ``search`` with the config and the three functions bound (e.g.
``functools.partial``).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from tsjax import dynamics, names, validity
from tsjax.config.search import SearchConfig, SearchConfigError
from tsjax.mcts import selection, tree as tree_lib
from tsjax.mcts.candidates import (Candidates, action_masks, draw_candidates, rank_candidates,
                                   sample_action)
from tsjax.mcts.final_move import root_move
from tsjax.mcts.tree import Tree
from tsjax.types import ROOT, Array, PatchScene

ScoreFn = Callable[[Array, Array], Array]  # (rgb [B,H,W_,3] in [0,1], mask [B,H,W_]) -> [B]
PolicyFn = Callable[[PatchScene, Array], Array]  # (scenes [B], poses [B,N,3]) -> [B,N,Hg,Wg,R]

LEAF_VALUES = ("mixed", "score", "binary")


class SearchParams(NamedTuple):
  """Traced search parameters: scalars shared by every tree, or [B] arrays, one per tree of
  ``search_trees`` (or vmap over them for a sweep).

  ``simulations`` and ``candidates`` bound a tree below the config's shapes: tree b runs
  ``simulations[b]`` simulations (a multiple of ``leaves_per_step``, at most
  ``num_simulations``) and keeps ``candidates[b]`` candidates per node (at most
  ``num_candidates``), and plays exactly as a search whose config has those numbers with
  the same key. None: the config's.
  """

  c: Array | float = 1.0  # UCT exploration constant (Eq. 8)
  lam: Array | float = 0.3  # λ, weight of the rollout outcome z in the leaf value (Eq. 9)
  simulations: Array | int | None = None  # K_b <= num_simulations
  candidates: Array | int | None = None  # C_b <= num_candidates


class SearchOutput(NamedTuple):
  action: Array  # [B, 4] int32 move to play (object, row, col, bin); NO_ACTION if terminal
  visits: Array  # [B, C] int32 visits of the root's candidates
  tree: Tree  # the searched trees


def check_config(config: SearchConfig, num_actions: int | None = None) -> None:
  """Raise SearchConfigError naming the first unusable field."""
  c = config
  if c.num_simulations < 1:
    raise SearchConfigError(f"num_simulations must be >= 1, got {c.num_simulations}")
  if c.leaves_per_step < 1 or c.num_simulations % c.leaves_per_step:
    raise SearchConfigError(f"leaves_per_step={c.leaves_per_step} must divide "
                            f"num_simulations={c.num_simulations}")
  if c.num_candidates < 1 or (num_actions is not None and c.num_candidates > num_actions):
    raise SearchConfigError(f"num_candidates={c.num_candidates} must be in [1, {num_actions}] "
                            "(objects × grid cells × rotation bins)")
  if c.max_depth < 1:
    raise SearchConfigError(f"max_depth must be >= 1, got {c.max_depth}")
  if c.root_samples and not (c.num_candidates < c.root_samples
                            and (num_actions is None or c.root_samples <= num_actions)):
    raise SearchConfigError(f"root_samples={c.root_samples} must be 0 or in "
                            f"({c.num_candidates}, {num_actions}] (more than num_candidates)")
  if c.rollout_steps < 0:
    raise SearchConfigError(f"rollout_steps must be >= 0, got {c.rollout_steps}")
  if c.final_move not in names.FINAL_MOVES:
    raise SearchConfigError(f"final_move={c.final_move!r} is not one of {names.FINAL_MOVES}")
  if c.max_batch < 0:
    raise SearchConfigError(f"max_batch must be >= 0 (0: no limit), got {c.max_batch}")
  if c.leaf_value not in LEAF_VALUES:
    raise SearchConfigError(f"leaf_value={c.leaf_value!r} is not one of {LEAF_VALUES}")


# --- single-example pieces -----------------------------------------------------------------


def leaf_value(psi: Array, z: Array, lam: Array, config: SearchConfig) -> Array:
  """The value backed up for a leaf (Eq. 9 and the published variants)."""
  if config.leaf_value == "score":
    return psi
  if config.leaf_value == "binary":
    return (psi >= config.xi).astype(jnp.float32)
  return (1.0 - lam) * psi + lam * z


def _select_leaves(tree: Tree, step: Array, c: Array, config: SearchConfig):
  """W descents of one tree, each counted at once (virtual loss); makes the new nodes.

  Returns:
    (tree, Selection with [W] fields, leaf [W] int32 the node whose value is wanted).
  """
  w_total = config.leaves_per_step

  def one(tree, w):
    sel = selection.select(tree, c, config.max_depth)
    new = (1 + step * w_total + w).astype(jnp.int32)
    action = tree.child_action[sel.node, sel.candidate]
    poses = dynamics.apply(None, tree.poses[sel.node], action)
    tree = tree_lib.add_node(tree, new, sel.node, sel.candidate, poses, sel.fresh)
    leaf = jnp.where(sel.fresh, new, sel.node)
    tree = tree_lib.add_visits(tree, sel.path_nodes, sel.path_candidates, leaf)
    return tree, (sel, leaf)

  tree, (sel, leaf) = jax.lax.scan(one, tree, jnp.arange(w_total))
  return tree, sel, leaf


def _finish(tree: Tree, sel: selection.Selection, leaf: Array, cands: Candidates,
            fresh_value: Array, config: SearchConfig) -> Tree:
  """Store the W new nodes of one tree and back their values up.

  A descent that ended on an evaluated node (terminal or at max depth) backs up that
  node's stored value; one that ended on a node made earlier in this step backs up its
  own evaluation of the same state.
  """
  collided = sel.fresh & tree.child_collision[sel.node, sel.candidate]
  value = jnp.where(sel.fresh | ~tree.expanded[leaf], fresh_value, tree.value[leaf])
  value = jnp.where(collided, 0.0, value)
  deep = tree.depth[leaf] >= config.max_depth
  valid = cands.valid & ~deep[:, None]
  tree = tree_lib.set_candidates(tree, leaf, cands.action, valid, cands.collision,
                                 cands.terminal | collided, value, sel.fresh)
  return tree_lib.add_value(tree, sel.path_nodes, sel.path_candidates, value[:, None])


# --- the batched search --------------------------------------------------------------------


def _repeat(scenes: PatchScene, w: int) -> PatchScene:
  return scenes if w == 1 else jax.tree.map(lambda x: jnp.repeat(x, w, axis=0), scenes)


def _flat(x: Array) -> Array:
  return x.reshape((-1,) + x.shape[2:])


def over_trees(fn: Callable, xs, images_per_tree: int, max_batch: int):
  """``fn(xs)`` on pytrees whose leaves share a leading tree axis B, in chunks of whole
  trees, each of at most ``max_batch`` images (``images_per_tree`` each; at least one tree
  a chunk), run one after another (``lax.map``); the last chunk is filled up with copies
  of the last tree. ``max_batch`` 0 (or room for every tree): one call."""
  b = jax.tree.leaves(xs)[0].shape[0]
  per = max(1, max_batch // max(1, images_per_tree)) if max_batch else b
  if per >= b:
    return fn(xs)
  k = -(-b // per)
  fill = lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], k * per - b, 0)]).reshape(
      (k, per) + x.shape[1:])
  out = jax.lax.map(fn, jax.tree.map(fill, xs))
  return jax.tree.map(lambda y: y.reshape((k * per,) + y.shape[2:])[:b], out)


def _score(score_fn: ScoreFn, lay: dynamics.Layers | PatchScene, poses: Array, grid,
           max_batch: int = 0) -> Array:
  """Ψθ of poses [B, W, N, 3] -> [B, W]: one network call of B·W images, or calls of at
  most ``max_batch`` images (``over_trees``).

  ``lay`` is the B scenes' ``Layers``, or the PatchScenes themselves, whose float32 layers
  are then made per call from their (uint8) pixels: only one chunk's layers exist at once.
  """
  b, w = poses.shape[:2]

  def one_call(x):
    l, q = x
    if isinstance(l, PatchScene):
      l = jax.vmap(dynamics.layers)(l)
    rgb, mask = dynamics.paint_batch(l, q, grid)
    psi = score_fn(_flat(rgb), _flat(mask))
    if psi.shape != (q.shape[0] * w,):
      raise SearchConfigError(f"score_fn returned shape {psi.shape}, expected "
                              f"({q.shape[0] * w},)")
    return psi.astype(jnp.float32).reshape(q.shape[0], w)

  return over_trees(one_call, (lay, poses), w, max_batch).reshape(b, w)


def _policy(fn: PolicyFn, scenes: PatchScene, poses: Array, shape, max_batch: int = 0
            ) -> Array:
  """Logits of poses [B, W, N, 3] -> [B, W, N, Hg, Wg, R]: one call of B·W states, or
  calls of at most ``max_batch`` images (N a state; ``over_trees``)."""
  b, w = poses.shape[:2]

  def one_call(x):
    s, q = x
    logits = fn(_repeat(s, w), _flat(q))
    want = (q.shape[0] * w,) + tuple(shape)
    if logits.shape != want:
      raise SearchConfigError(f"policy returned logits of shape {logits.shape}, expected "
                              f"{want} (check SearchConfig.grid)")
    return logits.astype(jnp.float32).reshape((q.shape[0], w) + tuple(shape))

  return over_trees(one_call, (scenes, poses), w * shape[0], max_batch)


def _rollout(keys, scenes, fp, poses, valid, rollout_fn, config):
  """The end states [B, W, N, 3] of ``rollout_steps`` moves of ``rollout_fn`` from
  ``poses`` [B, W, N, 3]; a state without a valid action stays where it is.

  The moves are unrolled (``rollout_steps`` is static and small): XLA on CPU runs a
  network nested in a loop or a conditional inside the search's loop ~20 % slower than
  one at the top of the loop's body.
  """
  grid = config.grid
  shape = valid.shape[2:]
  masks = jax.vmap(jax.vmap(lambda s, f, q: action_masks(s, f, q, grid, config.allow_noop)[0],
                            (None, None, 0)))
  sample = jax.vmap(jax.vmap(lambda k, l, v: sample_action(k, l, v, config.deterministic)))

  for t in range(config.rollout_steps):
    if t:
      valid = masks(scenes, fp, poses)
    step_keys = jax.vmap(jax.vmap(lambda k: jax.random.fold_in(k, t)))(keys)
    logits = _policy(rollout_fn, scenes, poses, shape, config.max_batch)
    action, any_valid = sample(step_keys, logits, valid)
    moved = jax.vmap(jax.vmap(lambda q, a: dynamics.apply(None, q, a)))(poses, action)
    poses = jnp.where(any_valid[..., None, None], moved, poses)
  return poses


def _evaluate(keys, scenes, lay, fp, poses, valid, score_fn, rollout_fn, config):
  """(Ψθ of the leaves, rollout outcome z), both [B, W], for leaves poses [B, W, N, 3].

  With a rollout, the leaf images and the rollout-end images go through ONE network call
  of 2·B·W images (one call site compiles once and, at the top of the loop's body, runs
  as fast as the network alone). The rollout runs whatever λ is, since λ is traced; a
  search without one sets ``rollout_steps=0``.
  """
  grid = config.grid
  if config.leaf_value != "mixed":
    psi = _score(score_fn, lay, poses, grid, config.max_batch)
    return psi, jnp.zeros_like(psi)
  if config.rollout_steps == 0:
    psi = _score(score_fn, lay, poses, grid, config.max_batch)
    return psi, (psi >= config.xi).astype(jnp.float32)  # a rollout of no moves ends here
  end = _rollout(keys, scenes, fp, poses, valid, rollout_fn, config)
  w = poses.shape[1]
  psi = _score(score_fn, lay, jnp.concatenate([poses, end], 1), grid,
               config.max_batch)  # [B, 2W]
  return psi[:, :w], (psi[:, w:] >= config.xi).astype(jnp.float32)


def search(scenes: PatchScene, key: Array, params: SearchParams, config: SearchConfig,
           score_fn: ScoreFn, prior_fn: PolicyFn, rollout_fn: PolicyFn | None = None
           ) -> SearchOutput:
  """Batched TSMCTS from the observed poses of each scene (paper §V-C).

  Args:
    scenes: a batch of PatchScenes [B, ...]; the root state of tree b is ``scenes.poses[b]``.
    key: a PRNG key (consumed); tree b uses ``jax.random.split(key, B)[b]``
      (``search_trees`` takes the B keys themselves).
    params: SearchParams (c, λ), traced.
    config: SearchConfig, static.
    score_fn: Ψθ, ``(rgb [B', H, W_, 3] float32 in [0, 1], mask [B', H, W_] bool) -> [B']``;
      called with B' = B·W images (2·B·W with a rollout) once per step.
    prior_fn: tree policy, ``(scenes [B'], poses [B', N, 3]) -> logits [B', N, Hg, Wg, R]``.
    rollout_fn: rollout policy, same signature (defaults to ``prior_fn``).

  Returns:
    SearchOutput(action [B, 4], visits [B, C] of the root's candidates, tree).
  """
  tree_keys = jax.random.split(key, scenes.patches.shape[0])
  return search_trees(scenes, tree_keys, params, config, score_fn, prior_fn, rollout_fn)


def search_trees(scenes: PatchScene, tree_keys: Array, params: SearchParams,
                 config: SearchConfig, score_fn: ScoreFn, prior_fn: PolicyFn,
                 rollout_fn: PolicyFn | None = None) -> SearchOutput:
  """``search`` with one PRNG key per tree, ``tree_keys`` [B] (consumed): tree b's search
  depends on its scene, ``tree_keys[b]`` and its parameters alone, not on its row or the
  other trees. Each field of ``params`` is a scalar or a [B] array (tree b's); a tree with
  a budget ``params.simulations[b]`` below ``config.num_simulations`` stops expanding
  after it (its later steps leave it unchanged) and draws its root from the key a search
  of that K would."""
  rollout_fn = prior_fn if rollout_fn is None else rollout_fn
  b, n, r = scenes.patches.shape[:3]
  hg, wg = config.grid
  shape = (n, hg, wg, r)
  check_config(config, n * hg * wg * r)
  k, w, grid = config.num_simulations, config.leaves_per_step, config.grid
  c, lam = jnp.asarray(params.c, jnp.float32), jnp.asarray(params.lam, jnp.float32)
  per_tree = lambda x: None if x is None else jnp.broadcast_to(
      jnp.asarray(x, jnp.int32), (b,))
  budget, live = per_tree(params.simulations), per_tree(params.candidates)

  # Chunked network calls (max_batch) bound the memory: each chunk then makes its own
  # trees' float32 layers (~4× the compact scene), instead of all B trees' living through
  # the search. The values are the same either way.
  lay = scenes if config.max_batch else jax.vmap(dynamics.layers)(scenes)
  fp = validity.footprints_batch(scenes, grid, clearance=config.clearance,
                                 hands=config.hand_check)
  masks = jax.vmap(jax.vmap(lambda s, f, q: action_masks(s, f, q, grid, config.allow_noop),
                            (None, None, 0)))
  draw = jax.vmap(jax.vmap(lambda kk, l, v, ws, lv: draw_candidates(kk, l, v, ws, config, lv),
                           (0, 0, 0, 0, None)))

  # The root: its candidates, and no value of its own (only edges carry values).
  root_poses = scenes.poses[:, None]
  valid, ws = masks(scenes, fp, root_poses)
  logits = _policy(prior_fn, scenes, root_poses, shape, config.max_batch)
  if budget is None:
    root_keys = jax.vmap(lambda kk: jax.random.fold_in(kk, k + 1))(tree_keys)[:, None]
  else:
    root_keys = jax.vmap(lambda kk, kb: jax.random.fold_in(kk, kb + 1))(tree_keys,
                                                                        budget)[:, None]
  if config.root_samples:
    cands = _scored_root(root_keys, scenes, lay, logits, valid, ws, score_fn, config, live)
  else:
    cands = jax.tree.map(lambda x: x[:, 0], draw(root_keys, logits, valid, ws, live))
  trees = jax.vmap(lambda q: tree_lib.init(q, k + 1, config.num_candidates))(scenes.poses)
  trees = jax.vmap(lambda t, cd: tree_lib.set_candidates(
      t, ROOT, cd.action, cd.valid, cd.collision, cd.terminal, 0.0, True))(trees, cands)
  select = jax.vmap(lambda tr, cc, t: _select_leaves(tr, t, cc, config),
                    (0, 0 if c.ndim else None, None))

  def step(t, trees):
    grown, sel, leaf = select(trees, c, t)
    poses = jax.vmap(lambda tr, i: tr.poses[i])(grown, leaf)  # [B, W, N, 3]
    keys = jax.vmap(lambda kk: jax.random.split(jax.random.fold_in(kk, t), 2 * w))(tree_keys)
    cand_keys, roll_keys = keys[:, :w], keys[:, w:]

    valid, ws = masks(scenes, fp, poses)
    cands = draw(cand_keys, _policy(prior_fn, scenes, poses, shape, config.max_batch), valid,
                 ws, live)
    psi, z = _evaluate(roll_keys, scenes, lay, fp, poses, valid, score_fn, rollout_fn, config)
    value = leaf_value(psi, z, lam[:, None] if lam.ndim else lam, config)
    grown = jax.vmap(lambda *a: _finish(*a, config))(grown, sel, leaf, cands, value)
    if budget is None:
      return grown
    on = t < budget // w  # [B] trees still within their budget
    return jax.tree.map(lambda g, o: jnp.where(on.reshape((b,) + (1,) * (g.ndim - 1)), g, o),
                        grown, trees)

  trees = jax.lax.fori_loop(0, k // w, step, trees)

  return SearchOutput(action=root_move(trees, config.final_move),
                      visits=trees.child_visits[:, ROOT], tree=trees)


def _scored_root(keys, scenes, lay, logits, valid, ws, score_fn, config, live=None
                 ) -> Candidates:
  """The root's C candidates of ``config.root_samples`` (see ``SearchConfig``): [B, C]
  fields. ``keys`` [B, 1], ``logits``/``valid``/``ws`` [B, 1, N, Hg, Wg, R]; ``live`` [B]
  live candidates per tree, or None."""
  wide = dataclasses.replace(config, num_candidates=config.root_samples)
  draw = jax.vmap(lambda kk, l, v, w: draw_candidates(kk, l, v, w, wide))
  cands = draw(keys[:, 0], logits[:, 0], valid[:, 0], ws[:, 0])  # [B, S] fields
  moved = jax.vmap(jax.vmap(lambda q, a: dynamics.apply(None, q, jnp.maximum(a, 0)),
                            (None, 0)))(scenes.poses, cands.action)  # [B, S, N, 3]
  psi = _score(score_fn, lay, moved, config.grid, config.max_batch)
  return jax.vmap(lambda cd, p, lv: rank_candidates(cd, p, config.num_candidates, lv))(
      cands, psi, live)
