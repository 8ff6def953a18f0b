"""A plain sequential TSMCTS: the correctness oracle and the benchmark baseline.

Same rules as ``search`` (Eq. 8 UCT with unexpanded candidates first, Eq. 9 backup, the
same candidate draw, leaf value and final move), written the way the published code runs:
a Python loop of simulations over a numpy tree, one leaf and one network evaluation at a
time (batch 1). Its per-leaf work (composite, Ψθ, prior, rollout) is one jitted call, so the
baseline is not slowed by dispatching op by op.

It reads every field of ``SearchConfig`` (``IMPLEMENTED``); ``leaves_per_step`` is read as
one leaf per simulation, whatever W is (the baseline the batched search is measured
against). A config with any other field set away from its default is refused
(``SearchConfigError``), so an option added to the search cannot be ignored here unseen.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import dynamics, validity
from tsjax.mcts.candidates import action_masks, sample_action
from tsjax.mcts.search import SearchConfig, SearchConfigError, SearchParams, check_config
from tsjax.mcts.tree import NO_ACTION, NO_PARENT
from tsjax.types import ROOT, UNEXPANDED, PatchScene

IMPLEMENTED = ("num_simulations", "num_candidates", "leaves_per_step", "rollout_steps",
               "max_depth", "xi", "final_move", "leaf_value", "terminal_on_collision",
               "deterministic", "grid", "clearance", "hand_check", "root_samples",
               "allow_noop", "max_batch")  # one leaf a network call is within every max_batch


class ReferenceOutput(NamedTuple):
  action: np.ndarray  # [4] int32, NO_ACTION if the root is terminal
  visits: np.ndarray  # [C] int32 visits of the root's candidates
  tree: dict  # numpy arrays named like ``Tree``'s fields, for ONE tree (no batch axis)
  evaluations: int  # leaves evaluated with the networks


def _compiled(config: SearchConfig, score_fn, prior_fn, rollout_fn):
  """Jitted batch-1 pieces; cached on the config fields they depend on."""
  keep = ("grid", "deterministic", "terminal_on_collision", "rollout_steps", "xi",
          "leaf_value", "clearance", "hand_check", "allow_noop")
  fields = {f: getattr(config, f) for f in keep}
  base = dataclasses.replace(SearchConfig(), **fields)
  return _compiled_for(base, score_fn, prior_fn, rollout_fn)


@functools.lru_cache(maxsize=32)
def _compiled_for(config: SearchConfig, score_fn, prior_fn, rollout_fn):
  grid = config.grid

  @jax.jit
  def prepare(scene):
    return dynamics.layers(scene), validity.footprints(scene, grid, clearance=config.clearance,
                                                       hands=config.hand_check)

  @jax.jit
  def score_states(lay, poses):
    """Ψθ of states poses [S, N, 3] -> [S] float32, in one network call."""
    rgb, mask = jax.vmap(lambda q: dynamics.paint(lay, q, grid=grid))(poses)
    return score_fn(rgb, mask).astype(jnp.float32)

  @jax.jit
  def leaf(scene, lay, fp, poses, key, lam):
    """Everything one new leaf needs, in one dispatch: Ψ, z, allowed mask, candidate keys."""
    one = jax.tree.map(lambda x: x[None], scene)
    rgb, mask = dynamics.paint(lay, poses, grid=grid)
    psi = score_fn(rgb[None], mask[None])[0].astype(jnp.float32)
    valid, ws = action_masks(scene, fp, poses, grid, config.allow_noop)
    logits = prior_fn(one, poses[None])[0].astype(jnp.float32)
    allowed = ws if config.terminal_on_collision else valid
    keys = jax.random.split(key, 2)
    order = jnp.where(allowed, logits, -jnp.inf).reshape(-1)
    if not config.deterministic:
      order = order + jax.random.gumbel(keys[0], order.shape)

    def rollout(_):
      def move(t, carry):
        q, v = carry
        lg = rollout_fn(one, q[None])[0].astype(jnp.float32)
        a, any_valid = sample_action(jax.random.fold_in(keys[1], t), lg, v,
                                     config.deterministic)
        q = jnp.where(any_valid, dynamics.apply(scene, q, a), q)
        return q, action_masks(scene, fp, q, grid, config.allow_noop)[0]

      q, _ = jax.lax.fori_loop(0, config.rollout_steps, move, (poses, valid))
      rgb_end, mask_end = dynamics.paint(lay, q, grid=grid)
      psi_end = score_fn(rgb_end[None], mask_end[None])[0]
      return (psi_end >= config.xi).astype(jnp.float32)

    if config.leaf_value == "mixed" and config.rollout_steps == 0:
      z = (psi >= config.xi).astype(jnp.float32)
    elif config.leaf_value == "mixed":
      z = jax.lax.cond(lam != 0, rollout, lambda _: jnp.float32(0.0), None)
    else:
      z = jnp.float32(0.0)
    return psi, z, order, valid.reshape(-1)

  return prepare, leaf, score_states


def check_implemented(config: SearchConfig) -> None:
  """Raise SearchConfigError naming the first field of ``config`` that is not in
  ``IMPLEMENTED`` and is set away from its default."""
  for f in dataclasses.fields(config):
    if f.name in IMPLEMENTED:
      continue
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if getattr(config, f.name) != default:
      raise SearchConfigError(f"reference_search does not implement "
                              f"{f.name}={getattr(config, f.name)!r}")


def _draw(order: np.ndarray, valid_flat: np.ndarray, count: int,
          shape: tuple[int, int, int, int]):
  """The top-``count`` allowed actions of one node in ``order`` [N·Hg·Wg·R] (-inf: not
  allowed; the lowest index first among equals).

  Returns:
    (actions [count, 4] int32, NO_ACTION where none is left; ok [count] bool; collision
    [count] bool: allowed but not in ``valid_flat``).
  """
  top = np.argsort(-order, kind="stable")[:count]
  ok = np.isfinite(order[top])
  actions = np.stack(np.unravel_index(top, shape), -1).astype(np.int32)
  actions = np.where(ok[:, None], actions, NO_ACTION).astype(np.int32)
  return actions, ok, ok & ~valid_flat[top]


def _widen(actions: np.ndarray, ok: np.ndarray, collision: np.ndarray, poses: np.ndarray,
           score, keep: int):
  """``root_samples``: the ``keep`` of S drawn root candidates whose successor scores
  highest under ``score`` (states [S, N, 3] -> Ψθ [S]), best first; colliding ones rank
  after every usable one and missing ones last (the earliest first among equals)."""
  moved = np.repeat(poses[None], len(actions), 0)
  for s in np.nonzero(ok)[0]:
    moved[s, actions[s, 0]] = actions[s, 1:]
  psi = np.asarray(score(moved), np.float32)
  rank = np.where(ok & ~collision, psi, np.where(ok, np.float32(-1.0), np.float32(-2.0)))
  best = np.argsort(-rank, kind="stable")[:keep]
  return actions[best], ok[best], collision[best]


def _leaf_value(psi: float, z: float, lam: float, config: SearchConfig) -> np.float32:
  if config.leaf_value == "score":
    return np.float32(psi)
  if config.leaf_value == "binary":
    return np.float32(psi >= config.xi)
  return np.float32((np.float32(1.0) - np.float32(lam)) * np.float32(psi)
                    + np.float32(lam) * np.float32(z))


def _uct(value_sum, visits, node_visits, c):
  n = np.maximum(visits, 1).astype(np.float32)
  log_n = np.log(np.float32(max(node_visits, 1)))
  return value_sum / n + np.float32(c) * np.sqrt(np.float32(2.0) * log_n / n)


def reference_search(scene: PatchScene, key, params: SearchParams, config: SearchConfig,
                     score_fn, prior_fn, rollout_fn=None) -> ReferenceOutput:
  """Sequential TSMCTS on ONE scene, with ``search``'s rules (one leaf per simulation,
  whatever ``leaves_per_step`` is).

  Args:
    scene: one PatchScene (no batch axis).
    key: PRNG key (consumed).
    params, config, score_fn, prior_fn, rollout_fn: as for ``search``.

  Returns:
    ReferenceOutput; ``evaluations`` counts the leaves, not the ``root_samples``
    successors scored at the root.

  Raises:
    SearchConfigError: on a config ``search`` refuses, or one with a field set that the
      reference does not implement (``check_implemented``).
  """
  rollout_fn = prior_fn if rollout_fn is None else rollout_fn
  n, r = scene.patches.shape[:2]
  hg, wg = config.grid
  shape = (n, hg, wg, r)
  check_implemented(config)
  check_config(_one_leaf(config), n * hg * wg * r)
  prepare, leaf, score_states = _compiled(_one_leaf(config), score_fn, prior_fn, rollout_fn)
  k, c_num = config.num_simulations, config.num_candidates
  m = k + 1
  c, lam = float(params.c), float(params.lam)
  lay, fp = prepare(scene)

  t = {
      "poses": np.zeros((m, n, 3), np.int32), "parent": np.full(m, NO_PARENT, np.int32),
      "parent_candidate": np.full(m, -1, np.int32), "depth": np.zeros(m, np.int32),
      "visits": np.zeros(m, np.int32), "value": np.zeros(m, np.float32),
      "expanded": np.zeros(m, bool), "terminal": np.zeros(m, bool),
      "child_action": np.full((m, c_num, 4), NO_ACTION, np.int32),
      "child_valid": np.zeros((m, c_num), bool), "child_collision": np.zeros((m, c_num), bool),
      "child_index": np.full((m, c_num), UNEXPANDED, np.int32),
      "child_visits": np.zeros((m, c_num), np.int32),
      "child_value_sum": np.zeros((m, c_num), np.float32),
  }

  def store(node, actions, ok, collision):
    """The candidates of a new node (``_draw``'s outputs)."""
    t["child_action"][node] = actions
    t["terminal"][node] = not ok.any()
    t["child_valid"][node] = ok & (t["depth"][node] < config.max_depth)
    t["child_collision"][node] = collision
    t["expanded"][node] = True

  def draw(order, valid_flat, count=c_num):
    return _draw(np.asarray(order), np.asarray(valid_flat), count, shape)

  t["poses"][ROOT] = np.asarray(scene.poses)
  _, _, order, valid_flat = leaf(scene, lay, fp, scene.poses, jax.random.fold_in(key, k + 1),
                                 lam)
  if config.root_samples:
    wide = draw(order, valid_flat, config.root_samples)
    store(ROOT, *_widen(*wide, t["poses"][ROOT], lambda q: score_states(lay, q), c_num))
  else:
    store(ROOT, *draw(order, valid_flat))
  t["child_valid"][ROOT] &= not t["terminal"][ROOT]
  evaluations = 0

  for sim in range(k):
    node, path, fresh = ROOT, [], False
    while t["expanded"][node] and t["child_valid"][node].any():
      ok = t["child_valid"][node]
      unexpanded = ok & (t["child_index"][node] == UNEXPANDED)
      if unexpanded.any():
        a = int(np.argmax(unexpanded))
        path.append((node, a))
        fresh = True
        break
      u = _uct(t["child_value_sum"][node], t["child_visits"][node], t["visits"][node], c)
      a = int(np.argmax(np.where(ok, u, -np.inf)))
      path.append((node, a))
      node = int(t["child_index"][node, a])

    if fresh:
      parent, a = path[-1]
      node = sim + 1
      action = t["child_action"][parent, a]
      t["poses"][node] = t["poses"][parent]
      t["poses"][node, action[0]] = action[1:]
      t["parent"][node], t["parent_candidate"][node] = parent, a
      t["depth"][node] = t["depth"][parent] + 1
      t["child_index"][parent, a] = node
      if t["child_collision"][parent, a]:
        value = np.float32(0.0)
        t["terminal"][node] = t["expanded"][node] = True
      else:
        psi, z, order, valid_flat = leaf(scene, lay, fp, t["poses"][node],
                                         jax.random.fold_in(key, sim), lam)
        evaluations += 1
        value = _leaf_value(float(psi), float(z), lam, config)
        store(node, *draw(order, valid_flat))
      t["value"][node] = value
    else:
      value = t["value"][node]

    for p_node, p_a in path:
      t["child_visits"][p_node, p_a] += 1
      t["child_value_sum"][p_node, p_a] += value
      t["visits"][p_node] += 1
    t["visits"][node] += 1

  visits = t["child_visits"][ROOT].copy()
  ok = t["child_valid"][ROOT]
  if not ok.any():
    action = np.full(4, NO_ACTION, np.int32)
  else:
    if config.final_move == "visits":
      pick = int(np.argmax(np.where(ok, visits, -1)))
    elif config.final_move == "max":
      pick = int(np.argmax(np.where(ok & (t["child_index"][ROOT] >= 0),
                                    [_subtree_max(t, int(i)) for i in t["child_index"][ROOT]],
                                    -np.inf)))
    else:
      mean = t["child_value_sum"][ROOT] / np.maximum(visits, 1)
      pick = int(np.argmax(np.where(ok & (visits > 0), mean, -np.inf)))
    action = t["child_action"][ROOT, pick].copy()
  return ReferenceOutput(action, visits, t, evaluations)


def _subtree_max(t: dict, node: int) -> float:
  """The highest leaf value in ``node``'s subtree (-inf for a node never made)."""
  if node < 0:
    return -np.inf
  kids = [int(i) for i in t["child_index"][node] if i >= 0]
  return max([float(t["value"][node])] + [_subtree_max(t, i) for i in kids])


def _one_leaf(config: SearchConfig) -> SearchConfig:
  """The config with one leaf per step (the reference's only mode)."""
  return dataclasses.replace(config, leaves_per_step=1)
