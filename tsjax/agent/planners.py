"""The planners of the closed-loop evaluation's methods and their jitted pieces.

One maker per method of ``names.METHODS``:
  ``tsmcts``          TSMCTS: scorer + IQL policy as prior and rollout (paper §V-C).
  ``tsmcts_binary``   the same with the binary-label scorer (the ablation of §VI-B).
  ``uniform_prior``   TSMCTS with the scorer but a uniform prior over valid actions.
  ``greedy_policy``   argmax of the IQL policy, no search.
  ``random``          a uniformly random valid action.

``make_planner`` dispatches to them by name; ``compile_planner`` turns a ``Planner`` into
the jitted functions the loop calls (``Compiled``): plan, score, the judge's score and the
prediction of the chosen move.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import camera, dynamics, mcts, names, validity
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


def uniform_prior_fn(grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0
                     ) -> PriorFn:
  """Logits 0 on every valid action, MASKED elsewhere (the ``uniform_prior`` method)."""

  def one(scene: PatchScene, poses: Array) -> Array:
    valid = validity.valid_actions(scene, poses, None, grid, clearance)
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
                   grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0) -> Array:
  """[B, 4]: the argmax of the policy's logits over the valid actions (the
  ``greedy_policy`` method)."""
  valid = jax.vmap(lambda s, p: validity.valid_actions(s, p, None, grid, clearance))(
      scenes, poses)
  logits = jnp.where(valid, prior_fn(scenes, poses), MASKED)
  return jax.vmap(lambda l: _flat_choice(l, jnp.argmax))(logits)


def random_actions(key: Array, scenes: PatchScene, poses: Array,
                   grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0) -> Array:
  """[B, 4]: a uniformly random valid action per row (the ``random`` method); row b
  draws with ``jax.random.split(key, B)[b]``."""
  return random_rows(jax.random.split(key, poses.shape[0]), scenes, poses, grid, clearance)


def random_rows(keys: Array, scenes: PatchScene, poses: Array,
                grid: tuple[int, int] = camera.DEFAULT_GRID, clearance: int = 0) -> Array:
  """``random_actions`` with one key per row, ``keys`` [B]."""
  logits = uniform_prior_fn(grid, clearance)(scenes, poses)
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


def make_plan_fn(planner: Planner, config: AgentConfig, settings: int | None = None,
                 search_overrides: dict | None = None, keyed_rows: bool = False):
  """A jitted ``plan(scenes [B..], key) -> (actions [B, 4] int32, tree or None)``.

  Search methods run ONE batched ``tsjax.mcts.search`` for all B trees. With ``settings``
  = S, the B rows are S groups of B / S trees, group s searched with the s-th entry of the
  planner's [S]-shaped ``SearchParams`` (one vmapped call: a c × λ sweep). With
  ``keyed_rows``, ``plan(scenes, keys [B])`` takes one PRNG key per row instead, and row
  b's move depends on its scene and ``keys[b]`` alone (``run_pool``; not with settings).
  A planner whose λ is 0 (one setting) searches without rollouts.
  """
  grid, gap = config.grid, config.search.clearance
  if keyed_rows and settings is not None:
    raise AgentError("make_plan_fn: keyed_rows does not combine with settings")
  if planner.method == "random":
    draw = random_rows if keyed_rows else random_actions
    return jax.jit(lambda scenes, key: (draw(key, scenes, scenes.poses, grid, gap), None))
  if planner.method == "greedy_policy":
    return jax.jit(lambda scenes, key: (
        greedy_actions(planner.prior_fn, scenes, scenes.poses, grid, gap), None))
  overrides = dict(search_overrides or {})
  if settings is None and np.ndim(planner.params.lam) == 0 and float(planner.params.lam) == 0:
    # λ = 0 gives the rollout's outcome no weight: skip it (half the images per step).
    overrides.setdefault("rollout_steps", 0)
  sc = search_config(config, **overrides)
  run = functools.partial(mcts.search_trees if keyed_rows else mcts.search, config=sc,
                          score_fn=planner.score_fn, prior_fn=planner.prior_fn,
                          rollout_fn=planner.prior_fn)
  if settings is None:
    def plan(scenes, key):
      out = run(scenes, key, planner.params)
      return out.action, out.tree
    return jax.jit(plan)

  def plan_grouped(scenes, key):
    b = scenes.poses.shape[0]
    if b % settings:
      raise AgentError(f"batch {b} is not a multiple of {settings} settings")
    group = lambda x: x.reshape((settings, b // settings) + x.shape[1:])
    keys = jax.random.split(key, settings)
    out = jax.vmap(run)(jax.tree.map(group, scenes), keys, planner.params)
    ungroup = lambda x: x.reshape((b,) + x.shape[2:])
    return ungroup(out.action), jax.tree.map(ungroup, out.tree)
  return jax.jit(plan_grouped)


def make_batch_score(score_fn: ScoreFn):
  """Jitted Ψ of images: (rgb [B,H,W,3] uint8 or float, mask [B,H,W]) -> [B]."""
  return jax.jit(lambda rgb, mask: score_fn(rgb, mask).astype(jnp.float32))


def make_predict(score_fn: ScoreFn, grid: tuple[int, int]):
  """Jitted prediction of the chosen moves: (scenes [B..], actions [B, 4]) ->
  (rgb [B,H,W,3] float32, Ψθ [B]) of ``dynamics.composite`` after the move."""

  def one(scene, action):
    poses = dynamics.apply(scene, scene.poses, jnp.maximum(action, 0))
    return dynamics.composite(scene, poses, None, grid)

  def predict(scenes, actions):
    rgb, mask = jax.vmap(one)(scenes, actions)
    return rgb, score_fn(rgb, mask).astype(jnp.float32)

  return jax.jit(predict)


class Compiled(NamedTuple):
  """The jitted pieces one planner needs in the loop (build once, reuse for every chunk)."""

  plan: Callable  # (scenes [B..], key) -> (actions [B, 4], tree | None)
  score: Callable  # (rgb [B,H,W,3] uint8, mask [B,H,W]) -> [B] the planner's Ψθ
  judge: Callable | None  # the same with the independent judge
  predict: Callable  # (scenes, actions) -> (rgb [B,H,W,3], Ψθ [B])
  plan_rows: Callable | None = None  # (scenes [B..], keys [B]) -> as plan (``run_pool``)


def compile_planner(planner: Planner, config: AgentConfig, judge_fn: ScoreFn | None = None,
                    settings: int | None = None, search_overrides: dict | None = None
                    ) -> Compiled:
  """The jitted pieces (each compiles on its first call); ``plan_rows`` only without
  ``settings``."""
  return Compiled(make_plan_fn(planner, config, settings, search_overrides),
                  make_batch_score(planner.score_fn),
                  None if judge_fn is None else make_batch_score(judge_fn),
                  make_predict(planner.score_fn, config.grid),
                  None if settings is not None else
                  make_plan_fn(planner, config, None, search_overrides, keyed_rows=True))
