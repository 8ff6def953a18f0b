"""The planners of the closed-loop evaluation's methods and their jitted pieces.

One maker per method of ``names.METHODS``:
  ``tsmcts``          TSMCTS: scorer + IQL policy as prior and rollout (paper §V-C).
  ``tsmcts_binary``   the same with the binary-label scorer (the ablation of §VI-B).
  ``uniform_prior``   TSMCTS with the scorer but a uniform prior over valid actions.
  ``greedy_policy``   argmax of the IQL policy, no search.
  ``random``          a uniformly random valid action.

``make_planner`` dispatches to them by name; ``compile_planner`` turns a ``Planner`` into
the jitted functions the loop calls (``Compiled``): plan, score, the judge's score and the
prediction of the chosen move. Each runs its rows sharded over a mesh's ``data`` axis
(``on_mesh``: one device, many, or many processes' devices alike) with the networks'
weights as arguments (``tsjax.agent.weighted``), never as constants of the program.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jax.sharding import PartitionSpec

from tsjax import camera, dynamics, mcts, names, parallel, validity
from tsjax.agent import weighted
from tsjax.agent.config import AgentConfig, AgentError
from tsjax.config import SearchConfig
from tsjax.mcts.inspect import MASKED
from tsjax.types import Array, PatchScene

ScoreFn = Callable[[Array, Array], Array]  # (rgb [B,H,W,3], mask [B,H,W]) -> [B]
PriorFn = Callable[[PatchScene, Array], Array]  # (scenes [B..], poses [B,N,3]) -> [B,N,Hg,Wg,R]


class Planner(NamedTuple):
  """What one method queries: its own scorer, an optional policy, and how it plans."""

  method: str  # one of names.METHODS
  score_fn: ScoreFn  # the planner's own scorer Ψθ (decides when the table is tidy)
  prior_fn: PriorFn  # the tree and rollout policy: IQL logits, or uniform over valid actions
  params: Any = None  # search parameters (``tsjax.mcts`` SearchParams), per tree or shared
  notes: str = ""  # e.g. "no policy checkpoint: uniform prior"


# ------------------------------------------------------------------ the methods' actions


def uniform_prior_fn(grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0,
                     hands: bool = False) -> PriorFn:
  """Logits 0 on every valid action, MASKED elsewhere (the ``uniform_prior`` method);
  ``clearance`` and ``hands`` as ``validity.footprints``'."""

  def one(scene: PatchScene, poses: Array) -> Array:
    valid = validity.valid_actions(scene, poses, None, grid, clearance, hands)
    return jnp.where(valid, 0.0, MASKED)

  return jax.vmap(one)


def _flat_choice(logits: Array, pick: Callable[[Array], Array]) -> Array:
  """[N, Hg, Wg, R] logits -> [4] int32 action chosen by ``pick`` on the flat map, or
  (-1, -1, -1, -1) when no action is valid."""
  flat = logits.reshape(-1)
  k = pick(flat)
  action = jnp.stack(jnp.unravel_index(k, logits.shape)).astype(jnp.int32)
  return jnp.where(flat[k] > MASKED / 2, action, -1)


def greedy_actions(prior_fn: PriorFn, scenes: PatchScene, poses: Array,
                   grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0,
                   hands: bool = False) -> Array:
  """[B, 4]: the argmax of the policy's logits over the valid actions (the
  ``greedy_policy`` method)."""
  valid = jax.vmap(lambda s, p: validity.valid_actions(s, p, None, grid, clearance, hands))(
      scenes, poses)
  logits = jnp.where(valid, prior_fn(scenes, poses), MASKED)
  return jax.vmap(lambda l: _flat_choice(l, jnp.argmax))(logits)


def random_actions(key: Array, scenes: PatchScene, poses: Array,
                   grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0,
                   hands: bool = False) -> Array:
  """[B, 4]: a uniformly random valid action per row (the ``random`` method); row b
  draws with ``jax.random.split(key, B)[b]``."""
  return random_rows(jax.random.split(key, poses.shape[0]), scenes, poses, grid, clearance,
                     hands)


def random_rows(keys: Array, scenes: PatchScene, poses: Array,
                grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0,
                hands: bool = False) -> Array:
  """``random_actions`` with one key per row, ``keys`` [B]."""
  logits = uniform_prior_fn(grid, clearance, hands)(scenes, poses)
  return jax.vmap(lambda k, l: _flat_choice(l, lambda f: jax.random.categorical(k, f)))(
      keys, logits)


# ------------------------------------------------------------------------ the planners


def _planner(method: str, score_fn: ScoreFn, prior_fn: PriorFn | None, config: AgentConfig,
             params, notes: str) -> Planner:
  """The ``Planner`` of ``method`` with ``prior_fn`` as its policy, or the uniform prior
  ``tsjax.mcts.uniform_prior`` when it is None (noted for a method that asks for the IQL
  policy); without ``params``, the ``SearchParams`` of the config's plan (c, λ)."""
  prior = prior_fn
  if prior is None:
    prior = functools.partial(mcts.uniform_prior, grid=config.grid)
    if method in names.POLICY_METHODS:
      notes = (notes + "; " if notes else "") + f"{method}: no policy, uniform prior"
  if params is None:
    params = mcts.SearchParams(config.plan.c, config.plan.lam)
  return Planner(method, score_fn, prior, params, notes)


def _maker(method: str, doc: str, uses_policy: bool = True) -> Callable[..., Planner]:
  """The maker of ``method``'s planner: ``make(score_fn, policy_fn, config, params=None,
  notes="") -> Planner`` (``policy_fn`` unused unless ``uses_policy``)."""

  def make(score_fn: ScoreFn, policy_fn: PriorFn | None, config: AgentConfig, params=None,
           notes: str = "") -> Planner:
    return _planner(method, score_fn, policy_fn if uses_policy else None, config, params,
                    notes)

  make.__name__ = make.__qualname__ = f"{method}_planner"
  make.__doc__ = doc
  return make


tsmcts_planner = _maker(
    "tsmcts", "TSMCTS (paper §V-C): the search with the IQL policy as prior and rollout.")
tsmcts_binary_planner = _maker(
    "tsmcts_binary", "TSMCTS with the binary-label scorer as ``score_fn`` (the ablation of "
    "§VI-B).")
uniform_prior_planner = _maker(
    "uniform_prior", "The search with the scorer and a uniform prior over the valid actions "
    "(a policy, if given, is not used).", uses_policy=False)
greedy_policy_planner = _maker(
    "greedy_policy", "The argmax of the IQL policy over the valid actions, no search "
    "(``greedy_actions``).")
random_planner = _maker(
    "random", "A uniformly random valid action (``random_actions``); the scorer decides only "
    "when the table is tidy.")
PLANNERS = {"tsmcts": tsmcts_planner, "tsmcts_binary": tsmcts_binary_planner,
            "uniform_prior": uniform_prior_planner, "greedy_policy": greedy_policy_planner,
            "random": random_planner}


def make_planner(method: str, score_fn: ScoreFn, policy_fn: PriorFn | None,
                 config: AgentConfig, params=None, notes: str = "") -> Planner:
  """The planner of one method (``PLANNERS[method]``).

  Args:
    method: one of ``names.METHODS``.
    score_fn: the method's own scorer (the binary one for ``tsmcts_binary``).
    policy_fn: the IQL policy's ``prior_fn`` (``tsjax.policy.make_prior_fn``), or None when
      there is no policy: the IQL methods then fall back to the uniform prior (and say so
      in ``notes``).
    config: the agent config (grid, K).
    params: ``tsjax.mcts.SearchParams`` (c, λ); scalars, or [S] arrays for a sweep (None:
      the config's ``plan.c`` and ``plan.lam``).
    notes: carried into the results.

  Raises:
    AgentError: unknown method.
  """
  if method not in names.METHODS:
    raise AgentError(f"unknown method {method!r} (known: {', '.join(names.METHODS)})")
  return PLANNERS[method](score_fn, policy_fn, config, params, notes)


# -------------------------------------------------------------------- the jitted pieces


def search_config(config: AgentConfig, **overrides) -> SearchConfig:
  """The agent's ``SearchConfig`` (``config.plan.search``) with some fields replaced."""
  return dataclasses.replace(config.plan.search, **overrides)


def on_mesh(fn: Callable, m, weights: Any = None) -> Callable:
  """``call(rows, shared=None)``: ``fn(weights, rows, shared)`` jitted with its rows
  sharded over the mesh ``m`` (axis ``data``).

  ``rows`` is a pytree whose leaves share a leading axis B (every process of the mesh
  passes the whole batch): it is padded to a multiple of the mesh's devices with copies of
  its last row (``parallel.padded``, ``parallel.pad_rows``), each process contributes its
  block (``parallel.process_rows``; on a mesh of one process's devices, all of it) and each
  device runs ``fn`` on its own rows
  (``jax.shard_map``), so row b's result depends on row b alone as in one call on one
  device. ``weights`` (replicated here, once) and ``shared`` are whole on every device.
  The result has B rows, the padding dropped, replicated on every device of every process.
  """
  rows_spec, whole = PartitionSpec(parallel.AXIS), PartitionSpec()
  # No collectives inside: each device's rows are independent (check_vma off, so the
  # library's loops need no varying-axis annotations).
  body = jax.shard_map(fn, mesh=m, in_specs=(whole, rows_spec, whole), out_specs=rows_spec,
                       check_vma=False)
  run = jax.jit(lambda w, rows, shared, b: jax.tree.map(lambda x: x[:b], body(w, rows, shared)),
                static_argnums=3, out_shardings=parallel.replicated(m))
  held = parallel.replicate(m, weights)
  spans = parallel.spans_processes(m)

  def call(rows, shared=None):
    b = jax.tree.leaves(rows)[0].shape[0]
    n = parallel.padded(b, m)
    block = parallel.process_rows(n) if spans else slice(None)
    local = jax.tree.map(lambda x: x[block],
                         parallel.pad_rows(jax.tree.map(np.asarray, rows), n))
    return run(held, parallel.shard(m, local, n), parallel.replicate(m, shared), b)

  return call


@functools.partial(jax.jit, static_argnums=1)
def _split_keys(key: Array, rows: int) -> Array:
  """[B] tree keys ``split(key, B)`` (``tsjax.mcts.search``'s)."""
  return jax.random.split(key, rows)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _group_keys(key: Array, settings: int, rows: int) -> Array:
  """[B] tree keys of S settings' groups of B / S trees: ``key`` is one key, or G keys
  [G, 2] of G key groups of S / G settings each; tree e of setting s of key group g uses
  ``split(split(key[g], S / G)[s], B / S)[e]``."""
  groups = key[None] if key.ndim == 1 else key
  per = settings // groups.shape[0]
  keys = jax.vmap(lambda k: jax.random.split(k, per))(groups).reshape((settings,) + key.shape[-1:])
  return jax.vmap(lambda k: jax.random.split(k, rows // settings))(keys).reshape(
      (rows,) + key.shape[-1:])


_PARAM_DTYPES = mcts.SearchParams(np.float32, np.float32, np.int32, np.int32)


def _tree_params(params, rows: int, settings: int | None):
  """``SearchParams`` -> (per-tree fields [B] or None, shared scalar fields or None): a
  scalar field is shared; an [S] field (``settings``) is repeated over its group's B / S
  rows; a [B] field is the trees' own."""
  per_tree, shared = [], []
  for value, dtype in zip(params, _PARAM_DTYPES):
    if value is None:
      per_tree.append(None)
      shared.append(None)
    elif np.ndim(value) == 0:
      per_tree.append(None)
      shared.append(np.asarray(value, dtype))
    else:
      value = np.asarray(value, dtype)
      per_tree.append(value if settings is None else np.repeat(value, rows // settings))
      shared.append(None)
  return mcts.SearchParams(*per_tree), mcts.SearchParams(*shared)


def make_plan_fn(planner: Planner, config: AgentConfig, settings: int | None = None,
                 search_overrides: dict | None = None, keyed_rows: bool = False, mesh=None):
  """A ``plan(scenes [B..], key) -> (actions [B, 4] int32, tree or None)``, jitted.

  Search methods run ONE batched ``tsjax.mcts.search_trees`` for all B trees, sharded over
  ``mesh`` (None: ``tsjax.parallel.mesh()``, every device) by ``on_mesh``: the batch is
  padded to a multiple of the devices, the padding dropped from the result, and the
  networks' weights (``tsjax.agent.weighted``) are arguments, replicated. Tree b's key is
  ``split(key, B)[b]`` (``tsjax.mcts.search``'s), so the plans are the same on one device
  or many. With ``settings`` = S, the B rows are S groups of B / S trees, group s searched
  with the s-th entry of each of the planner's [S]-shaped ``SearchParams`` fields (a
  c × λ × K sweep in one call), its trees keyed ``split(split(key, S)[s], B / S)``; ``key``
  may also be G keys [G, 2], one per G groups of S / G settings (``_group_keys``). With
  ``keyed_rows``, ``plan(scenes, keys [B])`` takes one PRNG key per row instead, and row
  b's move depends on its scene and ``keys[b]`` alone (``run_pool``; not with settings).
  A planner whose λ is 0 (one setting) searches without rollouts.
  """
  grid, gap, hands = config.grid, config.search.clearance, config.search.hand_check
  if keyed_rows and settings is not None:
    raise AgentError("make_plan_fn: keyed_rows does not combine with settings")
  m = parallel.mesh() if mesh is None else mesh
  fns = (planner.score_fn, planner.prior_fn)
  searching = planner.method not in ("random", "greedy_policy")
  if planner.method == "random":
    def core(w, rows, shared):
      scenes, keys, _ = rows
      return random_rows(keys, scenes, scenes.poses, grid, gap, hands), None
  elif planner.method == "greedy_policy":
    def core(w, rows, shared):
      scenes = rows[0]
      return greedy_actions(weighted.bind(fns[1], w[1]), scenes, scenes.poses, grid, gap,
                            hands), None
  else:
    overrides = dict(search_overrides or {})
    if settings is None and np.ndim(planner.params.lam) == 0 and float(planner.params.lam) == 0:
      # λ = 0 gives the rollout's outcome no weight: skip it (half the images per step).
      overrides.setdefault("rollout_steps", 0)
    sc = search_config(config, **overrides)

    def core(w, rows, shared):
      scenes, keys, per_tree = rows
      score_fn, prior_fn = (weighted.bind(f, x) for f, x in zip(fns, w))
      params = mcts.SearchParams(*(s if t is None else t for t, s in zip(per_tree, shared)))
      out = mcts.search_trees(scenes, keys, params, sc, score_fn, prior_fn, prior_fn)
      return out.action, out.tree

  call = on_mesh(core, m, tuple(weighted.weights_of(f) for f in fns))
  grouped = settings if searching else None

  def plan(scenes, key):
    b = scenes.poses.shape[0]
    if grouped is not None and b % grouped:
      raise AgentError(f"batch {b} is not a multiple of {grouped} settings")
    if keyed_rows:
      keys = key
    elif grouped is not None:
      g = 1 if np.ndim(key) == 1 else np.shape(key)[0]
      if grouped % g:
        raise AgentError(f"{grouped} settings do not divide into {g} key groups")
      keys = _group_keys(key, grouped, b)
    else:
      keys = _split_keys(key, b)
    params = planner.params if searching else mcts.SearchParams(None, None)
    per_tree, shared = _tree_params(params, b, grouped)
    return call((scenes, keys, per_tree), shared)

  return plan


def make_batch_score(score_fn: ScoreFn, mesh=None):
  """Jitted Ψ of images: (rgb [B,H,W,3] uint8 or float, mask [B,H,W]) -> [B], its rows
  sharded over ``mesh`` (None: every device; ``on_mesh``)."""
  call = on_mesh(lambda w, rows, _: weighted.bind(score_fn, w)(*rows).astype(jnp.float32),
                 parallel.mesh() if mesh is None else mesh, weighted.weights_of(score_fn))
  return lambda rgb, mask: call((rgb, mask))


def make_predict(score_fn: ScoreFn, grid: tuple[int, int], mesh=None):
  """Jitted prediction of the chosen moves: (scenes [B..], actions [B, 4]) ->
  (rgb [B,H,W,3] float32, Ψθ [B]) of ``dynamics.composite`` after the move, its rows
  sharded over ``mesh`` (None: every device; ``on_mesh``)."""

  def one(scene, action):
    poses = dynamics.apply(scene, scene.poses, jnp.maximum(action, 0))
    return dynamics.composite(scene, poses, None, grid)

  def predict(w, rows, _):
    rgb, mask = jax.vmap(one)(*rows)
    return rgb, weighted.bind(score_fn, w)(rgb, mask).astype(jnp.float32)

  call = on_mesh(predict, parallel.mesh() if mesh is None else mesh,
                 weighted.weights_of(score_fn))
  return lambda scenes, actions: call((scenes, actions))


class Compiled(NamedTuple):
  """The jitted pieces one planner needs in the loop (build once, reuse for every chunk)."""

  plan: Callable  # (scenes [B..], key or [G] keys) -> (actions [B, 4], tree | None)
  score: Callable  # (rgb [B,H,W,3] uint8, mask [B,H,W]) -> [B] the planner's Ψθ
  judge: Callable | None  # the same with the independent judge
  predict: Callable  # (scenes, actions) -> (rgb [B,H,W,3], Ψθ [B])
  plan_rows: Callable | None = None  # (scenes [B..], keys [B]) -> as plan (``run_pool``)


def compile_planner(planner: Planner, config: AgentConfig, judge_fn: ScoreFn | None = None,
                    settings: int | None = None, search_overrides: dict | None = None,
                    mesh=None) -> Compiled:
  """The jitted pieces (each compiles on its first call), their rows sharded over ``mesh``
  (None: ``tsjax.parallel.mesh()``); ``plan_rows`` only without ``settings``."""
  m = parallel.mesh() if mesh is None else mesh
  return Compiled(make_plan_fn(planner, config, settings, search_overrides, mesh=m),
                  make_batch_score(planner.score_fn, m),
                  None if judge_fn is None else make_batch_score(judge_fn, m),
                  make_predict(planner.score_fn, config.grid, m),
                  None if settings is not None else
                  make_plan_fn(planner, config, None, search_overrides, keyed_rows=True,
                               mesh=m))
